"""Furniture built from boxes and cylinders, and a placer that keeps rooms passable.

Each builder returns solids in the piece's own frame (origin on the floor under
its centre, +x its front); `placed` moves them to a pose. The builders take
texture names, so a world decides the look and the pieces only the shape.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, replace

from .scene import Solid, box, cylinder, on_floor


def placed(solids: Iterable[Solid], x: float, y: float, yaw_rad: float) -> list[Solid]:
    """Solids of a piece moved from its own frame to (x, y, yaw)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = []
    for solid in solids:
        lx, ly, z = solid.center
        out.append(
            replace(solid, center=(x + c * lx - s * ly, y + s * lx + c * ly, z), yaw_rad=solid.yaw_rad + yaw_rad)
        )
    return out


def desk(top: str, legs: str, *, width: float = 1.2, depth: float = 0.6, height: float = 0.74) -> list[Solid]:
    """A desk: its top's footprint blocks (a robot with a 0.9 m camera cannot pass under)."""
    t = 0.03
    parts = [box("desk top", (0, 0, height - t / 2), (depth / 2, width / 2, t / 2), top, tile_m=0.6)]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(
                on_floor(
                    "desk leg",
                    sx * (depth / 2 - 0.04),
                    sy * (width / 2 - 0.04),
                    0.025,
                    0.025,
                    height - t,
                    legs,
                    tile_m=None,
                )
            )
    return parts


def chair(seat: str, frame: str, *, size: float = 0.46) -> list[Solid]:
    """A chair facing +x: seat, backrest, four legs."""
    h = size / 2
    parts = [
        box("chair seat", (0, 0, 0.45), (h, h, 0.03), seat, tile_m=0.4),
        box("chair back", (-h + 0.03, 0, 0.75), (0.03, h, 0.27), seat, tile_m=0.4),
    ]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(on_floor("chair leg", sx * (h - 0.03), sy * (h - 0.03), 0.02, 0.02, 0.42, frame, tile_m=None))
    return parts


def shelf(body: str, books: str, *, width: float = 0.9, depth: float = 0.32, height: float = 1.8) -> list[Solid]:
    """A bookshelf facing +x; the book texture covers its front."""
    return [
        on_floor("shelf", 0, 0, depth / 2, width / 2, height, body, tile_m=0.5),
        box(
            "shelf books",
            (depth / 2 + 0.005, 0, height / 2),
            (0.005, width / 2 - 0.03, height / 2 - 0.05),
            books,
            tile_m=None,
            blocks=False,
        ),
    ]


def plant(pot: str, leaves: str, *, radius: float = 0.22, height: float = 1.2) -> list[Solid]:
    return [
        cylinder("plant pot", 0, 0, 0.0, radius * 0.75, 0.4, pot, tile_m=0.3),
        cylinder("plant leaves", 0, 0, 0.4, radius, height - 0.4, leaves, tile_m=0.4),
    ]


def sofa(fabric: str, *, width: float = 1.8, depth: float = 0.8) -> list[Solid]:
    d, w = depth / 2, width / 2
    return [
        on_floor("sofa seat", 0.05, 0, d - 0.05, w, 0.42, fabric, tile_m=0.5),
        box("sofa back", (-d + 0.1, 0, 0.6), (0.1, w, 0.3), fabric, tile_m=0.5),
        box("sofa arm", (0.05, w - 0.1, 0.55), (d - 0.05, 0.1, 0.13), fabric, tile_m=0.5),
        box("sofa arm", (0.05, -w + 0.1, 0.55), (d - 0.05, 0.1, 0.13), fabric, tile_m=0.5),
    ]


def cabinet(texture: str, *, width: float = 0.6, depth: float = 0.45, height: float = 0.9) -> list[Solid]:
    return [on_floor("cabinet", 0, 0, depth / 2, width / 2, height, texture, tile_m=None)]


def barrel(texture: str, *, radius: float = 0.25, height: float = 0.85) -> list[Solid]:
    return [cylinder("barrel", 0, 0, 0.0, radius, height, texture, tile_m=None)]


def pillar(texture: str, *, half: float = 0.15, height: float = 2.4) -> list[Solid]:
    return [on_floor("pillar", 0, 0, half, half, height, texture, tile_m=0.3)]


def wall_panel(name: str, texture: str, *, width: float, height: float, z_center: float) -> list[Solid]:
    """A poster or whiteboard: a thin, non-blocking panel facing +x from a wall at x=0."""
    return [box(name, (0.012, 0, z_center), (0.01, width / 2, height / 2), texture, tile_m=None, blocks=False)]


@dataclass
class Placer:
    """Rejection placement of rectangular footprints that keep a clearance.

    `keep_out` rectangles (doorways, corridors) stay empty, so the rooms a
    layout builds stay connected for the robot.
    """

    clearance_m: float = 0.6
    keep_out: list[tuple[float, float, float, float]] | None = None
    _taken: list[tuple[float, float, float, float]] | None = None

    def __post_init__(self) -> None:
        self.keep_out = list(self.keep_out or [])
        self._taken = []

    @staticmethod
    def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float], gap: float) -> bool:
        return not (a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1])

    def fits(self, rect: tuple[float, float, float, float], gap_m: float | None = None) -> bool:
        """Whether rect keeps gap_m (default: clearance_m) from every piece and stays out of keep_out."""
        assert self._taken is not None and self.keep_out is not None
        gap = self.clearance_m if gap_m is None else gap_m
        return not any(self._overlap(rect, r, gap) for r in self._taken) and not any(
            self._overlap(rect, r, 0.0) for r in self.keep_out
        )

    def take(self, rect: tuple[float, float, float, float]) -> None:
        assert self._taken is not None
        self._taken.append(rect)


def footprint_rect(
    x: float, y: float, half_x: float, half_y: float, yaw_rad: float
) -> tuple[float, float, float, float]:
    """Axis-aligned bounds of a half_x by half_y rectangle at (x, y, yaw)."""
    c, s = abs(math.cos(yaw_rad)), abs(math.sin(yaw_rad))
    ex, ey = c * half_x + s * half_y, s * half_x + c * half_y
    return (x - ex, y - ey, x + ex, y + ey)
