"""Simulation (paper Section V): seeded PyBullet worlds, a kinematic Laikago,
multi-perspective camera rigs, a Dijkstra expert, and collectors that record
demonstrations and random walks as logs.

    >>> from legnav.sim import make_world, NavEnv, State
    >>> world = make_world("navworld", seed=0, image_size=128)
"""

from .env import NavEnv, StepResult
from .lattice import State
from .world import WORLDS, World, WorldSpec, make_world

__all__ = ["WORLDS", "NavEnv", "State", "StepResult", "World", "WorldSpec", "make_world"]
