"""Where a map's frame lies in a sim world's lattice: for diagnostics and tests only.

A map is built and driven without a single pose; its frame is wherever the growth
started. To score a map (how many places sit at their true state) or to say where a
task's start and goal are on it, the rigid lattice transform between the two frames is
fitted on the poses the map keeps for that purpose (`PlaceMap.true_poses`): the heading
offset and the cell offset most places agree on.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..place_map import PlaceMap


@dataclass(frozen=True)
class WorldFrame:
    """map pose = (R @ (ix, iy) + offset, (ih + k) mod n) of a world state (ix, iy, ih)."""

    right: float
    """Share of the map's places at their true state under this transform."""
    k: int
    rotation: np.ndarray
    offset: tuple[int, int]
    n_headings: int

    def to_map(self, state: Any) -> tuple[int, int, int]:
        xy = self.rotation @ np.array([state.ix, state.iy]) + np.array(self.offset)
        return int(xy[0]), int(xy[1]), int((state.ih + self.k) % self.n_headings)

    def to_world(self, pose: tuple[int, int, int]) -> tuple[int, int, int]:
        """(ix, iy, ih) of the world state at a map pose."""
        cell = np.linalg.solve(self.rotation, np.array(pose[:2]) - np.array(self.offset)).round().astype(int)
        return int(cell[0]), int(cell[1]), int((pose[2] - self.k) % self.n_headings)


def world_frame(pmap: PlaceMap, world: Any) -> WorldFrame:
    """The transform most of the map's places agree on (needs `pmap.true_poses`)."""
    if pmap.true_poses is None:
        raise ValueError("the map keeps no true poses (built from logs without /pose)")
    true = np.array([[s.ix, s.iy, s.ih] for s in (world.nearest_state(*p) for p in pmap.true_poses)])
    n = world.lattice.n_headings
    k = collections.Counter(((pmap.coords[:, 2] - true[:, 2]) % n).tolist()).most_common(1)[0][0]
    a = 2 * math.pi * k / n
    R = np.array([[round(math.cos(a)), -round(math.sin(a))], [round(math.sin(a)), round(math.cos(a))]])
    d = pmap.coords[:, :2] - true[:, :2] @ R.T
    off = collections.Counter(map(tuple, d.tolist())).most_common(1)[0][0]
    ok = (d == off).all(1) & ((pmap.coords[:, 2] - true[:, 2]) % n == k)
    return WorldFrame(float(ok.mean()), int(k), R, (int(off[0]), int(off[1])), n)
