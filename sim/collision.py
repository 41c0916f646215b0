"""Which lattice poses are free: the robot's footprint against the layout's solids.

Moves are kinematic (paper Section V), so a move is blocked exactly when the
robot's outline at the target pose overlaps a blocking solid. The outline is the
Laikago's standing footprint (measured from its URDF in `robot.py`) as an
oriented rectangle; solids are oriented rectangles (boxes) or discs (cylinders).
Overlap is the separating-axis test, vectorised over every lattice position of
one heading at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import Solid


@dataclass(frozen=True)
class Footprint:
    """The robot's planar outline at heading 0 around its base origin, m (margin included)."""

    front_m: float
    back_m: float
    half_width_m: float

    def inflated(self, margin_m: float) -> "Footprint":
        return Footprint(self.front_m + margin_m, self.back_m + margin_m, self.half_width_m + margin_m)


def free_mask(
    xs: np.ndarray, ys: np.ndarray, yaw_rad: float, footprint: Footprint, solids: tuple[Solid, ...]
) -> np.ndarray:
    """True where the robot at (xs, ys) with heading yaw_rad touches no blocking solid."""
    ux, uy = math.cos(yaw_rad), math.sin(yaw_rad)
    vx, vy = -uy, ux
    half_len = (footprint.front_m + footprint.back_m) / 2
    offset = (footprint.front_m - footprint.back_m) / 2
    cx = xs + offset * ux
    cy = ys + offset * uy
    hw = footprint.half_width_m
    free = np.ones(np.shape(xs), dtype=bool)
    for s in solids:
        if not s.blocks:
            continue
        dx = s.center[0] - cx
        dy = s.center[1] - cy
        if s.shape == "cylinder":
            # Disc centre in the robot's frame, clamped to the rectangle.
            lx = dx * ux + dy * uy
            ly = dx * vx + dy * vy
            qx = lx - np.clip(lx, -half_len, half_len)
            qy = ly - np.clip(ly, -hw, hw)
            free &= qx * qx + qy * qy >= s.half[0] ** 2
            continue
        px, py = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        qx_, qy_ = -py, px
        overlap = np.ones_like(free)
        for kx, ky in ((ux, uy), (vx, vy), (px, py), (qx_, qy_)):
            ra = half_len * abs(ux * kx + uy * ky) + hw * abs(vx * kx + vy * ky)
            rb = s.half[0] * abs(px * kx + py * ky) + s.half[1] * abs(qx_ * kx + qy_ * ky)
            overlap &= np.abs(dx * kx + dy * ky) < ra + rb
        free &= ~overlap
    return free
