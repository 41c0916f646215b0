"""`legnav sim snapshot`: one picture that shows a person what a world looks like.

A row per sample state: the robot camera and the three human cameras (the
cached lattice views, as the logs hold them), then a third-person view of the
Laikago standing there; on the right a top-down map with every sample state
marked (number and heading) and the free lattice positions dotted.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from .collision import Footprint, free_mask
from .lattice import State
from .rig import View
from .world import World

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_MARK_COLORS = ((230, 40, 40), (40, 120, 230), (240, 170, 20), (40, 170, 80), (170, 60, 200))


def sample_states(world: World, count: int, seed: int = 0) -> list[State]:
    """`count` states spread over the world (greedy farthest point on positions)."""
    rng = np.random.default_rng(seed)
    states = world.states()
    pool = [states[int(i)] for i in rng.choice(len(states), size=min(len(states), 400), replace=False)]
    xy = np.array([world.pose(s)[:2] for s in pool])
    chosen = [0]
    dist = np.linalg.norm(xy - xy[0], axis=1)
    while len(chosen) < min(count, len(pool)):
        k = int(np.argmax(dist))
        chosen.append(k)
        dist = np.minimum(dist, np.linalg.norm(xy - xy[k], axis=1))
    return [pool[k] for k in chosen]


def _clear_line(world: World, a: tuple[float, float], b: tuple[float, float]) -> bool:
    """No blocking solid on the floor segment a-b, and both ends inside the world."""
    x0, y0, x1, y1 = world.layout.bounds
    if not (x0 <= a[0] <= x1 and y0 <= a[1] <= y1):
        return False
    t = np.linspace(0.0, 1.0, 40)
    xs, ys = a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t
    point = Footprint(0.01, 0.01, 0.01)
    return bool(free_mask(xs, ys, 0.0, point, world.layout.solids).all())


def overview_view(world: World, state: State) -> View:
    """A third-person view of the robot from inside the room: behind it if the
    line of sight is clear there, else from the side or the front."""
    x, y, yaw = world.pose(state)
    for dist in (1.6, 1.2, 0.9):
        for turn_deg in (180, 150, 210, 120, 240, 90, 270, 45, 315, 0):
            a = yaw + math.radians(turn_deg)
            eye = (x + dist * math.cos(a), y + dist * math.sin(a))
            if _clear_line(world, eye, (x, y)):
                return View(eye=(eye[0], eye[1], 2.0), target=(x, y, 0.35), fov_deg=70.0)
    return View(eye=(x, y - 0.01, 4.0), target=(x, y, 0.0), fov_deg=50.0)  # straight down


def _label(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42, outline: bool = True) -> None:
    if outline:
        cv2.putText(img, text, org, _FONT, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, (255, 255, 255), 1, cv2.LINE_AA)


def _tile(img: np.ndarray, size: int) -> np.ndarray:
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST if img.shape[0] < size else cv2.INTER_AREA)


def build_snapshot(world: World, *, count: int = 3, tile: int = 176, seed: int = 0) -> np.ndarray:
    """The snapshot as an RGB image."""
    states = sample_states(world, count, seed)
    cameras = [world.robot_camera, *world.human_cameras]
    header, title = 24, 30
    rows = []
    for n, state in enumerate(states):
        tiles = [_tile(np.array(world.render(state, cam)), tile) for cam in cameras]
        tiles.append(world.render_external(overview_view(world, state), tile, tile, robot=state))
        row = np.hstack(tiles)
        x, y, yaw = world.pose(state)
        cv2.circle(row, (14, 14), 10, _MARK_COLORS[n % len(_MARK_COLORS)], -1, cv2.LINE_AA)
        _label(row, str(n + 1), (10, 19))
        _label(row, f"x {x:+.1f} y {y:+.1f} yaw {math.degrees(yaw):.0f}", (28, 19), 0.38)
        rows.append(row)
    grid = np.vstack(rows)
    head = np.full((header, grid.shape[1], 3), 40, np.uint8)
    for k, cam in enumerate(cameras):
        spec = world.camera(cam)
        _label(head, f"{cam} {spec.height_m:.2f} m, {spec.pitch_deg:.0f} deg", (k * tile + 6, 16), 0.4, False)
    _label(head, "third person", (len(cameras) * tile + 6, 16), 0.4, False)
    grid = np.vstack([head, grid])

    size = grid.shape[0]
    top, to_px = world.top_down(size, robot=states[0])
    top = np.array(top)
    for s in world.states()[:: max(1, world.lattice.n_headings)]:
        cv2.circle(top, to_px(*world.pose(s)[:2]), 1, (120, 120, 120), -1)
    for n, state in enumerate(states):
        x, y, yaw = world.pose(state)
        p = to_px(x, y)
        q = to_px(x + 0.45 * math.cos(yaw), y + 0.45 * math.sin(yaw))
        color = _MARK_COLORS[n % len(_MARK_COLORS)]
        cv2.arrowedLine(top, p, q, color, 3, cv2.LINE_AA, tipLength=0.4)
        cv2.circle(top, p, 9, color, -1, cv2.LINE_AA)
        _label(top, str(n + 1), (p[0] - 4, p[1] + 5))
    picture = np.hstack([grid, top])
    bar = np.full((title, picture.shape[1], 3), 25, np.uint8)
    _label(
        bar,
        f"{world.name} (seed {world.seed}): {len(world.lattice)} states, {world.turn_deg:g} deg turns, "
        f"{world.step_m:g} m steps, {world.image_size}x{world.image_size} views; "
        f"map: free positions (grey dots), samples (arrows)",
        (8, 20),
        0.45,
        False,
    )
    return np.vstack([bar, picture])


def save_snapshot(world: World, path: str, **kw: int) -> tuple[int, int]:
    """Write the snapshot as PNG (or any format cv2 knows by extension); returns (width, height)."""
    img = build_snapshot(world, **kw)
    if not cv2.imwrite(path, cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"cannot write {path}")
    return img.shape[1], img.shape[0]
