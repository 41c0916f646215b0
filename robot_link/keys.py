"""Zenoh key expressions of the robot link: the single place they are spelled.

Every key lives under `legnav/<robot>/`, so one ACL rule or one bridge prefix
covers a robot. Topics map onto ROS 2 names for zenoh-bridge-ros2dds by
dropping the `legnav/<robot>/` prefix (see PROTOCOL.md).
"""

from __future__ import annotations

import re

PREFIX = "legnav"
PROTOCOL_VERSION = 2
"""`info.protocol`: bumped by a change to a key, a payload layout or a safety rule (PROTOCOL.md §8)."""

_SEGMENT = re.compile(r"^[A-Za-z0-9_-]+$")


def check_id(kind: str, value: str) -> str:
    """Robot and controller ids become key segments: letters, digits, `_`, `-`."""
    if not _SEGMENT.match(value):
        raise ValueError(f"{kind} id {value!r} must be letters, digits, '_' or '-'")
    return value


def root(robot: str) -> str:
    return f"{PREFIX}/{check_id('robot', robot)}"


def camera(robot: str, name: str) -> str:
    """sensor_msgs/msg/CompressedImage frames of one camera."""
    return f"{root(robot)}/camera/{name}"


def cameras(robot: str) -> str:
    """Every camera of a robot (subscription key)."""
    return f"{root(robot)}/camera/*"


def camera_name(robot: str, key: str) -> str | None:
    """The camera name of a frame key of `robot`, or None."""
    head = f"{root(robot)}/camera/"
    return key[len(head) :] if key.startswith(head) and "/" not in key[len(head) :] else None


def pose(robot: str) -> str:
    """geometry_msgs/msg/PoseStamped in the robot's odometry/world frame."""
    return f"{root(robot)}/pose"


def cmd(robot: str) -> str:
    """legnav_msgs/msg/NavAction commands, controller -> robot."""
    return f"{root(robot)}/cmd"


def status(robot: str) -> str:
    """legnav_msgs/msg/RobotStatus, robot -> controllers."""
    return f"{root(robot)}/status"


def info(robot: str) -> str:
    """Queryable: the robot's rig and timing as JSON."""
    return f"{root(robot)}/info"


def alive(robot: str) -> str:
    """Liveliness token the robot agent holds while it serves."""
    return f"{root(robot)}/alive"


def controller_alive(robot: str, controller: str, session: str) -> str:
    """Liveliness token one controller session holds while it drives `robot`. The
    session (the `<session>` of its commands' frame_id) is in the key, so the robot ties
    each command to the session that sent it, and another holder of the same controller
    id (a second session, a viewer) cannot keep a dead session's token alive."""
    return f"{root(robot)}/controller/{check_id('controller', controller)}/{check_id('session', session)}"


def controllers(robot: str) -> str:
    """Every controller session token of a robot (liveliness subscription key)."""
    return f"{root(robot)}/controller/*/*"


def protocol1_controllers(robot: str) -> str:
    """Every protocol-1 controller token (`controller/<controller>`, no session) of a robot:
    watched only to say why such a controller's commands are rejected."""
    return f"{root(robot)}/controller/*"


_ROS_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def ros2_topic(robot: str, key: str) -> str:
    """The ROS 2 topic zenoh-bridge-ros2dds (namespace `/legnav/<robot>`) gives a key of
    `robot`: `legnav/laikago/camera/robot` -> `/camera/robot`. ValueError where ROS 2
    cannot name it: a robot id with `-` or a leading digit (§2 allows them, ROS does not)."""
    if not _ROS_NAME.match(robot):
        raise ValueError(f"robot id {robot!r} is not a ROS 2 name (a letter, then letters, digits, '_')")
    head = f"{root(robot)}/"
    if not key.startswith(head):
        raise ValueError(f"{key!r} is not a key of robot {robot!r}")
    parts = key[len(head) :].split("/")
    bad = [p for p in parts if not _ROS_NAME.match(p)]
    if bad:
        raise ValueError(f"key segment {bad[0]!r} of {key!r} is not a ROS 2 name")
    return "/" + "/".join(parts)


def protocol1_controller_of(robot: str, key: str) -> str | None:
    """The controller id of a protocol-1 token key of `robot`, or None."""
    head = f"{root(robot)}/controller/"
    rest = key[len(head) :] if key.startswith(head) else ""
    return rest if rest and "/" not in rest else None


def controller_of(robot: str, key: str) -> tuple[str, str] | None:
    """(controller, session) of a controller token key of `robot`, or None."""
    head = f"{root(robot)}/controller/"
    controller, sep, session = key[len(head) :].partition("/") if key.startswith(head) else ("", "", "")
    return (controller, session) if sep and controller and session and "/" not in session else None
