"""The robot's own odometry: where an action takes a pose, with no map.

The sim's Laikago moves `step_m` along its heading and turns by `turn_deg`,
its controller snapping each move to a `cell_m` grid (sim/lattice.py): a
FORWARD from heading h moves round(step/cell * (cos, sin)(h)) cells. That is
the robot's kinematics, not knowledge of the world: it says nothing of walls
(a blocked move is seen, not predicted). Maps and the localisation filter use
it to dead-reckon labelled actions and executed ones.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ...errors import UsageError
from ...schemas import REVERSE_ACTION, Action

#: The lattice moves (STAY aside), in the order plans and tables index them.
MOVES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)

#: (step_m, turn_deg, cell_m) of each world's robot, as sim/ builds them.
KINEMATICS: dict[str, tuple[float, float, float]] = {
    "navworld": (0.2, 30.0, 0.1),
    "officeworld": (0.2, 90.0, 0.2),
}


@dataclass(frozen=True)
class Odometry:
    """Lattice dead reckoning: poses are integer (ix, iy, ih) in some map frame."""

    step_m: float
    turn_deg: float
    cell_m: float

    @classmethod
    def for_world(cls, name: str) -> "Odometry":
        if name not in KINEMATICS:
            raise UsageError(f"no robot kinematics for world {name!r} (known: {', '.join(KINEMATICS)})")
        return cls(*KINEMATICS[name])

    @property
    def n_headings(self) -> int:
        return int(round(360.0 / self.turn_deg))

    @functools.cached_property
    def displacement(self) -> np.ndarray:
        """(n_headings, 2) cells moved by FORWARD at each heading (computed once: apply runs per pose)."""
        k = self.step_m / self.cell_m
        t = math.radians(self.turn_deg)
        table = np.array(
            [(round(k * math.cos(h * t)), round(k * math.sin(h * t))) for h in range(self.n_headings)], dtype=np.int64
        )
        table.flags.writeable = False  # shared by every caller
        return table

    @functools.cached_property
    def _forward_cells(self) -> list[tuple[int, int]]:
        return [(int(dx), int(dy)) for dx, dy in self.displacement.tolist()]

    def neighbours(self, x: int, y: int, h: int) -> tuple[tuple[int, int, int], ...]:
        """The poses FORWARD, BACKWARD, LEFT and RIGHT lead to from (x, y, h), as `apply` gives
        them, in plain ints: for loops over one pose at a time, where an array call costs more."""
        n = self.n_headings
        dx, dy = self._forward_cells[h % n]
        return ((x + dx, y + dy, h), (x - dx, y - dy, h), (x, y, (h + 1) % n), (x, y, (h - 1) % n))

    def metric(self, pose: np.ndarray) -> tuple[float, float, float]:
        """A lattice pose (ix, iy, ih) in metres and radians (x_m, y_m, yaw_rad)."""
        x, y, h = (int(v) for v in pose)
        return x * self.cell_m, y * self.cell_m, h * math.radians(self.turn_deg)

    def apply(self, poses: np.ndarray, action: Action | int) -> np.ndarray:
        """(N, 3) poses after `action` (vectorised); STAY keeps them."""
        p = np.array(poses, dtype=np.int64, copy=True).reshape(-1, 3)
        a = Action(int(action))
        d = self.displacement[p[:, 2] % self.n_headings]
        if a == Action.FORWARD:
            p[:, :2] += d
        elif a == Action.BACKWARD:
            p[:, :2] -= d
        elif a == Action.LEFT:
            p[:, 2] = (p[:, 2] + 1) % self.n_headings
        elif a == Action.RIGHT:
            p[:, 2] = (p[:, 2] - 1) % self.n_headings
        return p

    def invert(self, poses: np.ndarray, action: Action | int) -> np.ndarray:
        """The poses from which `action` leads to `poses`."""
        return self.apply(poses, REVERSE_ACTION[Action(int(action))])  # moves keep the heading, so they reverse exactly
