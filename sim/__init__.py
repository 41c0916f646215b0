"""Simulation (paper Section V): seeded PyBullet worlds, a kinematic Laikago,
multi-perspective camera rigs, a Dijkstra expert, and collectors that record
demonstrations and random walks as logs.

    >>> from legnav.sim import make_world, NavEnv, State
    >>> world = make_world("navworld", seed=0, image_size=128)
"""

from ..lazy import lazy_exports

_EXPORTS = {
    "NavEnv": ".env",
    "StepResult": ".env",
    "State": ".lattice",
    "WORLDS": ".world",
    "World": ".world",
    "WorldSpec": ".world",
    "make_world": ".world",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
