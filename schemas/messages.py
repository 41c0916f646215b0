"""Constructors for the messages legnav writes, with units in their names."""

from __future__ import annotations

import math
from typing import Any

from . import topics
from .cdr import NS_PER_S, quaternion_yaw
from .enums import Action, Outcome, Source
from .typestore import msg_class


def _time(stamp_ns: int) -> Any:
    return msg_class("builtin_interfaces/msg/Time")(sec=int(stamp_ns // NS_PER_S), nanosec=int(stamp_ns % NS_PER_S))


def header(stamp_ns: int, frame_id: str = "") -> Any:
    return msg_class("std_msgs/msg/Header")(stamp=_time(stamp_ns), frame_id=frame_id)


def stamp_ns(msg: Any) -> int:
    """header.stamp of any stamped message, in nanoseconds."""
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def compressed_image(stamp_ns: int, jpeg: bytes, frame_id: str = "", fmt: str = "jpeg") -> Any:
    import numpy as np

    return msg_class(topics.IMAGE_TYPE)(
        header=header(stamp_ns, frame_id), format=fmt, data=np.frombuffer(jpeg, dtype=np.uint8)
    )


def step(stamp_ns: int, index: int) -> Any:
    return msg_class(topics.STEP_TYPE)(header=header(stamp_ns), index=index)


def nav_action(
    stamp_ns: int,
    step_index: int,
    action: Action | int,
    source: Source,
    *,
    confidence: float = 1.0,
    blocked: bool = False,
) -> Any:
    return msg_class(topics.ACTION_TYPE)(
        header=header(stamp_ns),
        step=step_index,
        action=int(action),
        source=int(source),
        confidence=float(confidence),
        blocked=bool(blocked),
    )


def pose2d(x_m: float, y_m: float, yaw_rad: float) -> Any:
    return msg_class("geometry_msgs/msg/Pose2D")(x=float(x_m), y=float(y_m), theta=float(yaw_rad))


def pose_stamped(stamp_ns: int, x_m: float, y_m: float, yaw_rad: float, frame_id: str = "world") -> Any:
    """A planar pose as geometry_msgs/PoseStamped (yaw about +z)."""
    geo = "geometry_msgs/msg/"
    q = msg_class(geo + "Quaternion")(x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0))
    p = msg_class(geo + "Point")(x=float(x_m), y=float(y_m), z=0.0)
    return msg_class(topics.POSE_TYPE)(
        header=header(stamp_ns, frame_id), pose=msg_class(geo + "Pose")(position=p, orientation=q)
    )


def twist_stamped(stamp_ns: int, vx_mps: float, wz_radps: float, frame_id: str = "base_link") -> Any:
    """A planar velocity command as geometry_msgs/TwistStamped (vx along the heading, wz about +z)."""
    geo = "geometry_msgs/msg/"
    lin = msg_class(geo + "Vector3")(x=float(vx_mps), y=0.0, z=0.0)
    ang = msg_class(geo + "Vector3")(x=0.0, y=0.0, z=float(wz_radps))
    return msg_class(topics.CMD_VEL_TYPE)(
        header=header(stamp_ns, frame_id), twist=msg_class(geo + "Twist")(linear=lin, angular=ang)
    )


def yaw_of(pose_msg: Any) -> float:
    """Yaw (rad) of a geometry_msgs Pose or PoseStamped."""
    pose = getattr(pose_msg, "pose", pose_msg)
    q = pose.orientation
    return quaternion_yaw(q.x, q.y, q.z, q.w)


def episode(
    stamp_ns: int,
    index: int,
    *,
    start: tuple[float, float, float],
    goal: tuple[float, float, float],
    goal_camera: str = "",
    optimal_distance: int = 0,
    step_limit: int = 0,
    steps_taken: int = 0,
    outcome: Outcome = Outcome.RUNNING,
) -> Any:
    return msg_class(topics.EPISODE_TYPE)(
        header=header(stamp_ns),
        index=index,
        start=pose2d(*start),
        goal=pose2d(*goal),
        goal_camera=goal_camera,
        optimal_distance=optimal_distance,
        step_limit=step_limit,
        steps_taken=steps_taken,
        outcome=int(outcome),
    )


def camera_info(stamp_ns: int, frame_id: str, width: int, height: int, vertical_fov_deg: float) -> Any:
    """A pinhole CameraInfo without distortion, from the vertical field of view (as
    PyBullet's projection takes it), so viewers such as Foxglove's 3D panel can project
    the frames."""
    import numpy as np

    f = (height / 2) / math.tan(math.radians(vertical_fov_deg) / 2)
    cx, cy = width / 2, height / 2
    return msg_class(topics.CAMERA_INFO_TYPE)(
        header=header(stamp_ns, frame_id),
        height=int(height),
        width=int(width),
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array([f, 0, cx, 0, f, cy, 0, 0, 1], dtype=np.float64),
        r=np.eye(3).reshape(-1),
        p=np.array([f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0,
        binning_y=0,
        roi=msg_class("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )


def imu(stamp_ns: int, frame_id: str, gyro_rad_s: Any, accel_m_s2: Any) -> Any:
    """sensor_msgs/Imu without an orientation (covariance[0] = -1, as REP 145 says), rates in
    rad/s and accelerations in m/s^2 in the sensor's frame; unknown covariances are 0."""
    import numpy as np

    vec = msg_class("geometry_msgs/msg/Vector3")
    unknown = np.zeros(9)
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    return msg_class(topics.IMU_TYPE)(
        header=header(stamp_ns, frame_id),
        orientation=msg_class("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=no_orientation,
        angular_velocity=vec(x=float(gyro_rad_s[0]), y=float(gyro_rad_s[1]), z=float(gyro_rad_s[2])),
        angular_velocity_covariance=unknown,
        linear_acceleration=vec(x=float(accel_m_s2[0]), y=float(accel_m_s2[1]), z=float(accel_m_s2[2])),
        linear_acceleration_covariance=unknown,
    )


def navsat_fix(stamp_ns: int, frame_id: str, lat_deg: float, lon_deg: float, alt_m: float, fix: int) -> Any:
    """sensor_msgs/NavSatFix of a GPS sample; `fix` is GoPro's (0 none, 2 2-D, 3 3-D). The
    covariance is unknown (GoPro gives only a dilution of precision)."""
    import numpy as np

    status = msg_class("sensor_msgs/msg/NavSatStatus")(status=0 if fix >= 2 else -1, service=1)
    return msg_class(topics.NAVSAT_TYPE)(
        header=header(stamp_ns, frame_id),
        status=status,
        latitude=float(lat_deg),
        longitude=float(lon_deg),
        altitude=float(alt_m),
        position_covariance=np.zeros(9),
        position_covariance_type=0,
    )
