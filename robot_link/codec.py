"""Payloads of the robot link: the log schemas' CDR bytes, nothing else.

A frame on the wire is byte-for-byte the CompressedImage a log stores, and a
command is the NavAction a log stores, so the tap writes what it receives
unchanged and zenoh-bridge-ros2dds can forward both to ROS 2. The hot-path
layouts are hand-rolled (schemas/cdr.py) and tested byte-equal to rosbags.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import struct

from ..schemas import Action, Source, topics
from ..schemas.cdr import NAV_ACTION_BODY, Reader, Writer, encode_compressed_image

STATUS_TYPE = "legnav_msgs/msg/RobotStatus"
#: Sources a robot accepts commands from.
COMMAND_SOURCES = (Source.TELEOP, Source.POLICY)


class MalformedPayload(ValueError):
    """A payload that is not the message its key promises."""


class StopReason(enum.IntEnum):
    """RobotStatus.stop_reason (msg/RobotStatus.msg)."""

    NONE = 0
    DONE = 1
    TIMEOUT = 2
    CONTROLLER_LOST = 3
    MALFORMED = 4
    COMMANDED = 5
    SHUTDOWN = 6


# -- frames ------------------------------------------------------------------


def encode_frame(camera: str, stamp_ns: int, jpeg: bytes) -> bytes:
    """A camera frame (header.frame_id = camera name, format jpeg)."""
    return encode_compressed_image(int(stamp_ns), jpeg, camera, "jpeg")


@dataclasses.dataclass(frozen=True)
class FrameMsg:
    camera: str
    stamp_ns: int
    jpeg: bytes


def decode_frame(data: bytes) -> FrameMsg:
    """sensor_msgs/CompressedImage: header, format, data."""
    try:
        r = Reader(data)
        stamp, frame_id = r.header()
        r.string()  # format
        jpeg = r.blob()
    except (ValueError, struct.error) as e:
        raise MalformedPayload(f"not a {topics.IMAGE_TYPE}: {e}") from None
    return FrameMsg(frame_id, stamp, jpeg)


# -- commands ----------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Command:
    """One decoded command. `controller` and `session` come from header.frame_id
    (`<controller>/<session>`); `sequence` is NavAction.step."""

    action: Action
    source: Source
    sequence: int
    stamp_ns: int
    controller: str
    session: str
    confidence: float = 1.0


def encode_command(
    *,
    action: Action,
    source: Source,
    sequence: int,
    stamp_ns: int,
    controller: str,
    session: str,
    confidence: float = 1.0,
) -> bytes:
    """legnav_msgs/NavAction: header, step, action, source, confidence, blocked."""
    w = Writer().header(stamp_ns, f"{controller}/{session}").u32(sequence)
    return w.u8(int(action)).u8(int(source)).f32(confidence).u8(0).bytes()


def decode_command(data: bytes) -> Command:
    """Decode and range-check a command; raises MalformedPayload."""
    try:
        r = Reader(data)
        stamp, frame_id = r.header()
        step, action_v, source_v, confidence, _blocked = r.unpack(NAV_ACTION_BODY, 4)  # blocked: meaningless here
        r.end()
    except (ValueError, struct.error) as e:
        raise MalformedPayload(f"not a {topics.ACTION_TYPE}: {e}") from None
    try:
        action = Action(action_v)
        source = Source(source_v)
    except ValueError:
        raise MalformedPayload(f"action {action_v} / source {source_v} out of range") from None
    if source not in COMMAND_SOURCES:
        raise MalformedPayload(f"source {source.name} is not a command source")
    controller, sep, session = frame_id.partition("/")
    if not sep or not _ID.match(controller) or not _ID.match(session):
        raise MalformedPayload(
            f"header.frame_id {frame_id!r} is not '<controller>/<session>' (each 1-64 letters, digits, '_' or '-')"
        )
    return Command(action, source, step, stamp, controller, session, confidence)


#: A controller or session id in a command's frame_id: a zenoh key segment (keys.check_id).
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


# -- pose and status ---------------------------------------------------------


def encode_pose(stamp_ns: int, pose: tuple[float, float, float], frame_id: str = "world") -> bytes:
    """geometry_msgs/PoseStamped of a planar pose (yaw about +z), as messages.pose_stamped."""
    x, y, yaw = pose
    return (
        Writer()
        .header(stamp_ns, frame_id)
        .f64s(float(x), float(y), 0.0, 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
        .bytes()
    )


def decode_pose(data: bytes) -> tuple[int, tuple[float, float, float]]:
    try:
        r = Reader(data)
        stamp, _ = r.header()
        return stamp, r.planar_pose()
    except (ValueError, struct.error) as e:
        raise MalformedPayload(f"not a {topics.POSE_TYPE}: {e}") from None


@dataclasses.dataclass
class Status:
    """RobotStatus as a plain dataclass (what the agent keeps and publishes)."""

    stamp_ns: int = 0
    controller: str = ""
    last_sequence: int = 0
    last_action: Action = Action.STAY
    last_source: Source = Source.TELEOP
    moving: bool = False
    blocked: bool = False
    stop_reason: StopReason = StopReason.NONE
    executed: int = 0
    rejected_stale: int = 0
    rejected_sequence: int = 0
    rejected_controller: int = 0
    malformed: int = 0
    rejected_no_token: int = 0
    """Commands from a session holding no token of its own (protocol 2; a protocol-1 controller's)."""

    def line(self) -> str:
        """One status line for a terminal."""
        state = "moving" if self.moving else f"stopped ({self.stop_reason.name.lower()})"
        return (
            f"{self.last_action.name:<8} {state:<26} seq {self.last_sequence:<5} executed {self.executed:<5} "
            f"rejected stale/seq/ctl/token {self.rejected_stale}/{self.rejected_sequence}/{self.rejected_controller}/"
            f"{self.rejected_no_token} malformed {self.malformed}"
        )


def encode_status(s: Status) -> bytes:
    """legnav_msgs/RobotStatus (msg/RobotStatus.msg), field by field."""
    w = Writer().header(s.stamp_ns, "").string(s.controller).u32(s.last_sequence)
    w.u8(int(s.last_action)).u8(int(s.last_source)).u8(int(s.moving)).u8(int(s.blocked)).u8(int(s.stop_reason))
    for v in (
        s.executed,
        s.rejected_stale,
        s.rejected_sequence,
        s.rejected_controller,
        s.malformed,
        s.rejected_no_token,
    ):
        w.u32(v)
    return w.bytes()


def decode_status(data: bytes) -> Status:
    """A RobotStatus of protocol 2, or of protocol 1 (no `rejected_no_token`: read as 0)."""
    try:
        r = Reader(data)
        stamp, _ = r.header()
        controller, seq = r.string(), r.u32()
        action, source, moving, blocked, reason = (r.u8() for _ in range(5))
        counters = [r.u32() for _ in range(5)]
        if len(r.data) - r.pos >= 4:
            counters.append(r.u32())
        return Status(
            stamp,
            controller,
            seq,
            Action(action),
            Source(source),
            bool(moving),
            bool(blocked),
            StopReason(reason),
            *counters,
        )
    except (ValueError, struct.error) as e:
        raise MalformedPayload(f"not a {STATUS_TYPE}: {e}") from None
