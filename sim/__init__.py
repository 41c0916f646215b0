"""Simulation (paper Section V): seeded PyBullet worlds, a kinematic Laikago,
multi-perspective camera rigs, a Dijkstra expert, and collectors that record
demonstrations and random walks as logs.

    >>> from legnav.sim import make_world, NavEnv, State
    >>> world = make_world("navworld", seed=0, image_size=128)
"""

from .lattice import State
from .world import WORLDS, World, make_world

__all__ = ["WORLDS", "State", "World", "make_world", "NavEnv", "StepResult"]


def __getattr__(name: str):  # NavEnv lives in env.py, imported on first use
    if name in ("NavEnv", "StepResult"):
        from . import env

        return getattr(env, name)
    raise AttributeError(name)
