"""Topic names and their message types: the single place they are spelled."""

from __future__ import annotations

import re

STEP = "/step"
ACTION = "/action"
POSE = "/pose"
EPISODE = "/episode"
#: A velocity command as a dataset recorded it (vx, wz of a LeRobot `action`), beside the
#: discrete `/action` it was rounded to: the raw number, kept.
CMD_VEL = "/cmd_vel"
#: Labels in a `<log>.labels.mcap` sidecar: not `/action`, so a sidecar opened beside
#: its log (Foxglove merges files by topic) keeps the labels apart from the log's own actions.
LABEL = "/labels/action"
#: Topics a sidecar's labels are read from: LABEL, and `/action` of sidecars written before it.
LABEL_TOPICS = (LABEL, ACTION)

STEP_TYPE = "legnav_msgs/msg/Step"
ACTION_TYPE = "legnav_msgs/msg/NavAction"
EPISODE_TYPE = "legnav_msgs/msg/Episode"
IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
RAW_IMAGE_TYPE = "sensor_msgs/msg/Image"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
CMD_VEL_TYPE = "geometry_msgs/msg/TwistStamped"
IMU_TYPE = "sensor_msgs/msg/Imu"
NAVSAT_TYPE = "sensor_msgs/msg/NavSatFix"

_CAMERA_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_IMAGE_TOPIC = re.compile(r"^/camera/([A-Za-z0-9_]+)/image/compressed$")
_IMU_TOPIC = re.compile(r"^/camera/([A-Za-z0-9_]+)/imu$")
_FIX_TOPIC = re.compile(r"^/camera/([A-Za-z0-9_]+)/gps/fix$")


def check_camera_name(name: str) -> str:
    """Camera names become topic and zenoh key segments: letters, digits, `_`."""
    if not _CAMERA_NAME.match(name):
        raise ValueError(f"camera name {name!r} must be letters, digits or '_'")
    return name


def image_topic(camera: str) -> str:
    return f"/camera/{check_camera_name(camera)}/image/compressed"


def camera_info_topic(camera: str) -> str:
    return f"/camera/{check_camera_name(camera)}/camera_info"


def imu_topic(camera: str) -> str:
    """A camera's own IMU (a GoPro's telemetry): gyro and accelerometer in the camera's frame."""
    return f"/camera/{check_camera_name(camera)}/imu"


def fix_topic(camera: str) -> str:
    """A camera's own GPS fixes."""
    return f"/camera/{check_camera_name(camera)}/gps/fix"


def imu_camera_of(topic: str) -> str | None:
    """The camera name of an IMU topic, or None for any other topic."""
    m = _IMU_TOPIC.match(topic)
    return m.group(1) if m else None


def fix_camera_of(topic: str) -> str | None:
    """The camera name of a GPS fix topic, or None for any other topic."""
    m = _FIX_TOPIC.match(topic)
    return m.group(1) if m else None


def camera_of(topic: str) -> str | None:
    """The camera name of an image topic, or None for any other topic."""
    m = _IMAGE_TOPIC.match(topic)
    return m.group(1) if m else None


#: The message type of each fixed topic.
FIXED_TOPIC_TYPES: dict[str, str] = {
    STEP: STEP_TYPE,
    ACTION: ACTION_TYPE,
    LABEL: ACTION_TYPE,
    POSE: POSE_TYPE,
    EPISODE: EPISODE_TYPE,
    CMD_VEL: CMD_VEL_TYPE,
}


def topic_type(topic: str) -> str:
    """The message type legnav writes on `topic`."""
    if topic in FIXED_TOPIC_TYPES:
        return FIXED_TOPIC_TYPES[topic]
    if camera_of(topic) is not None:
        return IMAGE_TYPE
    if topic.startswith("/camera/") and topic.endswith("/camera_info"):
        return CAMERA_INFO_TYPE
    if imu_camera_of(topic) is not None:
        return IMU_TYPE
    if fix_camera_of(topic) is not None:
        return NAVSAT_TYPE
    raise KeyError(f"no legnav message type for topic {topic!r}")
