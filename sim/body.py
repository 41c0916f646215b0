"""Camera carriers in a world under a realism: the robot, the demonstrating person, the goal photo.

Under the `exact` realism these are the sim as it always was: the robot's state is a lattice
state, a move is the lattice's, and every frame is the world's cached JPEG of (state, camera),
byte for byte. Under any other realism (realism.py) the carrier has a true continuous pose,
moves come out as the actuation knobs say, and every frame is a fresh render at the true pose,
lit by the recording's time of day, smeared, noised and JPEG-encoded by its device.

The robot's lattice state is then the lattice state nearest its true pose (within half a cell
on each axis and half a turn of heading): that is the state that success is judged by.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from ..schemas import Action
from .collision import free_mask
from .lattice import State
from .realism import (
    STREAM_FRAME,
    STREAM_ROBOT,
    CameraLook,
    Lighting,
    Offset,
    Realism,
    actuate,
    blur_for,
    camera_look,
    encode_jpeg,
    motion_blur,
    person_path,
    photograph,
    sample_lighting,
    stream,
    turn_scale,
    wrap_yaw,
)
from .render import decode_jpeg
from .robot import laikago_footprint
from .world import World

Key = Sequence[int | str]


def action_kind(action: Action) -> str:
    if action in (Action.FORWARD, Action.BACKWARD):
        return "step"
    if action in (Action.LEFT, Action.RIGHT):
        return "turn"
    return "stay"


class _Camera:
    """Frames of one carrier's devices under a realism, one per camera per step."""

    def __init__(self, world: World, realism: Realism, device: str, key: Key, lighting: Lighting) -> None:
        self.world, self.realism, self.device, self.key = world, realism, device, tuple(key)
        self.lighting = lighting
        self._looks: dict[str, CameraLook] = {}

    def look(self, camera: str) -> CameraLook:
        if camera not in self._looks:
            self._looks[camera] = camera_look(self.realism, f"{self.device}/{camera}")
        return self._looks[camera]

    def frame(
        self,
        pose: tuple[float, float, float],
        camera: str,
        step: int,
        *,
        offset: Offset | None = None,
        blur: tuple[float, bool] = (0.0, True),
    ) -> bytes:
        raw = self.world.render_at(pose, camera, offset=offset, lighting=self.lighting)
        if blur[0]:
            raw = motion_blur(raw, *blur)
        rng = stream(self.realism, STREAM_FRAME, *self.key, camera, step)
        return photograph(self.realism, raw, self.look(camera), rng)


class RobotBody:
    """The robot: its true pose, how its commands come out, and its camera's frames.

    `key` names the episode (e.g. ("eval", seed, d, i)): it seeds the moves, the light and
    the frames, so the same episode comes out the same in any process."""

    def __init__(self, world: World, realism: Realism, key: Key = ()) -> None:
        self.world, self.realism = world, realism
        self.key = tuple(key)
        self._footprint = laikago_footprint()
        self.reset(world.states()[0], key)

    @property
    def exact(self) -> bool:
        """No knob touches the robot (realism.robot_exact): the sim's own frames and moves."""
        return self.realism.robot_exact

    def reset(self, state: State, key: Key | None = None) -> None:
        w = self.world
        w.lattice.check(state)
        if key is not None:
            self.key = tuple(key)
        self._state = state
        self.pose = w.pose(state)
        self.steps = 0
        self.slips = 0
        self._last_kind = "stay"
        self._frames: dict[str, bytes] = {}
        self._rng = stream(self.realism, STREAM_ROBOT, *self.key)
        self._turn_scale = turn_scale(self.realism, self._rng)
        self._camera = _Camera(w, self.realism, "robot", self.key, sample_lighting(self.realism, *self.key, "robot"))

    @property
    def state(self) -> State:
        """The lattice state nearest the true pose (the state itself in the exact sim)."""
        return self._state

    def move(self, action: Action) -> bool:
        """Execute one command; True when it was blocked (the robot did not move)."""
        action = Action(action)
        self.steps += 1
        self._frames = {}
        kind = action_kind(action)
        if self.exact:
            self._state, blocked = self.world.move(self._state, action)
            self.pose = self.world.pose(self._state)
            return bool(blocked)
        lat = self.world.lattice
        x, y, yaw = self.pose
        s = self._state
        lattice_yaw = s.ih * lat.layout.turn_rad
        err = yaw - lattice_yaw  # how far the robot's heading is off its lattice heading
        if kind == "step":
            ddx, ddy = lat.displacement[s.ih]
            sign = 1 if action == Action.FORWARD else -1
            dx, dy = sign * ddx * lat.cell_m, sign * ddy * lat.cell_m
            c, si = math.cos(err), math.sin(err)  # the lattice move, in the robot's own frame
            nominal = (c * dx - si * dy, si * dx + c * dy, 0.0)
        elif kind == "turn":
            nominal = (0.0, 0.0, lat.layout.turn_rad * (1 if action == Action.LEFT else -1))
        else:
            nominal = (0.0, 0.0, 0.0)
        out = actuate(self.realism, self.pose, nominal, kind, self._rng, self._turn_scale)
        self._last_kind = kind if not out.slipped else "stay"
        self.slips += int(out.slipped)
        if out.slipped or kind == "stay":
            return False
        nx, ny, nyaw = out.pose
        target = self.world.nearest_state(nx, ny, nyaw)
        free = bool(free_mask(np.array([nx]), np.array([ny]), nyaw, self._footprint, lat.layout.solids)[0])
        if not free or target not in lat.index:
            self._last_kind = "stay"
            return True
        self.pose = (nx, ny, wrap_yaw(nyaw))
        self._state = target
        return False

    def jpeg(self, camera: str | None = None) -> bytes:
        """This step's frame of `camera` (the robot's by default), as the camera wrote it."""
        cam = camera or self.world.robot_camera
        if self.exact:
            return self.world.jpeg(self._state, cam)
        if cam not in self._frames:
            blur = blur_for(self.realism, self._last_kind, self.world.image_size)
            self._frames[cam] = self._camera.frame(self.pose, cam, self.steps, blur=blur)
        return self._frames[cam]

    def image(self, camera: str | None = None) -> np.ndarray:
        """This step's frame decoded, (H, W, 3) uint8 RGB."""
        if self.exact:
            return self.world.render(self._state, camera or self.world.robot_camera)
        return decode_jpeg(self.jpeg(camera))


class PersonPath:
    """A person walking a lattice path with a camera rig: where each step's frames were taken."""

    def __init__(self, world: World, realism: Realism, steps: int, key: Key) -> None:
        self.world, self.realism, self.key = world, realism, tuple(key)
        self.offsets = person_path(realism, steps, *self.key)
        self._camera = _Camera(world, realism, "demo", self.key, sample_lighting(realism, *self.key, "demo"))

    def pose(self, step: int, state: State) -> tuple[float, float, float]:
        """The person's true pose at step `step`, standing near lattice state `state`."""
        x, y, yaw = self.world.pose(state)
        o = self.offsets[step] if step < len(self.offsets) else Offset()
        return (x + o.dx_m, y + o.dy_m, wrap_yaw(yaw + math.radians(o.dyaw_deg)))

    def jpeg(self, step: int, state: State, camera: str) -> bytes:
        """Step `step`'s frame of `camera`, the person standing near `state`."""
        if self.realism.person_exact:
            return self.world.jpeg(state, camera)
        o = self.offsets[step] if step < len(self.offsets) else Offset()
        return self._camera.frame(self.world.pose(state), camera, step, offset=o)

    def frames(self, step: int, state: State) -> Callable[[str], bytes]:
        """camera -> step `step`'s frame (for EpisodeRecorder.observe)."""
        return lambda camera: self.jpeg(step, state, camera)


def goal_photo_pose(world: World, realism: Realism, state: State, key: Key) -> tuple[float, float, float]:
    """Where the goal photo of `state` was taken: the person's true pose (x_m, y_m, yaw_rad), off the
    lattice by the person knobs. Under the photo-pose protocol this, not the lattice state, is the
    goal (env.py)."""
    x, y, yaw = world.pose(state)
    if realism.person_exact:
        return (x, y, yaw)
    o = person_path(realism, 1, *tuple(key), "goal")[0]
    return (x + o.dx_m, y + o.dy_m, wrap_yaw(yaw + math.radians(o.dyaw_deg)))


def goal_photo(world: World, realism: Realism, state: State, camera: str, key: Key) -> bytes:
    """The goal photo of `state`: a person standing there with `camera`'s mount, at another time
    of day and with another device than the robot's (each episode's own), JPEG as that device
    writes it (the world's cached JPEG where no knob touches a person's frames), then saved once
    more at `goal_jpeg` where that knob is set."""
    if realism.person_exact:
        data = world.jpeg(state, camera)
    else:
        key = tuple(key)
        offset = person_path(realism, 1, *key, "goal")[0]
        cam = _Camera(
            world,
            realism,
            f"goal{'/'.join(str(k) for k in key)}",
            (*key, "goal"),
            sample_lighting(realism, *key, "goal"),
        )
        data = cam.frame(world.pose(state), camera, 0, offset=offset)
    if realism.goal_jpeg:
        data = encode_jpeg(decode_jpeg(data), realism.goal_jpeg, chroma_420=True)
    return data
