"""Camera rigs: the robot camera and the three human cameras that bracket it.

Paper Section V: the robot is 60 cm tall with its camera 30 cm above the body,
and the three human (GoPro) cameras are mounted at heights and viewing angles
that "interpolate the robot's perspective". In simulation the perspectives
differ only in the camera's height and pitch (paper: "the difference in the
perspectives lies in the camera vertical position in simulation"), so every
camera sits above the state's (x, y) and looks along its heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import UsageError
from ..schemas import CameraSpec, Role

ROBOT_CAMERA = "robot"
HUMAN_CAMERAS = ("head", "chest", "waist")

#: (name, role, height above the floor in m, downward pitch in deg).
#: Heights 0.75 < 0.90 < 1.25 < 1.60 and pitches 5 < 10 < 15 < 25: the robot's
#: camera lies inside the human rig's range on both axes and equals none of it.
_MOUNTS: tuple[tuple[str, Role, float, float], ...] = (
    (ROBOT_CAMERA, Role.ROBOT, 0.90, 10.0),
    ("head", Role.HUMAN, 1.60, 25.0),
    ("chest", Role.HUMAN, 1.25, 15.0),
    ("waist", Role.HUMAN, 0.75, 5.0),
)

#: Vertical field of view of every camera (square images, so horizontal too).
FOV_DEG = 75.0
NEAR_M = 0.05
FAR_M = 40.0
MIN_IMAGE_SIZE, MAX_IMAGE_SIZE = 16, 1024


def check_image_size(image_size: int) -> int:
    if not isinstance(image_size, int) or not MIN_IMAGE_SIZE <= image_size <= MAX_IMAGE_SIZE:
        raise UsageError(
            f"--image-size must be an integer in {MIN_IMAGE_SIZE}..{MAX_IMAGE_SIZE} "
            f"(128 is the paper's, 64 the fast one), got {image_size!r}"
        )
    return image_size


def make_rig(image_size: int) -> tuple[CameraSpec, ...]:
    """The four cameras of every sim world, robot first."""
    check_image_size(image_size)
    return tuple(
        CameraSpec(name, role, height_m=h, pitch_deg=pitch, width=image_size, height=image_size, fov_deg=FOV_DEG)
        for name, role, h, pitch in _MOUNTS
    )


@dataclass(frozen=True)
class View:
    """Where a camera is and where it looks, in world coordinates (m)."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = FOV_DEG
    near_m: float = NEAR_M
    far_m: float = FAR_M


def camera_view(
    camera: CameraSpec, x_m: float, y_m: float, yaw_rad: float, *, pitch_deg: float = 0.0, roll_deg: float = 0.0
) -> View:
    """The view of `camera` mounted above (x, y), looking along yaw, tilted down by its pitch
    (plus `pitch_deg`, downwards) and rolled by `roll_deg` (clockwise as the camera sees it):
    a swaying rig."""
    pitch = math.radians(camera.pitch_deg + pitch_deg)
    fwd = (math.cos(yaw_rad) * math.cos(pitch), math.sin(yaw_rad) * math.cos(pitch), -math.sin(pitch))
    eye = (x_m, y_m, camera.height_m)
    target = (x_m + fwd[0], y_m + fwd[1], camera.height_m + fwd[2])
    if not roll_deg:
        return View(eye=eye, target=target, fov_deg=camera.fov_deg or FOV_DEG)
    # up = the world's vertical made orthogonal to the view, turned about the view axis
    r = math.radians(roll_deg)
    up0 = (-fwd[0] * fwd[2], -fwd[1] * fwd[2], 1.0 - fwd[2] * fwd[2])
    n = math.sqrt(sum(c * c for c in up0))
    up0 = (up0[0] / n, up0[1] / n, up0[2] / n)
    side = (fwd[1] * up0[2] - fwd[2] * up0[1], fwd[2] * up0[0] - fwd[0] * up0[2], fwd[0] * up0[1] - fwd[1] * up0[0])
    up = tuple(math.cos(r) * u + math.sin(r) * s for u, s in zip(up0, side))
    return View(eye=eye, target=target, up=(up[0], up[1], up[2]), fov_deg=camera.fov_deg or FOV_DEG)
