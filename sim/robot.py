"""The kinematic Laikago: pybullet_data's URDF in a standing pose, placed, never simulated.

Paper Section V: "We put a simulated Laikago in both simulation environments.
The robot is 60cm tall and we mount the camera 30cm above the body" and "for
simplicity, we assume kinematic movements". So the robot is a fixed-base body
moved with resetBasePositionAndOrientation; a thin mast carries the camera
(0.9 m) so third-person views show where the robot camera is.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from .collision import Footprint
from .pybullet_session import connect, pybullet

LAIKAGO_URDF = "laikago/laikago_toes_zup.urdf"
#: (hip, upper leg, lower leg) joint angles of every leg: a relaxed stance that
#: makes the robot 0.61 m tall, as the paper's 60 cm.
STAND_ANGLES_RAD = (0.0, -0.5, 1.0)
#: Clearance added around the measured footprint, m.
FOOTPRINT_MARGIN_M = 0.05
MAST_COLOR = (0.15, 0.15, 0.15, 1.0)
CAMERA_COLOR = (0.9, 0.1, 0.1, 1.0)


def _stand(p: Any, body: int, client: int) -> None:
    n = p.getNumJoints(body, physicsClientId=client)
    for j in range(n):
        info = p.getJointInfo(body, j, physicsClientId=client)
        if info[2] != p.JOINT_REVOLUTE:
            continue
        k = j % 4  # each leg: hip, upper, lower, toe(fixed)
        p.resetJointState(body, j, STAND_ANGLES_RAD[k], physicsClientId=client)


def _bounds(p: Any, body: int, client: int) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = (np.array(v) for v in p.getAABB(body, -1, physicsClientId=client))
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        a, b = p.getAABB(body, j, physicsClientId=client)
        lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    return lo, hi


@functools.cache
def _standing_bounds() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """AABB of the standing robot with its base at the origin (measured once per process)."""
    p = pybullet()
    client = connect()
    try:
        body = p.loadURDF(LAIKAGO_URDF, [0, 0, 0], useFixedBase=True, physicsClientId=client)
        _stand(p, body, client)
        lo, hi = _bounds(p, body, client)
        return tuple(float(v) for v in lo), tuple(float(v) for v in hi)
    finally:
        p.disconnect(physicsClientId=client)


def base_height_m() -> float:
    """Base height that puts the standing robot's feet on the floor."""
    return -_standing_bounds()[0][2]


def body_height_m() -> float:
    lo, hi = _standing_bounds()
    return hi[2] - lo[2]


def laikago_footprint() -> Footprint:
    """The standing Laikago's planar outline, plus FOOTPRINT_MARGIN_M."""
    lo, hi = _standing_bounds()
    raw = Footprint(front_m=hi[0], back_m=-lo[0], half_width_m=max(hi[1], -lo[1]))
    return raw.inflated(FOOTPRINT_MARGIN_M)


class Laikago:
    """The robot body in one PyBullet client, with its camera mast."""

    def __init__(self, client: int, camera_height_m: float) -> None:
        p = pybullet()
        self._p, self._client = p, client
        self.body = p.loadURDF(LAIKAGO_URDF, [0, 0, base_height_m()], useFixedBase=True, physicsClientId=client)
        _stand(p, self.body, client)
        top = body_height_m() - base_height_m()  # body top above the base origin
        mast_len = max(0.05, camera_height_m - base_height_m() - top)
        mast = p.createVisualShape(
            p.GEOM_CYLINDER, radius=0.012, length=mast_len, rgbaColor=MAST_COLOR, physicsClientId=client
        )
        cam = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.04, 0.05, 0.03], rgbaColor=CAMERA_COLOR, physicsClientId=client
        )
        self._mast_z = base_height_m() + top + mast_len / 2
        self._cam_z = camera_height_m
        self.mast = p.createMultiBody(0, -1, mast, [0, 0, self._mast_z], physicsClientId=client)
        self.camera = p.createMultiBody(0, -1, cam, [0, 0, self._cam_z], physicsClientId=client)

    def place(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Put the robot at a planar pose (kinematic: no dynamics, no settling)."""
        p, c = self._p, self._client
        q = p.getQuaternionFromEuler([0.0, 0.0, yaw_rad])
        p.resetBasePositionAndOrientation(self.body, [x_m, y_m, base_height_m()], q, physicsClientId=c)
        p.resetBasePositionAndOrientation(self.mast, [x_m, y_m, self._mast_z], q, physicsClientId=c)
        p.resetBasePositionAndOrientation(
            self.camera,
            [x_m + 0.03 * math.cos(yaw_rad), y_m + 0.03 * math.sin(yaw_rad), self._cam_z],
            q,
            physicsClientId=c,
        )
