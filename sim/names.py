"""The sim worlds' names, importable without PyBullet (for the commands' --world choices)."""

WORLD_NAMES = ("navworld", "officeworld")
