"""A simulated world: layout + lattice + planner + cameras + cached renders.

    >>> world = make_world("navworld", seed=0, image_size=128)
    >>> start, goal = world.sample_task(np.random.default_rng(0), distance=20)
    >>> world.shortest_path(start, goal)[:3], world.render(start, "robot").shape
    ([<Action.FORWARD: 0>, ...], (128, 128, 3))

Every lattice view is a pure function of (state, camera): rendered once in the
ego scene (no robot body), JPEG-encoded, and kept in the render cache (memory,
and a SQLite file shared between processes unless disk_cache=False).
`render` returns the decoded JPEG, so what a policy sees in the sim is exactly
what the logs hold, whether the view came from the cache or a fresh render.
"""

from __future__ import annotations

import hashlib
import math
import json
import threading
from collections import OrderedDict
from dataclasses import dataclass
from collections.abc import Callable, Iterable
from pathlib import Path

import cv2
import numpy as np

from ..errors import UsageError
from ..schemas import Action, CameraSpec
from .names import WORLD_NAMES
from ..log.frame_cache import cache_root
from .frame_cache import FrameCache
from .lattice import Lattice, State
from .navworld import navworld_layout
from .officeworld import officeworld_layout
from .planner import Planner
from .realism import Lighting, Offset
from .render import JPEG_QUALITY, SceneRenderer, check_renderer, decode_jpeg, encode_jpeg
from .rig import HUMAN_CAMERAS, ROBOT_CAMERA, View, camera_view, check_image_size, make_rig
from .robot import laikago_footprint
from .scene import Layout

WORLDS: dict[str, Callable[[int], Layout]] = {"navworld": navworld_layout, "officeworld": officeworld_layout}
assert tuple(WORLDS) == WORLD_NAMES, "sim/names.py lists the worlds for the commands"
#: Bump when rendering changes in a way the hashed sources below do not show.
RENDER_VERSION = 1
_DRAWING_SOURCES = ("rig.py", "meshes.py", "textures.py", "render.py", "scene.py")
_DECODED_BUDGET_BYTES = 256 << 20


@dataclass(frozen=True)
class WorldSpec:
    """The arguments of `make_world`: enough to build the same world in another process."""

    name: str
    seed: int = 0
    image_size: int = 128
    renderer: str = "tiny"
    disk_cache: bool = True
    cache_dir: str | None = None

    def build(self) -> "World":
        return make_world(
            self.name,
            self.seed,
            self.image_size,
            renderer=self.renderer,
            disk_cache=self.disk_cache,
            cache_dir=self.cache_dir,
        )


class World:
    """One seeded world at one image size. Close it (or use `with`) to free PyBullet."""

    robot_camera = ROBOT_CAMERA
    human_cameras = HUMAN_CAMERAS

    def __init__(
        self,
        layout: Layout,
        *,
        image_size: int = 128,
        renderer: str = "tiny",
        disk_cache: bool = True,
        cache_dir: str | Path | None = None,
    ) -> None:
        self.layout = layout
        self.name, self.seed = layout.name, layout.seed
        self.image_size = check_image_size(image_size)
        self.renderer = check_renderer(renderer)
        self.rig: tuple[CameraSpec, ...] = make_rig(image_size)
        self._cameras = {c.name: c for c in self.rig}
        self.lattice = Lattice(layout, laikago_footprint())
        self.planner = Planner(self.lattice)
        self.fingerprint = self._fingerprint()
        path = None
        if disk_cache:
            root = Path(cache_dir) if cache_dir is not None else cache_root()
            path = (
                root / "sim" / f"{self.name}-seed{self.seed}-{image_size}px-{renderer}-{self.fingerprint[:16]}.sqlite"
            )
        self.cache = FrameCache(path)
        self._decoded: OrderedDict[tuple[str, State], np.ndarray] = OrderedDict()
        self._decoded_max = max(256, _DECODED_BUDGET_BYTES // (3 * image_size * image_size))
        self._ego: SceneRenderer | None = None
        self._overview: SceneRenderer | None = None
        self._lock = threading.RLock()  # one PyBullet client and one SQLite handle: one caller at a time
        self.spec: WorldSpec | None = None
        """Set by make_world; None for a world built from a custom layout."""

    # -- geometry ------------------------------------------------------------

    @property
    def turn_deg(self) -> float:
        return self.layout.turn_deg

    @property
    def step_m(self) -> float:
        return self.layout.step_m

    def camera(self, name: str) -> CameraSpec:
        spec = self._cameras.get(name)
        if spec is None:
            raise UsageError(f"unknown camera {name!r} (this world has {', '.join(self._cameras)})")
        return spec

    def states(self) -> list[State]:
        """Every free lattice state, sorted."""
        return list(self.lattice.states)

    def is_free(self, state: State) -> bool:
        return state in self.lattice.index

    def move(self, state: State, action: Action) -> tuple[State, bool]:
        """(next state, blocked): a blocked move leaves the state unchanged."""
        return self.lattice.move(state, action)

    def pose(self, state: State) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) of a state."""
        return self.lattice.pose(state)

    def nearest_state(self, x_m: float, y_m: float, yaw_rad: float) -> State:
        return self.lattice.nearest(x_m, y_m, yaw_rad)

    # -- planning ------------------------------------------------------------

    def distances_from(self, state: State) -> dict[State, int]:
        """Optimal steps from `state` to every reachable state (Dijkstra over the five actions)."""
        dist = self.planner.distances_from(self.lattice.check(state))
        reach = np.flatnonzero(dist >= 0)
        states = self.lattice.states
        return {states[i]: int(dist[i]) for i in reach}

    def distance(self, start: State, goal: State) -> int:
        return int(self.planner.distances_to(self.lattice.check(goal))[self.lattice.check(start)])

    def shortest_path(self, start: State, goal: State) -> list[Action]:
        """The expert's action sequence from start to goal."""
        return self.planner.path(self.lattice.check(start), self.lattice.check(goal))

    def sample_task(self, rng: np.random.Generator, distance: int) -> tuple[State, State]:
        """A random start and a goal whose optimal distance is exactly `distance`."""
        return self.planner.sample_task(rng, distance)

    # -- views ---------------------------------------------------------------

    def view(self, state: State, camera: str) -> View:
        x, y, yaw = self.pose(state)
        return camera_view(self.camera(camera), x, y, yaw)

    def jpeg(self, state: State, camera: str) -> bytes:
        """The JPEG of `camera`'s view at `state`, rendered once then cached."""
        self.camera(camera)
        self.lattice.check(state)
        with self._lock:
            data = self.cache.get(camera, state)
            if data is None:
                data = encode_jpeg(self.render_raw(state, camera))
                self.cache.put(camera, state, data)
        return data

    def render(self, state: State, camera: str) -> np.ndarray:
        """(H, W, 3) uint8 RGB, read-only: the decoded cached JPEG of the view."""
        key = (camera, state)
        with self._lock:
            img = self._decoded.get(key)
            if img is not None:
                self._decoded.move_to_end(key)
                return img
            img = decode_jpeg(self.jpeg(state, camera))
            img.setflags(write=False)
            self._decoded[key] = img
            if len(self._decoded) > self._decoded_max:
                self._decoded.popitem(last=False)
            return img

    def render_raw(self, state: State, camera: str) -> np.ndarray:
        """The exact rendered pixels (no JPEG, no cache): what `jpeg` encodes."""
        with self._lock:
            if self._ego is None:
                self._ego = SceneRenderer(self.layout, renderer=self.renderer)
            return self._ego.render(self.view(state, camera), self.image_size)

    def render_at(
        self,
        pose: tuple[float, float, float],
        camera: str,
        *,
        offset: Offset | None = None,
        lighting: Lighting | None = None,
    ) -> np.ndarray:
        """The exact pixels of `camera` at a continuous pose (x_m, y_m, yaw_rad), moved by `offset`
        (a person off the lattice, a swaying rig) and lit by `lighting`: uncached, since a real
        carrier never stands at the same pose twice."""
        o = offset or Offset()
        x, y, yaw = pose[0] + o.dx_m, pose[1] + o.dy_m, pose[2] + math.radians(o.dyaw_deg)
        view = camera_view(self.camera(camera), x, y, yaw, pitch_deg=o.pitch_deg, roll_deg=o.roll_deg)
        with self._lock:
            if self._ego is None:
                self._ego = SceneRenderer(self.layout, renderer=self.renderer)
            return self._ego.render(view, self.image_size, lighting=lighting)

    def prefetch(self, states: Iterable[State], cameras: Iterable[str]) -> None:
        """Fill the cache for these views (e.g. before timing a run)."""
        cams = list(cameras)
        for s in states:
            for c in cams:
                self.jpeg(s, c)

    # -- third-person pictures (uncached, robot visible) ---------------------

    def overview_scene(self) -> SceneRenderer:
        """The scene with the Laikago and without ceilings, for third-person views."""
        if self._overview is None:
            self._overview = SceneRenderer(
                self.layout,
                renderer=self.renderer,
                with_robot=True,
                overhead=False,
                camera_height_m=self.camera(ROBOT_CAMERA).height_m,
            )
        return self._overview

    def render_external(
        self, view: View, width: int, height: int | None = None, robot: State | None = None
    ) -> np.ndarray:
        """Any camera's picture of the world, with the Laikago standing at `robot` (hidden if None)."""
        with self._lock:
            scene = self.overview_scene()
            if robot is None:
                scene.hide_robot()
            else:
                scene.place_robot(*self.pose(robot))
            return scene.render(view, width, height)

    def top_down(
        self, size: int, robot: State | None = None
    ) -> tuple[np.ndarray, Callable[[float, float], tuple[int, int]]]:
        """A straight-down picture of the whole world and a (x_m, y_m) -> (col, row) map."""
        scene = self.overview_scene()
        view, half = scene.top_down_view()
        img = self.render_external(view, size, size, robot)
        cx, cy = view.eye[0], view.eye[1]

        def to_pixel(x_m: float, y_m: float) -> tuple[int, int]:
            return (
                int(round((x_m - cx) / half * size / 2 + size / 2)),
                int(round(size / 2 - (y_m - cy) / half * size / 2)),
            )

        return img, to_pixel

    # -- bookkeeping ---------------------------------------------------------

    def _fingerprint(self) -> str:
        from .pybullet_session import pybullet

        here = Path(__file__).parent
        payload = {
            "layout": self.layout.digest(),
            "rig": [c.to_json() for c in self.rig],
            "image_size": self.image_size,
            "renderer": self.renderer,
            "render_version": RENDER_VERSION,
            "jpeg_quality": JPEG_QUALITY,
            "pybullet_api": int(pybullet().getAPIVersion()),
            "opencv": cv2.__version__,
            "sources": {n: hashlib.sha256((here / n).read_bytes()).hexdigest() for n in _DRAWING_SOURCES},
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    def close(self) -> None:
        with self._lock:
            self.cache.close()
            for scene in (self._ego, self._overview):
                if scene is not None:
                    scene.close()
            self._ego = self._overview = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (
            f"World({self.name!r}, seed={self.seed}, image_size={self.image_size}, "
            f"states={len(self.lattice)}, turn_deg={self.turn_deg:g})"
        )


def make_world(
    name: str,
    seed: int = 0,
    image_size: int = 128,
    *,
    renderer: str = "tiny",
    disk_cache: bool = True,
    cache_dir: str | Path | None = None,
) -> World:
    """Build `navworld` or `officeworld`; seed 0 is the canonical layout."""
    builder = WORLDS.get(name)
    if builder is None:
        raise UsageError(f"--world must be one of {', '.join(WORLDS)}, got {name!r}")
    if not isinstance(seed, int) or seed < 0:
        raise UsageError(f"--world-seed must be a non-negative integer, got {seed!r}")
    world = World(builder(seed), image_size=image_size, renderer=renderer, disk_cache=disk_cache, cache_dir=cache_dir)
    world.spec = WorldSpec(name, seed, image_size, renderer, disk_cache, None if cache_dir is None else str(cache_dir))
    return world
