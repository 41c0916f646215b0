"""NavWorld: the paper's small room (4 x 4 m), simple distinct textures, a few salient objects.

Each wall has its own simple pattern, so a view says which way the robot
faces; four salient objects (the paper's robot did best with "visually
salient" goals such as a brown chair) and two posters make positions
distinguishable. The seed picks the objects, their places and colours and
which wall gets which pattern; seed 0 is the canonical world.
"""

from __future__ import annotations

import math

import numpy as np

from . import furniture as fu
from .scene import Layout, Solid, box
from .textures import TextureSpec

HALF_M = 2.0
WALL_HEIGHT_M = 2.4
WALL_THICKNESS_M = 0.1
TURN_DEG = 30.0
CELL_M = 0.1
_STREAM = 0x6E6176  # "nav": keeps this world's random stream apart from others'

_WALLS = (
    TextureSpec("stripes", ((235, 225, 205), (190, 60, 50)), count=3),
    TextureSpec("dots", ((170, 200, 230), (40, 60, 120)), count=5),
    TextureSpec("checker", ((190, 220, 170), (70, 130, 70)), count=4),
    TextureSpec("brick", ((180, 95, 60), (200, 200, 190)), count=4),
)


def _jitter(rng: np.random.Generator, color: tuple[int, int, int], amount: int = 18) -> tuple[int, int, int]:
    r, g, b = (int(np.clip(c + rng.integers(-amount, amount + 1), 0, 255)) for c in color)
    return (r, g, b)


def _spec(rng: np.random.Generator, spec: TextureSpec, *, jitter: bool) -> TextureSpec:
    colors = tuple(_jitter(rng, c) for c in spec.colors) if jitter else spec.colors
    return TextureSpec(spec.kind, colors, seed=int(rng.integers(1 << 31)), size=spec.size, count=spec.count)


def _objects(rng: np.random.Generator) -> dict[str, tuple[list[Solid], float, float]]:
    """name -> (solids in the piece's frame, footprint half x, half y)."""
    return {
        "brown chair": (fu.chair("chair_wood", "metal", size=0.5), 0.25, 0.25),
        "red cabinet": (fu.cabinet("cabinet_red", width=0.7, depth=0.45, height=0.95), 0.225, 0.35),
        "blue barrel": (fu.barrel("barrel_blue", radius=0.24, height=0.9), 0.24, 0.24),
        "yellow table": (fu.desk("table_yellow", "metal", width=0.9, depth=0.6, height=0.7), 0.3, 0.45),
        "green plant": (fu.plant("pot", "leaves", radius=0.25, height=1.3), 0.25, 0.25),
        "purple pillar": (fu.pillar("pillar_purple", half=0.17, height=WALL_HEIGHT_M), 0.17, 0.17),
    }


def navworld_layout(seed: int = 0) -> Layout:
    """The NavWorld layout for `seed` (0: canonical)."""
    rng = np.random.default_rng([_STREAM, seed])
    jitter = seed != 0
    order = [int(i) for i in rng.permutation(4)] if seed != 0 else [0, 1, 2, 3]
    textures: dict[str, TextureSpec] = {f"wall{k}": _spec(rng, _WALLS[order[k]], jitter=jitter) for k in range(4)}
    textures.update(
        floor=_spec(rng, TextureSpec("wood", ((150, 115, 80), (95, 65, 40)), count=4), jitter=jitter),
        ceiling=TextureSpec("solid", ((235, 235, 235),), seed=1),
        metal=TextureSpec("solid", ((70, 70, 75),), seed=2),
        chair_wood=_spec(rng, TextureSpec("wood", ((120, 70, 35), (80, 45, 20)), count=3), jitter=jitter),
        cabinet_red=_spec(rng, TextureSpec("tiles", ((200, 40, 40), (90, 20, 20)), count=2), jitter=jitter),
        barrel_blue=_spec(rng, TextureSpec("stripes", ((30, 80, 200), (230, 230, 240)), count=3), jitter=jitter),
        table_yellow=_spec(rng, TextureSpec("solid", ((230, 200, 40),)), jitter=jitter),
        pot=_spec(rng, TextureSpec("solid", ((170, 85, 50),)), jitter=jitter),
        leaves=_spec(rng, TextureSpec("carpet", ((40, 120, 40), (90, 170, 60))), jitter=jitter),
        pillar_purple=_spec(rng, TextureSpec("checker", ((120, 60, 160), (200, 170, 220)), count=2), jitter=jitter),
        poster0=TextureSpec(
            "poster",
            ((245, 240, 230), (220, 40, 40), (30, 90, 200), (250, 190, 30)),
            seed=int(rng.integers(1 << 31)),
            count=4,
        ),
        poster1=TextureSpec(
            "poster",
            ((30, 30, 40), (250, 250, 250), (60, 200, 120), (250, 120, 30)),
            seed=int(rng.integers(1 << 31)),
            count=3,
        ),
    )

    h, t, z = HALF_M, WALL_THICKNESS_M, WALL_HEIGHT_M
    solids: list[Solid] = [
        box("floor", (0, 0, -0.01), (h + t, h + t, 0.01), "floor", tile_m=1.0, blocks=False),
        box("ceiling", (0, 0, z + 0.01), (h + t, h + t, 0.01), "ceiling", tile_m=1.0, blocks=False, overhead=True),
    ]
    # Walls: inner faces on x = +-h, y = +-h; (centre, half extents, inward yaw for panels).
    walls = [
        ((h + t / 2, 0.0), (t / 2, h + t, z / 2), math.pi),  # east, faces -x
        ((0.0, h + t / 2), (h + t, t / 2, z / 2), -math.pi / 2),  # north, faces -y
        ((-h - t / 2, 0.0), (t / 2, h + t, z / 2), 0.0),  # west, faces +x
        ((0.0, -h - t / 2), (h + t, t / 2, z / 2), math.pi / 2),  # south, faces +y
    ]
    for k, ((cx, cy), half, _) in enumerate(walls):
        solids.append(box(f"wall {k}", (cx, cy, z / 2), half, f"wall{k}", tile_m=1.2))
    # Two posters on two different walls, 1.3 m up.
    for name, k in zip(("poster0", "poster1"), rng.choice(4, size=2, replace=False)):
        (cx, cy), _, yaw = walls[int(k)]
        along = float(rng.uniform(-1.1, 1.1))
        wx = h * math.cos(yaw + math.pi) + along * -math.sin(yaw)
        wy = h * math.sin(yaw + math.pi) + along * math.cos(yaw)
        solids += fu.placed(fu.wall_panel(name, name, width=0.8, height=0.6, z_center=1.35), wx, wy, yaw)

    catalog = _objects(rng)
    names = list(catalog)
    picks = [names[i] for i in sorted(rng.choice(len(names), size=4, replace=False))]
    placer = fu.Placer(clearance_m=0.75)
    for name in picks:
        parts, hx, hy = catalog[name]
        for _ in range(200):
            x, y = (float(v) for v in rng.uniform(-h + 0.75, h - 0.75, 2))
            yaw = float(rng.integers(12)) * math.pi / 6
            rect = fu.footprint_rect(x, y, hx, hy, yaw)
            if placer.fits(rect):
                placer.take(rect)
                solids += fu.placed(parts, x, y, yaw)
                break
    return Layout(
        name="navworld",
        seed=seed,
        bounds=(-h, -h, h, h),
        cell_m=CELL_M,
        turn_deg=TURN_DEG,
        solids=tuple(solids),
        textures=tuple(sorted(textures.items())),
        light_direction=(0.4, 0.25, 1.0),
        description=f"4 x 4 m room, 30 deg turns; objects: {', '.join(picks)}",
    )
