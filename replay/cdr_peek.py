"""The few fields replay needs, read straight from little-endian CDR bytes.

rosbags' decoder builds nested message objects (~10 µs each); a replay touches
every frame, step, pose and action of a log once, so it reads these fields in
place instead. Each function returns None when the bytes are not laid out as
expected (big-endian, foreign definitions); the caller then decodes with the
typestore. `tests/test_replay_rerun.py` checks them against rosbags.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

NS_PER_S = 1_000_000_000
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_ACTION = struct.Struct("<IBB2xfB")  # step, action, source, (pad), confidence, blocked
_POSE = struct.Struct("<7d")


class ImageView(NamedTuple):
    stamp_ns: int
    format: str
    data: memoryview


class StepPeek(NamedTuple):
    stamp_ns: int
    index: int  # type: ignore[assignment]  # the step's index, shadowing tuple.index on purpose


class ActionPeek(NamedTuple):
    stamp_ns: int
    step: int
    action: int
    source: int
    confidence: float
    blocked: bool


class PosePeek(NamedTuple):
    stamp_ns: int
    x: float
    y: float
    yaw: float


def _align(off: int, n: int) -> int:
    """CDR aligns relative to the end of the 4-byte encapsulation header."""
    return off + (-(off - 4)) % n


def _header(data: bytes) -> tuple[int, int]:
    """(stamp_ns, offset after frame_id) of a message that starts with a std_msgs/Header."""
    sec, nsec = _STAMP.unpack_from(data, 4)
    off = 12
    off += 4 + _U32.unpack_from(data, off)[0]
    return sec * NS_PER_S + nsec, off


def _little_endian(data: bytes, min_len: int) -> bool:
    return len(data) >= min_len and data[0] == 0 and data[1] == 1


def compressed_image(data: bytes) -> ImageView | None:
    """sensor_msgs/CompressedImage: (stamp, format, image bytes without a copy)."""
    try:
        if not _little_endian(data, 24):
            return None
        stamp, off = _header(data)
        off = _align(off, 4)
        n = _U32.unpack_from(data, off)[0]
        fmt = bytes(data[off + 4 : off + 3 + n]).decode()
        off = _align(off + 4 + n, 4)
        size = _U32.unpack_from(data, off)[0]
        off += 4
        if off + size != len(data):
            return None
        return ImageView(stamp, fmt, memoryview(data)[off:])
    except (struct.error, UnicodeDecodeError):
        return None


def step(data: bytes) -> StepPeek | None:
    """legnav_msgs/Step: (stamp, index)."""
    try:
        if not _little_endian(data, 20):
            return None
        stamp, off = _header(data)
        off = _align(off, 4)
        if off + 4 != len(data):
            return None
        return StepPeek(stamp, _U32.unpack_from(data, off)[0])
    except struct.error:
        return None


def nav_action(data: bytes) -> ActionPeek | None:
    """legnav_msgs/NavAction: (stamp, step, action, source, confidence, blocked)."""
    try:
        if not _little_endian(data, 20):
            return None
        stamp, off = _header(data)
        off = _align(off, 4)
        if off + _ACTION.size != len(data):
            return None
        s, a, src, conf, blocked = _ACTION.unpack_from(data, off)
        return ActionPeek(stamp, s, a, src, conf, bool(blocked))
    except struct.error:
        return None


def pose_stamped(data: bytes) -> PosePeek | None:
    """geometry_msgs/PoseStamped: (stamp, x, y, yaw about +z)."""
    try:
        if not _little_endian(data, 20):
            return None
        stamp, off = _header(data)
        off = _align(off, 8)
        if off + _POSE.size != len(data):
            return None
        x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(data, off)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return PosePeek(stamp, x, y, yaw)
    except struct.error:
        return None
