"""OfficeWorld: a 10 x 7.6 m office floor — a corridor, five rooms, furniture, richer textures.

The paper's OfficeWorld "has more complex texture than the previous one, and
the space is larger", with 90 deg turns. Here a corridor runs the length of the
floor with three rooms on one side and two on the other, each entered by a
door from the corridor. Rooms are offices, a meeting room, a lounge or an open
office, furnished with desks, chairs, shelves of books, sofas, plants,
whiteboards and posters; floors are carpets, tiles or wood, walls paint,
wallpaper or brick. The seed moves the doors and furniture and re-colours the
textures; seed 0 is the canonical floor. Door zones stay clear, so every room
is reachable.
"""

from __future__ import annotations

import math

import numpy as np

from . import furniture as fu
from .scene import Layout, Solid, box
from .textures import TextureSpec

HALF_X_M, HALF_Y_M = 5.0, 3.8
CORRIDOR_HALF_M = 0.8
WALL_HEIGHT_M = 2.6
WALL_T_M = 0.1
DOOR_M = 1.1
TURN_DEG = 90.0
CELL_M = 0.2
_STREAM = 0x6F6666  # "off"
_ROOM_KINDS = ("office", "meeting", "lounge", "open office", "office")

Rect = tuple[float, float, float, float]


def _color(rng: np.random.Generator, base: tuple[int, int, int], amount: int) -> tuple[int, int, int]:
    r, g, b = (int(np.clip(c + rng.integers(-amount, amount + 1), 0, 255)) for c in base)
    return (r, g, b)


class _Builder:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng([_STREAM, seed])
        self.seed = seed
        self.solids: list[Solid] = []
        self.textures: dict[str, TextureSpec] = {}
        self.jitter = 0 if seed == 0 else 25

    def texture(self, name: str, kind: str, colors: tuple[tuple[int, int, int], ...], count: int = 4) -> str:
        cols = tuple(_color(self.rng, c, self.jitter) for c in colors)
        self.textures[name] = TextureSpec(kind, cols, seed=int(self.rng.integers(1 << 31)), count=count)
        return name

    def wall(
        self,
        name: str,
        a: tuple[float, float],
        b: tuple[float, float],
        texture: str,
        gaps: list[tuple[float, float]] | None = None,
    ) -> None:
        """An axis-aligned wall from a to b (its centre line), with door gaps (lo, hi) along it."""
        horizontal = a[1] == b[1]
        lo, hi = sorted((a[0], b[0]) if horizontal else (a[1], b[1]))
        cuts = [lo]
        for g0, g1 in sorted(gaps or []):
            cuts += [g0, g1]
        cuts.append(hi)
        for k in range(0, len(cuts), 2):
            s0, s1 = cuts[k], cuts[k + 1]
            if s1 - s0 < 0.05:
                continue
            mid, half = (s0 + s1) / 2, (s1 - s0) / 2
            if horizontal:
                c, h = (mid, a[1], WALL_HEIGHT_M / 2), (half, WALL_T_M / 2, WALL_HEIGHT_M / 2)
            else:
                c, h = (a[0], mid, WALL_HEIGHT_M / 2), (WALL_T_M / 2, half, WALL_HEIGHT_M / 2)
            self.solids.append(box(name, c, h, texture, tile_m=1.0))


def _against_wall(
    rng: np.random.Generator, room: Rect, hx: float, hy: float, door_side: int
) -> tuple[float, float, float]:
    """A pose whose piece (front +x, depth 2*hx, width 2*hy) backs onto a random wall of room.

    Sides: 0 east, 1 north, 2 west, 3 south; the door's side is avoided.
    """
    x0, y0, x1, y1 = room
    side = int(rng.choice([s for s in range(4) if s != door_side]))
    inset = 0.02
    if side == 0:
        return x1 - hx - inset, float(rng.uniform(y0 + hy, y1 - hy)), math.pi
    if side == 2:
        return x0 + hx + inset, float(rng.uniform(y0 + hy, y1 - hy)), 0.0
    if side == 1:
        return float(rng.uniform(x0 + hy, x1 - hy)), y1 - hx - inset, -math.pi / 2
    return float(rng.uniform(x0 + hy, x1 - hy)), y0 + hx + inset, math.pi / 2


def _furnish(b: _Builder, kind: str, room: Rect, door_side: int, placer: fu.Placer) -> None:
    rng = b.rng
    desk_top = b.texture(f"desk{len(b.textures)}", "wood", ((190, 150, 105), (150, 110, 70)), count=3)
    seat = b.texture(f"seat{len(b.textures)}", "carpet", ((60, 70, 140), (40, 45, 90)))
    metal = "metal"
    # (solids, half x, half y, at a wall?, gap to keep)
    pieces: list[tuple[list[Solid], float, float, bool]] = []
    desk_chair = fu.desk(desk_top, metal) + fu.placed(fu.chair(seat, metal), 0.62, 0.0, math.pi)
    shelf = fu.shelf(
        b.texture(f"shelfwood{len(b.textures)}", "wood", ((110, 75, 45), (80, 50, 30)), count=2),
        b.texture(
            f"books{len(b.textures)}",
            "books",
            ((70, 50, 35), (180, 40, 40), (40, 90, 170), (230, 190, 60), (60, 140, 80), (220, 220, 210)),
            count=4,
        ),
    )
    plant = fu.plant("pot", b.texture(f"leaves{len(b.textures)}", "carpet", ((40, 120, 45), (90, 170, 60))))
    if kind == "office":
        pieces += [
            (desk_chair, 0.55, 0.6, True),
            (shelf, 0.17, 0.45, True),
            (plant, 0.22, 0.22, True),
            (
                fu.cabinet(b.texture(f"cab{len(b.textures)}", "tiles", ((200, 200, 195), (120, 120, 120)), count=2)),
                0.23,
                0.3,
                True,
            ),
        ]
    elif kind == "meeting":
        x0, y0, x1, y1 = room
        table = fu.desk(desk_top, metal, width=1.4, depth=0.8)
        for sy in (-0.35, 0.35):
            table += fu.placed(fu.chair(seat, metal), 0.62, sy, math.pi)
            table += fu.placed(fu.chair(seat, metal), -0.62, sy, 0.0)
        b.solids.extend(fu.placed(table, (x0 + x1) / 2, (y0 + y1) / 2, math.pi / 2))
        placer.take(fu.footprint_rect((x0 + x1) / 2, (y0 + y1) / 2, 0.9, 0.7, math.pi / 2))
        pieces += [(plant, 0.22, 0.22, True), (shelf, 0.17, 0.45, True)]
    elif kind == "lounge":
        fabric = b.texture(f"sofa{len(b.textures)}", "carpet", ((160, 60, 50), (120, 40, 35)))
        low = fu.desk(desk_top, metal, width=0.9, depth=0.5, height=0.42)
        pieces += [
            (fu.sofa(fabric), 0.4, 0.9, True),
            (plant, 0.22, 0.22, True),
            (plant, 0.22, 0.22, True),
            (shelf, 0.17, 0.45, True),
            (low, 0.25, 0.45, False),
        ]
    else:  # open office
        pieces += [(desk_chair, 0.55, 0.6, True) for _ in range(3)]
        pieces += [
            (shelf, 0.17, 0.45, True),
            (plant, 0.22, 0.22, True),
            (
                fu.barrel(
                    b.texture(f"bin{len(b.textures)}", "stripes", ((40, 90, 180), (230, 230, 235)), count=2),
                    radius=0.2,
                    height=0.6,
                ),
                0.2,
                0.2,
                False,
            ),
        ]
    for parts, hx, hy, at_wall in pieces:
        for _ in range(100):
            if at_wall:
                x, y, yaw = _against_wall(rng, room, hx, hy, door_side)
                gap = 0.05
            else:
                x0, y0, x1, y1 = room
                x, y = float(rng.uniform(x0 + 1.0, x1 - 1.0)), float(rng.uniform(y0 + 1.0, y1 - 1.0))
                yaw, gap = float(rng.integers(4)) * math.pi / 2, 0.8
            rect = fu.footprint_rect(x, y, hx, hy, yaw)
            if placer.fits(rect, gap):
                placer.take(rect)
                b.solids.extend(fu.placed(parts, x, y, yaw))
                break
    # A poster or whiteboard on a wall without a door, 1.4 m up.
    x0, y0, x1, y1 = room
    name = b.texture(
        f"panel{len(b.textures)}",
        "poster",
        ((245, 245, 240), (30, 30, 30), (200, 40, 40), (40, 90, 200)),
        count=int(rng.integers(2, 5)),
    )
    side = int(rng.choice([s for s in range(4) if s != door_side]))
    if side in (0, 2):
        wx, wy, yaw = (x1, (y0 + y1) / 2, math.pi) if side == 0 else (x0, (y0 + y1) / 2, 0.0)
    else:
        wx, wy, yaw = ((x0 + x1) / 2, y1, -math.pi / 2) if side == 1 else ((x0 + x1) / 2, y0, math.pi / 2)
    b.solids.extend(fu.placed(fu.wall_panel("panel", name, width=1.2, height=0.8, z_center=1.45), wx, wy, yaw))


def officeworld_layout(seed: int = 0) -> Layout:
    """The OfficeWorld layout for `seed` (0: canonical)."""
    b = _Builder(seed)
    rng = b.rng
    X, Y, C, t = HALF_X_M, HALF_Y_M, CORRIDOR_HALF_M, WALL_T_M
    b.textures["metal"] = TextureSpec("solid", ((70, 70, 75),), seed=2)
    b.textures["pot"] = TextureSpec("solid", ((170, 85, 50),), seed=3)
    b.textures["ceiling"] = TextureSpec("tiles", ((235, 235, 230), (200, 200, 195)), seed=4, count=2)
    corridor_floor = b.texture("corridor_floor", "tiles", ((200, 200, 195), (120, 120, 115)), count=4)
    corridor_wall = b.texture("corridor_wall", "stripes", ((225, 220, 205), (200, 190, 170)), count=6)
    b.solids.append(
        box(
            "ceiling",
            (0, 0, WALL_HEIGHT_M + 0.01),
            (X + t, Y + t, 0.01),
            "ceiling",
            tile_m=1.2,
            blocks=False,
            overhead=True,
        )
    )
    b.solids.append(box("corridor floor", (0, 0, -0.01), (X + t, C, 0.01), corridor_floor, tile_m=0.6, blocks=False))
    # Rooms: (x0, x1) spans on the north and south sides.
    north = [(-X, -X / 3), (-X / 3, X / 3), (X / 3, X)]
    south = [(-X, 1.0), (1.0, X)]
    kinds = list(_ROOM_KINDS) if seed == 0 else [str(k) for k in rng.permutation(list(_ROOM_KINDS))]
    wall_looks = [
        ("solid", ((215, 205, 185),)),
        ("dots", ((200, 215, 225), (120, 140, 170))),
        ("brick", ((170, 90, 60), (200, 195, 185))),
        ("stripes", ((230, 225, 200), (170, 190, 150))),
        ("solid", ((190, 210, 200),)),
    ]
    floor_looks = [
        ("carpet", ((90, 95, 130), (60, 60, 90))),
        ("carpet", ((140, 120, 90), (100, 85, 60))),
        ("wood", ((160, 120, 80), (110, 80, 50))),
        ("carpet", ((80, 120, 90), (50, 80, 60))),
        ("checker", ((200, 200, 200), (90, 90, 90))),
    ]
    keep_out: list[Rect] = [(-X, -C, X, C)]  # the corridor stays clear
    rooms: list[tuple[Rect, float, int]] = []  # (room rect, door centre x, door side)
    for spans, y_wall, outer, door_side in ((north, C, Y, 3), (south, -C, -Y, 1)):
        gaps = []
        for x0, x1 in spans:
            door = float(rng.uniform(x0 + 0.4 + DOOR_M / 2, x1 - 0.4 - DOOR_M / 2))
            gaps.append((door - DOOR_M / 2, door + DOOR_M / 2))
            y0, y1 = sorted((y_wall + math.copysign(t / 2, outer), outer))
            room = (x0 + (t / 2 if x0 > -X else 0), y0, x1 - (t / 2 if x1 < X else 0), y1)
            rooms.append((room, door, door_side))
            depth = 1.3
            keep_out.append(
                (
                    door - DOOR_M / 2 - 0.1,
                    min(y_wall, y_wall + math.copysign(depth, outer)),
                    door + DOOR_M / 2 + 0.1,
                    max(y_wall, y_wall + math.copysign(depth, outer)),
                )
            )
        b.wall("corridor wall", (-X, y_wall), (X, y_wall), corridor_wall, gaps)
        for x0, _ in spans[1:]:
            b.wall("partition", (x0, y_wall), (x0, outer), "corridor_wall")
    for k, (room, door, door_side) in enumerate(rooms):
        kind, look, flo = kinds[k], wall_looks[k % len(wall_looks)], floor_looks[k % len(floor_looks)]
        wall_tex = b.texture(f"room{k}_wall", look[0], look[1], count=5)
        floor_tex = b.texture(f"room{k}_floor", flo[0], flo[1], count=4)
        x0, y0, x1, y1 = room
        b.solids.append(
            box(
                f"room{k} floor",
                ((x0 + x1) / 2, (y0 + y1) / 2, -0.01),
                ((x1 - x0) / 2 + t / 2, (y1 - y0) / 2 + t / 2, 0.01),
                floor_tex,
                tile_m=0.8,
                blocks=False,
            )
        )
        # The room's own wall finish: thin non-blocking skins inside its three closed walls.
        skin = 0.004
        for sx, sy, hx, hy in (
            (x1 - skin, (y0 + y1) / 2, skin, (y1 - y0) / 2),
            (x0 + skin, (y0 + y1) / 2, skin, (y1 - y0) / 2),
        ):
            b.solids.append(
                box(
                    f"room{k} skin",
                    (sx, sy, WALL_HEIGHT_M / 2),
                    (hx, hy, WALL_HEIGHT_M / 2),
                    wall_tex,
                    tile_m=1.0,
                    blocks=False,
                )
            )
        far_y = y1 if door_side == 3 else y0
        b.solids.append(
            box(
                f"room{k} skin",
                ((x0 + x1) / 2, far_y - math.copysign(skin, far_y), WALL_HEIGHT_M / 2),
                ((x1 - x0) / 2, skin, WALL_HEIGHT_M / 2),
                wall_tex,
                tile_m=1.0,
                blocks=False,
            )
        )
        placer = fu.Placer(clearance_m=0.05, keep_out=keep_out)
        _furnish(b, kind, room, door_side, placer)
    # Outer walls (the rooms' far walls and the corridor's ends).
    for a, c in (
        ((-X - t / 2, -Y), (-X - t / 2, Y)),
        ((X + t / 2, -Y), (X + t / 2, Y)),
        ((-X, Y + t / 2), (X, Y + t / 2)),
        ((-X, -Y - t / 2), (X, -Y - t / 2)),
    ):
        b.wall("outer wall", a, c, corridor_wall)
    # The corridor's ends: a plant and a poster, landmarks for the long view.
    b.solids.extend(fu.placed(fu.plant("pot", "room0_floor", radius=0.2, height=1.1), X - 0.3, C - 0.3, 0.0))
    end = b.texture(
        "corridor_poster", "poster", ((30, 40, 60), (250, 200, 40), (240, 240, 240), (220, 60, 60)), count=3
    )
    b.solids.extend(fu.placed(fu.wall_panel("corridor poster", end, width=1.0, height=0.8, z_center=1.4), -X, 0.0, 0.0))
    return Layout(
        name="officeworld",
        seed=seed,
        bounds=(-X, -Y, X, Y),
        cell_m=CELL_M,
        turn_deg=TURN_DEG,
        solids=tuple(b.solids),
        textures=tuple(sorted(b.textures.items())),
        light_direction=(0.3, 0.5, 1.0),
        description=f"10 x 7.6 m office: corridor and rooms ({', '.join(kinds)}), 90 deg turns",
    )
