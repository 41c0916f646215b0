"""A real robot's camera plus a velocity-command seam.

Frames come from an OpenCV device (`0`, `/dev/video2`) or a video file (looped).
Each discrete action becomes a constant body velocity for one action period
(the paper: 1 s), handed to `velocity_command(linear_m_s, angular_rad_s)`:
that callback is where a real Laikago walking controller plugs in. `stop()`
sends (0, 0). The pose is dead-reckoned from the commanded velocities.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Callable

import cv2

from ..errors import UsageError
from ..media import not_a_video, single_frame
from ..schemas import Action, CameraSpec, Role
from .adapter import CapturedFrame, Observation, RobotAdapter

VelocityCommand = Callable[[float, float], None]


class CameraAdapter(RobotAdapter):
    def __init__(
        self,
        source: str | int,
        velocity_command: VelocityCommand,
        *,
        camera: str = "robot",
        height_m: float = 0.9,
        pitch_deg: float = 0.0,
        image_size: int = 128,
        step_m: float = 0.2,
        turn_deg: float = 30.0,
        action_period_s: float = 1.0,
        jpeg_quality: int = 90,
    ) -> None:
        self.source = source
        if isinstance(source, str) and Path(source).is_file() and (what := not_a_video(source)) is not None:
            raise UsageError(f"--camera {source}: {what}, not a camera device or a video")  # FFmpeg would open it
        self._cap = cv2.VideoCapture(source)
        if not self._cap.isOpened():
            raise UsageError(f"--camera {source}: cannot open (not a camera device or readable video file)")
        if isinstance(source, str) and Path(source).is_file() and single_frame(source):
            self._cap.release()
            raise UsageError(f"--camera {source}: a single frame (a still image), not a camera device or a video")
        self._is_file = isinstance(source, str) and not source.startswith("/dev/")
        self._velocity = velocity_command
        self._size = image_size
        self._quality = jpeg_quality
        self.action_period_s = action_period_s
        self._linear = step_m / action_period_s
        self._angular = math.radians(turn_deg) / action_period_s
        self._rig = (
            CameraSpec(camera, Role.ROBOT, height_m=height_m, pitch_deg=pitch_deg, width=image_size, height=image_size),
        )
        self._lock = threading.Lock()  # velocity and pose
        self._cap_lock = threading.Lock()  # the capture device (a slow read never delays a command)
        self._cmd = (0.0, 0.0)
        self._since = time.monotonic()
        self._pose = (0.0, 0.0, 0.0)

    def rig(self) -> tuple[CameraSpec, ...]:
        return self._rig

    def capture(self) -> Observation:
        with self._cap_lock:
            ok, bgr = self._cap.read()
            if not ok and self._is_file:  # loop a video file
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, bgr = self._cap.read()
        t = time.time_ns()
        pose = self.pose()
        if not ok:
            return Observation(t, [], pose)
        bgr = cv2.resize(bgr, (self._size, self._size), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self._quality])
        return Observation(t, [CapturedFrame(self._rig[0].name, t, buf.tobytes())] if ok else [], pose)

    def velocity_for(self, action: Action) -> tuple[float, float]:
        """(linear m/s, angular rad/s) of one action; LEFT turns counter-clockwise."""
        return {
            Action.FORWARD: (self._linear, 0.0),
            Action.BACKWARD: (-self._linear, 0.0),
            Action.LEFT: (0.0, self._angular),
            Action.RIGHT: (0.0, -self._angular),
            Action.STAY: (0.0, 0.0),
        }[Action(action)]

    def _command(self, cmd: tuple[float, float]) -> None:
        with self._lock:
            self._integrate()
            self._cmd = cmd
        self._velocity(*cmd)

    def _integrate(self) -> None:
        now = time.monotonic()
        dt, self._since = now - self._since, now
        v, w = self._cmd
        x, y, yaw = self._pose
        self._pose = (x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw), yaw + w * dt)

    def execute(self, action: Action) -> bool:
        self._command(self.velocity_for(action))
        return False

    def stop(self) -> None:
        self._command((0.0, 0.0))

    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            self._integrate()
            return self._pose

    def describe(self) -> dict[str, str]:
        return {"camera_source": str(self.source)}

    def close(self) -> None:
        self.stop()
        with self._cap_lock:
            self._cap.release()
