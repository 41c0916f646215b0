"""One error hierarchy. Messages are built where raised; the CLI turns any
LegnavError into one line and exit code 2 (in `cli.main`, nowhere else)."""

from __future__ import annotations

from pathlib import Path


class LegnavError(Exception):
    """Base of every error legnav reports to a user."""


class UsageError(LegnavError):
    """A bad flag value or combination."""


class LogError(LegnavError):
    """A problem with one log file; the message names the file."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


class NotALogError(LogError):
    """Missing, empty, or not an MCAP file."""


class SchemaError(LogError):
    """A message whose schema legnav cannot decode."""


class CheckpointError(LegnavError):
    """A model checkpoint that is missing or does not fit."""


class LinkError(LegnavError):
    """The robot link (zenoh) could not be opened or used."""
