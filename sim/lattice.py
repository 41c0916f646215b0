"""The state lattice (x, y, heading) and its transition table over the five actions.

Positions are cells of `cell_m`; headings are multiples of the turn angle.
FORWARD moves `step_m` along the heading, rounded to the nearest cell:
exact with 90 deg turns and 0.2 m cells (OfficeWorld); with 30 deg turns and
0.1 m cells (NavWorld) the diagonal headings move (0.2, 0.1) or (0.1, 0.2) m,
i.e. 0.22 m at 26.6 deg instead of 0.2 m at 30 deg — the price of a finite
lattice whose views can be cached. BACKWARD is the exact reverse of FORWARD
(the displacement table is antisymmetric), LEFT/RIGHT turn in place, STAY
keeps the state. A move whose target pose collides (collision.py) is blocked:
the state stays. Only the largest connected set of free poses is kept, so any
two states are joined by a path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..schemas import Action
from .collision import Footprint, free_mask
from .scene import Layout

ACTIONS = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT, Action.STAY)


@dataclass(frozen=True, order=True)
class State:
    """A lattice pose: cell (ix, iy) and heading index ih (yaw = ih * turn)."""

    ix: int
    iy: int
    ih: int


class Lattice:
    """Free states of a layout and where each action leads from each of them."""

    def __init__(self, layout: Layout, footprint: Footprint) -> None:
        self.layout = layout
        self.cell_m = layout.cell_m
        self.n_headings = layout.n_headings
        x0, y0, x1, y1 = layout.bounds
        self.origin_m = (x0, y0)
        self.nx = int(math.floor((x1 - x0) / self.cell_m + 1e-9)) + 1
        self.ny = int(math.floor((y1 - y0) / self.cell_m + 1e-9)) + 1
        steps = layout.step_m / self.cell_m
        self.displacement = [
            (round(steps * math.cos(h * layout.turn_rad)), round(steps * math.sin(h * layout.turn_rad)))
            for h in range(self.n_headings)
        ]
        gx, gy = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        xs, ys = x0 + gx * self.cell_m, y0 + gy * self.cell_m
        free = np.stack(
            [free_mask(xs, ys, h * layout.turn_rad, footprint, layout.solids) for h in range(self.n_headings)],
            axis=-1,
        )
        self.free_poses = int(free.sum())
        keep = self._largest_component(free)
        coords = np.argwhere(keep)  # sorted by (ix, iy, ih)
        self._states = [State(int(a), int(b), int(c)) for a, b, c in coords]
        self._index_grid = np.full(keep.shape, -1, dtype=np.int64)
        self._index_grid[tuple(coords.T)] = np.arange(len(coords))
        self.index = {s: i for i, s in enumerate(self._states)}
        self.next, self.blocked = self._transitions(coords)

    # -- construction --------------------------------------------------------

    def _targets(self, coords: np.ndarray, action: Action) -> np.ndarray:
        d = np.array(self.displacement)
        ix, iy, ih = coords[:, 0], coords[:, 1], coords[:, 2]
        if action == Action.FORWARD:
            return np.stack([ix + d[ih, 0], iy + d[ih, 1], ih], axis=1)
        if action == Action.BACKWARD:
            return np.stack([ix - d[ih, 0], iy - d[ih, 1], ih], axis=1)
        if action == Action.LEFT:
            return np.stack([ix, iy, (ih + 1) % self.n_headings], axis=1)
        if action == Action.RIGHT:
            return np.stack([ix, iy, (ih - 1) % self.n_headings], axis=1)
        return coords.copy()

    def _lookup(self, grid: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """grid value at each target, -1 where the target is off the grid."""
        ok = (targets[:, 0] >= 0) & (targets[:, 0] < self.nx) & (targets[:, 1] >= 0) & (targets[:, 1] < self.ny)
        out = np.full(len(targets), -1, dtype=np.int64)
        t = targets[ok]
        out[ok] = grid[t[:, 0], t[:, 1], t[:, 2]]
        return out

    def _largest_component(self, free: np.ndarray) -> np.ndarray:
        coords = np.argwhere(free)
        if len(coords) == 0:
            raise UsageError(f"world {self.layout.name} (seed {self.layout.seed}) has no free pose for the robot")
        grid = np.full(free.shape, -1, dtype=np.int64)
        grid[tuple(coords.T)] = np.arange(len(coords))
        nbrs = np.stack([self._lookup(grid, self._targets(coords, a)) for a in ACTIONS[:4]], axis=1)
        label = np.full(len(coords), -1, dtype=np.int64)
        best, best_size = -1, 0
        for seed in range(len(coords)):
            if label[seed] >= 0:
                continue
            label[seed] = seed
            frontier = np.array([seed])
            size = 1
            while len(frontier):
                cand = nbrs[frontier].ravel()
                cand = np.unique(cand[cand >= 0])
                cand = cand[label[cand] < 0]
                label[cand] = seed
                size += len(cand)
                frontier = cand
            if size > best_size:
                best, best_size = seed, size
            if best_size * 2 > len(coords):
                break  # no other component can be larger
        keep = np.zeros(free.shape, dtype=bool)
        members = coords[label == best]
        keep[tuple(members.T)] = True
        return keep

    def _transitions(self, coords: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(coords)
        nxt = np.empty((n, len(ACTIONS)), dtype=np.int64)
        blocked = np.zeros((n, len(ACTIONS)), dtype=bool)
        own = np.arange(n)
        for k, a in enumerate(ACTIONS):
            t = self._lookup(self._index_grid, self._targets(coords, a))
            blocked[:, k] = t < 0
            nxt[:, k] = np.where(t < 0, own, t)
        return nxt, blocked

    # -- queries -------------------------------------------------------------

    @property
    def states(self) -> list[State]:
        return self._states

    def __len__(self) -> int:
        return len(self._states)

    def check(self, state: State) -> int:
        """The index of a free state; UsageError for anything else."""
        i = self.index.get(state)
        if i is None:
            raise UsageError(f"{state} is not a free state of {self.layout.name} (seed {self.layout.seed})")
        return i

    def move(self, state: State, action: Action) -> tuple[State, bool]:
        i = self.check(state)
        k = ACTIONS.index(Action(action))
        return self._states[int(self.next[i, k])], bool(self.blocked[i, k])

    def pose(self, state: State) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad), yaw in (-pi, pi]."""
        x0, y0 = self.origin_m
        yaw = math.remainder(state.ih * self.layout.turn_rad, 2 * math.pi)
        if yaw <= -math.pi:
            yaw += 2 * math.pi
        return (round(x0 + state.ix * self.cell_m, 9), round(y0 + state.iy * self.cell_m, 9), yaw)

    def nearest(self, x_m: float, y_m: float, yaw_rad: float) -> State:
        """The lattice state nearest a continuous pose (which may not be free)."""
        x0, y0 = self.origin_m
        ih = round(yaw_rad / self.layout.turn_rad) % self.n_headings
        return State(round((x_m - x0) / self.cell_m), round((y_m - y0) / self.cell_m), ih)
