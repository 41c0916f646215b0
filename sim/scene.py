"""A world's layout as plain data: textured solids, the lattice extent, the light.

Layouts are built by `navworld.py` and `officeworld.py` from a seed, rendered by
`render.py` and turned into obstacles by `collision.py`. Keeping them as frozen
data makes a world's fingerprint (the key of the on-disk render cache) a hash
of what is actually drawn.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field

from .textures import TextureSpec

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Solid:
    """A box or an upright cylinder with one texture on every face."""

    shape: str
    """"box" or "cylinder"."""
    center: Vec3
    half: Vec3
    """Box half extents (m); a cylinder uses (radius, radius, half height)."""
    texture: str
    tile_m: float | None = 0.5
    """The texture repeats every tile_m metres; None stretches it once over each face."""
    yaw_rad: float = 0.0
    blocks: bool = True
    """A footprint obstacle for the robot (False for posters, rugs, ceilings)."""
    overhead: bool = False
    """Left out of top-down and overview renders (ceilings)."""
    tint: Vec3 = (1.0, 1.0, 1.0)
    name: str = ""

    def __post_init__(self) -> None:
        if self.shape not in ("box", "cylinder"):
            raise ValueError(f"solid {self.name!r}: shape must be 'box' or 'cylinder', not {self.shape!r}")
        if min(self.half) <= 0:
            raise ValueError(f"solid {self.name!r}: half extents must be positive, got {self.half}")

    @property
    def z_min(self) -> float:
        return self.center[2] - self.half[2]

    def to_json(self) -> dict[str, object]:
        return {
            "shape": self.shape,
            "center": [round(v, 6) for v in self.center],
            "half": [round(v, 6) for v in self.half],
            "texture": self.texture,
            "tile_m": self.tile_m,
            "yaw_rad": round(self.yaw_rad, 9),
            "blocks": self.blocks,
            "overhead": self.overhead,
            "tint": [round(v, 6) for v in self.tint],
            "name": self.name,
        }


def box(name: str, center: Vec3, half: Vec3, texture: str, **kw: object) -> Solid:
    return Solid("box", center, half, texture, name=name, **kw)  # type: ignore[arg-type]


def cylinder(
    name: str, x: float, y: float, z_bottom: float, radius: float, height: float, texture: str, **kw: object
) -> Solid:
    return Solid("cylinder", (x, y, z_bottom + height / 2), (radius, radius, height / 2), texture, name=name, **kw)  # type: ignore[arg-type]


def on_floor(name: str, x: float, y: float, hx: float, hy: float, height: float, texture: str, **kw: object) -> Solid:
    """A box standing on the floor, `height` tall."""
    return box(name, (x, y, height / 2), (hx, hy, height / 2), texture, **kw)


@dataclass(frozen=True)
class Layout:
    """Everything that defines a world's geometry and look."""

    name: str
    seed: int
    bounds: tuple[float, float, float, float]
    """(x_min, y_min, x_max, y_max) of the state lattice, m."""
    cell_m: float
    """Lattice spacing: 0.2 m when turns are 90 deg; 0.1 m for 30 deg turns so
    diagonal 0.2 m moves land near a lattice point (see lattice.py)."""
    turn_deg: float
    solids: tuple[Solid, ...]
    textures: tuple[tuple[str, TextureSpec], ...]
    step_m: float = 0.2
    light_direction: Vec3 = (0.4, 0.3, 1.0)
    description: str = ""
    extra: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = {n for n, _ in self.textures}
        missing = sorted({s.texture for s in self.solids} - names)
        if missing:
            raise ValueError(f"layout {self.name}: solids use undefined textures {missing}")
        n = 360.0 / self.turn_deg
        if abs(n - round(n)) > 1e-9:
            raise ValueError(f"layout {self.name}: turn_deg {self.turn_deg} does not divide 360")

    @property
    def n_headings(self) -> int:
        return int(round(360.0 / self.turn_deg))

    @property
    def turn_rad(self) -> float:
        return math.radians(self.turn_deg)

    def texture(self, name: str) -> TextureSpec:
        return dict(self.textures)[name]

    def to_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            "seed": self.seed,
            "bounds": list(self.bounds),
            "cell_m": self.cell_m,
            "turn_deg": self.turn_deg,
            "step_m": self.step_m,
            "light_direction": list(self.light_direction),
            "solids": [s.to_json() for s in self.solids],
            "textures": {n: t.to_json() for n, t in self.textures},
        }

    def digest(self) -> str:
        """sha256 of the layout's JSON: equal digests draw the same world."""
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()
