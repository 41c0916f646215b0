"""A tiny deterministic world for tests and benchmarks that must not wait on PyBullet.

A square room on a lattice (cells of `cell_m`, 12 headings of 30°) rendered by a
column ray caster: striped walls, a checker floor, and cameras whose height and
pitch move the horizon, so different cameras see the same state differently the
way the paper's human and robot cameras do. Images depend only on (state, camera),
and `write_demos` / `write_walks` record real MCAP logs through LogWriter with the
same topics and metadata as the sim's collectors.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from legnav.log import LogWriter
from legnav.schemas import Action, CameraSpec, LogKind, LogMetadata, Role, Source, messages, topics

NS_PER_STEP = 1_000_000_000  # a deterministic clock: 1 s per step, like the sim
_HEADINGS = 12  # 30 degree turns, as NavWorld
# Forward moves one cell along the heading rounded to the 8-neighbourhood.
_MOVES = [
    (int(math.copysign(math.floor(abs(math.cos(a)) + 0.5), math.cos(a))),
     int(math.copysign(math.floor(abs(math.sin(a)) + 0.5), math.sin(a))))
    for a in (2 * math.pi * k / _HEADINGS for k in range(_HEADINGS))
]  # fmt: skip
_WALL_COLOURS = np.array([[200, 60, 50], [60, 170, 70], [50, 80, 200], [210, 190, 60]], dtype=np.float32)

# Aperiodic textures (fixed seed): optical flow and retrieval need non-repeating detail.
_TEX = np.random.default_rng(1234).uniform(0.35, 1.0, size=(4, 64, 8)).astype(np.float32)
_FLOOR = np.random.default_rng(4321).uniform(60, 200, size=(64, 64)).astype(np.float32)


@dataclass(frozen=True)
class ToyState:
    ix: int
    iy: int
    ih: int


DEFAULT_RIG = (
    CameraSpec("robot", Role.ROBOT, height_m=0.9, pitch_deg=10.0),
    CameraSpec("head", Role.HUMAN, height_m=1.6, pitch_deg=20.0),
    CameraSpec("chest", Role.HUMAN, height_m=1.3, pitch_deg=12.0),
    CameraSpec("waist", Role.HUMAN, height_m=1.0, pitch_deg=5.0),
)


class ToyWorld:
    """`n` x `n` cells, 12 headings; forward/backward move one cell (diagonals too)."""

    def __init__(
        self,
        *,
        n: int = 6,
        cell_m: float = 0.5,
        image_size: int = 32,
        fov_deg: float = 90.0,
        rig: tuple[CameraSpec, ...] = DEFAULT_RIG,
    ) -> None:
        self.n = n
        self.cell_m = cell_m
        self.image_size = image_size
        self.fov_deg = fov_deg
        self.rig = tuple(
            CameraSpec(c.name, c.role, c.height_m, c.pitch_deg, image_size, image_size, fov_deg) for c in rig
        )
        self.turn_deg = 360 / _HEADINGS
        self._jpeg: dict[tuple[ToyState, str], bytes] = {}

    @property
    def robot_camera(self) -> str:
        return next(c.name for c in self.rig if c.role == Role.ROBOT)

    @property
    def human_cameras(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.rig if c.role == Role.HUMAN)

    def states(self) -> list[ToyState]:
        return [ToyState(x, y, h) for x in range(self.n) for y in range(self.n) for h in range(_HEADINGS)]

    def move(self, s: ToyState, action: Action) -> tuple[ToyState, bool]:
        if action == Action.LEFT:
            return ToyState(s.ix, s.iy, (s.ih + 1) % _HEADINGS), False
        if action == Action.RIGHT:
            return ToyState(s.ix, s.iy, (s.ih - 1) % _HEADINGS), False
        if action == Action.STAY:
            return s, False
        dx, dy = _MOVES[s.ih]
        if action == Action.BACKWARD:
            dx, dy = -dx, -dy
        x, y = s.ix + dx, s.iy + dy
        if not (0 <= x < self.n and 0 <= y < self.n):
            return s, True
        return ToyState(x, y, s.ih), False

    def pose(self, s: ToyState) -> tuple[float, float, float]:
        return ((s.ix + 0.5) * self.cell_m, (s.iy + 0.5) * self.cell_m, math.radians(s.ih * self.turn_deg))

    def shortest_path(self, start: ToyState, goal: ToyState) -> list[Action]:
        """Breadth-first search over the five actions (every action costs one step)."""
        prev: dict[ToyState, tuple[ToyState, Action] | None] = {start: None}
        queue = deque([start])
        while queue:
            s = queue.popleft()
            if s == goal:
                break
            for a in (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT):
                t, blocked = self.move(s, a)
                if not blocked and t not in prev:
                    prev[t] = (s, a)
                    queue.append(t)
        path: list[Action] = []
        s = goal
        while prev[s] is not None:
            s, a = prev[s]  # type: ignore[misc]
            path.append(a)
        return path[::-1]

    # -- rendering -------------------------------------------------------------

    def render(self, s: ToyState, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB view of `camera` at state `s`."""
        spec = next(c for c in self.rig if c.name == camera)
        size = self.image_size
        room = self.n * self.cell_m
        x0, y0, yaw = self.pose(s)
        f = (size / 2) / math.tan(math.radians(self.fov_deg) / 2)
        u = np.arange(size) - size / 2 + 0.5
        rel = np.arctan2(-u, f)  # column angle, left of centre positive
        ang = yaw + rel
        dx, dy = np.cos(ang), np.sin(ang)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (room - x0) / dx, np.where(dx < 0, -x0 / dx, np.inf))
            ty = np.where(dy > 0, (room - y0) / dy, np.where(dy < 0, -y0 / dy, np.inf))
        t = np.minimum(tx, ty)
        hit_x = tx <= ty
        wall = np.where(hit_x, np.where(dx > 0, 0, 2), np.where(dy > 0, 1, 3))
        along = np.where(hit_x, y0 + t * dy, x0 + t * dx)
        depth = t * np.cos(rel)  # perpendicular distance: no fish-eye
        horizon = size / 2 - f * math.tan(math.radians(spec.pitch_deg))  # looking down raises it
        v = np.arange(size)[:, None] + 0.5  # (H, 1)
        wall_h = 2.0
        z = spec.height_m - (v - horizon) * depth[None, :] / f  # height seen on the wall at each pixel
        img = np.empty((size, size, 3), np.float32)
        seg = np.clip(np.floor(along / 0.25).astype(int), 0, _TEX.shape[1] - 1)[None, :]
        band = np.clip(np.floor(z / 0.35).astype(int), 0, _TEX.shape[2] - 1)
        stripe = _TEX[np.broadcast_to(wall[None, :], band.shape), np.broadcast_to(seg, band.shape), band]
        colour = _WALL_COLOURS[wall][None, :, :] * stripe[..., None]
        img[:] = colour
        below = v > horizon
        with np.errstate(divide="ignore", invalid="ignore"):
            d_floor = f * spec.height_m / (v - horizon)
        floor_mask = below & (z < 0)
        fx = x0 + d_floor / np.cos(rel)[None, :] * dx[None, :]
        fy = y0 + d_floor / np.cos(rel)[None, :] * dy[None, :]
        cx = np.clip(np.floor(fx / 0.25).astype(int), 0, _FLOOR.shape[0] - 1)
        cy = np.clip(np.floor(fy / 0.25).astype(int), 0, _FLOOR.shape[1] - 1)
        checker = _FLOOR[cx, cy]
        img[floor_mask] = np.stack([checker, checker, checker * 0.8], -1)[floor_mask]
        img[z > wall_h] = (235, 235, 245)
        return np.clip(img, 0, 255).astype(np.uint8)

    def jpeg(self, s: ToyState, camera: str) -> bytes:
        key = (s, camera)
        if key not in self._jpeg:
            bgr = cv2.cvtColor(self.render(s, camera), cv2.COLOR_RGB2BGR)
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
            assert ok
            self._jpeg[key] = buf.tobytes()
        return self._jpeg[key]

    # -- logs ------------------------------------------------------------------

    def metadata(self, kind: LogKind, seed: int, collector: str = "demos") -> LogMetadata:
        return LogMetadata(kind=kind, rig=self.rig, world="toyworld", seed=seed, extra={"collector": collector})

    def write_episodes(
        self,
        path: str | Path,
        episodes: list[tuple[ToyState, list[Action]]],
        *,
        cameras: tuple[str, ...],
        kind: LogKind,
        source: Source,
        seed: int = 0,
        collector: str = "demos",
    ) -> Path:
        """One log with each (start, actions) episode; the last step of an episode
        has an observation but no action."""
        path = Path(path)
        step = 0
        with LogWriter(path, self.metadata(kind, seed, collector)) as log:
            for e, (start, actions) in enumerate(episodes):
                states = [start]
                blocked_flags = []
                for a in actions:
                    nxt, blocked = self.move(states[-1], a)
                    states.append(nxt)
                    blocked_flags.append(blocked)
                t0 = step * NS_PER_STEP
                log.write(
                    topics.EPISODE,
                    messages.episode(
                        t0,
                        e,
                        start=self.pose(start),
                        goal=self.pose(states[-1]),
                        goal_camera=cameras[0],
                        optimal_distance=len(actions),
                        step_limit=len(actions),
                    ),
                    log_time_ns=t0,
                )
                for k, s in enumerate(states):
                    t = step * NS_PER_STEP
                    log.write(topics.STEP, messages.step(t, step), log_time_ns=t)
                    log.write(topics.POSE, messages.pose_stamped(t, *self.pose(s)), log_time_ns=t)
                    for cam in cameras:
                        log.write(
                            topics.image_topic(cam), messages.compressed_image(t, self.jpeg(s, cam), cam), log_time_ns=t
                        )
                    if k < len(actions):
                        msg = messages.nav_action(t, step, actions[k], source, blocked=blocked_flags[k])
                        log.write(topics.ACTION, msg, log_time_ns=t + 1)
                    step += 1
        return path

    def write_demos(
        self,
        path: str | Path,
        *,
        episodes: int,
        seed: int = 0,
        min_len: int = 3,
        cameras: tuple[str, ...] | None = None,
    ) -> Path:
        """Expert (shortest-path) demonstrations seen by every camera of the rig."""
        rng = np.random.default_rng(seed)
        states = self.states()
        eps: list[tuple[ToyState, list[Action]]] = []
        while len(eps) < episodes:
            start, goal = (states[i] for i in rng.choice(len(states), 2, replace=False))
            path_actions = self.shortest_path(start, goal)
            if len(path_actions) >= min_len:
                eps.append((start, path_actions))
        cams = cameras or tuple(c.name for c in self.rig)
        return self.write_episodes(path, eps, cameras=cams, kind=LogKind.SIM, source=Source.EXPERT, seed=seed)

    def write_walks(self, path: str | Path, *, episodes: int, seed: int = 0, max_steps: int = 30) -> Path:
        """Robot random walks (robot camera only) up to `max_steps` or a collision."""
        rng = np.random.default_rng(seed)
        states = self.states()
        eps: list[tuple[ToyState, list[Action]]] = []
        for _ in range(episodes):
            s = states[int(rng.integers(len(states)))]
            start, acts = s, []
            for _ in range(max_steps):
                a = Action(int(rng.integers(5)))
                acts.append(a)
                s, blocked = self.move(s, a)
                if blocked:
                    break
            eps.append((start, acts))
        return self.write_episodes(
            path,
            eps,
            cameras=(self.robot_camera,),
            kind=LogKind.SIM,
            source=Source.EXPERT,
            seed=seed,
            collector="walks",
        )
