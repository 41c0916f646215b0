"""Payloads of the robot link: the log schemas' CDR bytes, nothing else.

A frame on the wire is byte-for-byte the CompressedImage a log stores, and a
command is the NavAction a log stores, so the tap writes what it receives
unchanged and zenoh-bridge-ros2dds can forward both to ROS 2.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

from ..schemas import Action, Source, deserialize, messages, serialize, topics
from ..schemas.fast_cdr import encode_compressed_image
from ..schemas.messages import stamp_ns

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
    msg = _decode(data, topics.IMAGE_TYPE)
    return FrameMsg(str(msg.header.frame_id), stamp_ns(msg), bytes(msg.data))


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
    *, action: Action, source: Source, sequence: int, stamp_ns: int, controller: str, session: str,
    confidence: float = 1.0,
) -> bytes:
    msg = messages.nav_action(stamp_ns, sequence, action, source, confidence=confidence)
    msg.header.frame_id = f"{controller}/{session}"
    return serialize(msg, topics.ACTION_TYPE)


def decode_command(data: bytes) -> Command:
    """Decode and range-check a command; raises MalformedPayload."""
    msg = _decode(data, topics.ACTION_TYPE)
    try:
        action = Action(msg.action)
        source = Source(msg.source)
    except ValueError:
        raise MalformedPayload(f"action {msg.action} / source {msg.source} out of range") from None
    if source not in COMMAND_SOURCES:
        raise MalformedPayload(f"source {source.name} is not a command source")
    controller, sep, session = str(msg.header.frame_id).partition("/")
    if not sep or not controller:
        raise MalformedPayload(f"header.frame_id {msg.header.frame_id!r} is not '<controller>/<session>'")
    return Command(action, source, int(msg.step), stamp_ns(msg), controller, session, float(msg.confidence))


# -- pose and status ---------------------------------------------------------


def encode_pose(stamp_ns: int, pose: tuple[float, float, float]) -> bytes:
    return serialize(messages.pose_stamped(stamp_ns, *pose), topics.POSE_TYPE)


def decode_pose(data: bytes) -> tuple[int, tuple[float, float, float]]:
    msg = _decode(data, topics.POSE_TYPE)
    p = msg.pose.position
    return stamp_ns(msg), (float(p.x), float(p.y), messages.yaw_of(msg))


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

    def line(self) -> str:
        """One status line for a terminal."""
        state = "moving" if self.moving else f"stopped ({self.stop_reason.name.lower()})"
        return (
            f"{self.last_action.name:<8} {state:<26} seq {self.last_sequence:<5} executed {self.executed:<5} "
            f"rejected stale/seq/ctl {self.rejected_stale}/{self.rejected_sequence}/{self.rejected_controller} "
            f"malformed {self.malformed}"
        )


def encode_status(s: Status) -> bytes:
    from ..schemas import msg_class

    msg = msg_class(STATUS_TYPE)(
        header=messages.header(s.stamp_ns),
        controller=s.controller,
        last_sequence=s.last_sequence,
        last_action=int(s.last_action),
        last_source=int(s.last_source),
        moving=s.moving,
        blocked=s.blocked,
        stop_reason=int(s.stop_reason),
        executed=s.executed,
        rejected_stale=s.rejected_stale,
        rejected_sequence=s.rejected_sequence,
        rejected_controller=s.rejected_controller,
        malformed=s.malformed,
    )
    return serialize(msg, STATUS_TYPE)


def decode_status(data: bytes) -> Status:
    m = _decode(data, STATUS_TYPE)
    try:
        return Status(
            stamp_ns(m), str(m.controller), int(m.last_sequence), Action(m.last_action), Source(m.last_source),
            bool(m.moving), bool(m.blocked), StopReason(m.stop_reason), int(m.executed), int(m.rejected_stale),
            int(m.rejected_sequence), int(m.rejected_controller), int(m.malformed),
        )
    except ValueError as e:
        raise MalformedPayload(f"status out of range: {e}") from None


def _decode(data: bytes, typename: str) -> Any:
    try:
        return deserialize(data, typename)
    except Exception as e:  # rosbags raises assorted errors on short or garbage input
        raise MalformedPayload(f"not a {typename}: {type(e).__name__}: {e}") from None
