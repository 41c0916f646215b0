"""Little-endian CDR, the ROS 2 serialisation of every logged message, by hand.

rosbags builds nested message objects (10-80 µs a message). The recorder writes
thousands of frames a second, the robot link codes every frame, command, pose
and status, and replay touches every message of a log, so these paths code the
few layouts they need here: a `Writer` and a `Reader` with CDR's alignment, the
image and IMU encoders and the replay peeks. `tests/schemas/test_schemas.py`,
`tests/robot_link/test_link_safety.py` and `tests/replay/test_replay_rerun.py` check every
encoder byte for byte against rosbags and every decoder against its output.
"""

from __future__ import annotations

import functools
import math
import struct
from typing import Any, Callable, NamedTuple, TypeVar, overload

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
NS_PER_S = 1_000_000_000

_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec
_U32 = struct.Struct("<I")
_F32 = struct.Struct("<f")
_POSE = struct.Struct("<7d")  # geometry_msgs/Pose: position xyz, orientation xyzw
#: legnav_msgs/NavAction after its header, 4-aligned: step, action, source, (pad), confidence, blocked.
NAV_ACTION_BODY = struct.Struct("<IBB2xfB")

_T = TypeVar("_T")


def align(offset: int, n: int) -> int:
    """`offset` rounded up to a multiple of `n`, counted from the end of the
    4-byte encapsulation header (where CDR counts it from)."""
    return offset + (-(offset - 4)) % n


@overload
def quaternion_yaw(qx: float, qy: float, qz: float, qw: float) -> float: ...
@overload
def quaternion_yaw(qx: _T, qy: _T, qz: _T, qw: _T, atan2: Callable[[_T, _T], _T]) -> _T: ...
def quaternion_yaw(qx: Any, qy: Any, qz: Any, qw: Any, atan2: Callable[[Any, Any], Any] = math.atan2) -> Any:
    """Yaw (rad) about +z of a unit quaternion: a planar pose's heading. Pass
    `np.arctan2` for arrays of components."""
    return atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _planar_pose_at(data: bytes | memoryview, offset: int) -> tuple[float, float, float]:
    """The geometry_msgs/Pose at `offset` as (x, y, yaw about +z)."""
    x, y, _z, qx, qy, qz, qw = _POSE.unpack_from(data, offset)
    return x, y, quaternion_yaw(qx, qy, qz, qw)


class Writer:
    """Appends fields with their alignment; `bytes()` is the message."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def align(self, n: int) -> "Writer":
        pad = align(len(self.buf), n) - len(self.buf)
        if pad:
            self.buf += b"\x00" * pad
        return self

    def u8(self, v: int) -> "Writer":
        self.buf.append(v & 0xFF)
        return self

    def u32(self, v: int) -> "Writer":
        self.align(4).buf += _U32.pack(v)
        return self

    def f32(self, v: float) -> "Writer":
        self.align(4).buf += _F32.pack(v)
        return self

    def f64s(self, *vs: float) -> "Writer":
        self.align(8).buf += struct.pack(f"<{len(vs)}d", *vs)
        return self

    def string(self, s: str) -> "Writer":
        b = s.encode()
        self.u32(len(b) + 1).buf += b + b"\x00"
        return self

    def header(self, stamp_ns: int, frame_id: str) -> "Writer":
        """std_msgs/Header."""
        self.align(4).buf += _STAMP.pack(*divmod(int(stamp_ns), NS_PER_S))
        return self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


class Reader:
    """Reads fields in order. Raises ValueError (or struct.error) on short or
    bad input: a link payload comes from the network."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes | memoryview) -> None:
        self.data = memoryview(data)
        if len(self.data) < 4 or self.data[0] != 0 or self.data[1] != 1:
            raise ValueError("not little-endian CDR (bad encapsulation header)")
        self.pos = 4

    def _at(self, alignment: int, n: int) -> int:
        """The aligned offset of the next `n` bytes, consumed."""
        pos = align(self.pos, alignment)
        if pos + n > len(self.data):
            raise ValueError(f"payload ends at {len(self.data)} bytes, needs {pos + n}")
        self.pos = pos + n
        return pos

    def u8(self) -> int:
        return self.data[self._at(1, 1)]

    def u32(self) -> int:
        return _U32.unpack_from(self.data, self._at(4, 4))[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            raise ValueError("CDR string without its terminating NUL")
        pos = self._at(1, n)
        if self.data[pos + n - 1] != 0:
            raise ValueError("CDR string not NUL-terminated")
        return bytes(self.data[pos : pos + n - 1]).decode()

    def blob(self) -> bytes:
        """A uint8[]."""
        n = self.u32()
        pos = self._at(1, n)
        return bytes(self.data[pos : pos + n])

    def header(self) -> tuple[int, str]:
        """std_msgs/Header: (stamp_ns, frame_id)."""
        sec, nsec = _STAMP.unpack_from(self.data, self._at(4, _STAMP.size))
        if nsec >= NS_PER_S:
            raise ValueError(f"header.stamp.nanosec {nsec} out of range")
        return sec * NS_PER_S + nsec, self.string()

    def unpack(self, layout: struct.Struct, alignment: int) -> tuple[Any, ...]:
        """Fixed fields in one go (`layout` holds their inner padding)."""
        return layout.unpack_from(self.data, self._at(alignment, layout.size))

    def planar_pose(self) -> tuple[float, float, float]:
        """geometry_msgs/Pose as (x, y, yaw about +z)."""
        return _planar_pose_at(self.data, self._at(8, _POSE.size))

    def end(self) -> None:
        """CDR pads a message to 4 bytes at most; anything more is not this message."""
        if len(self.data) - self.pos > 3:
            raise ValueError(f"{len(self.data) - self.pos} unexpected trailing bytes")


# -- the recorders' hot path ---------------------------------------------------


@functools.lru_cache(maxsize=256)
def _image_middle(frame_id: str, fmt: str) -> bytes:
    """A CompressedImage's bytes between the stamp and the data length: constant per camera."""
    return Writer().header(0, frame_id).string(fmt).align(4).bytes()[len(ENCAPSULATION) + _STAMP.size :]


def encode_compressed_image(stamp_ns: int, data: bytes, frame_id: str = "", fmt: str = "jpeg") -> bytes:
    """sensor_msgs/CompressedImage without a message object (cameras write
    thousands of frames a second), equal to rosbags' `serialize_cdr`."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return b"".join((ENCAPSULATION, _STAMP.pack(sec, nsec), _image_middle(frame_id, fmt), _U32.pack(len(data)), data))


#: sensor_msgs/Imu after its header, 8-aligned: orientation (xyzw) and its covariance, the angular
#: velocity and its covariance, the linear acceleration and its covariance.
_IMU_BODY = struct.Struct("<4d9d3d9d3d9d")
_NO_ORIENTATION = (0.0, 0.0, 0.0, 1.0, -1.0, *([0.0] * 8))  # covariance[0] = -1: no orientation (REP 145)
_UNKNOWN = (0.0,) * 9


@functools.lru_cache(maxsize=256)
def _imu_middle(frame_id: str) -> bytes:
    """An Imu's bytes between the stamp and the orientation: constant per camera."""
    return Writer().header(0, frame_id).align(8).bytes()[len(ENCAPSULATION) + _STAMP.size :]


def encode_imu(stamp_ns: int, frame_id: str, gyro_rad_s: Any, accel_m_s2: Any) -> bytes:
    """sensor_msgs/Imu without an orientation, covariances unknown (0), without a message object
    (a GoPro's telemetry is 200-400 samples a second), equal to rosbags' `serialize_cdr` of
    `messages.imu`."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    body = _IMU_BODY.pack(
        *_NO_ORIENTATION,
        float(gyro_rad_s[0]),
        float(gyro_rad_s[1]),
        float(gyro_rad_s[2]),
        *_UNKNOWN,
        float(accel_m_s2[0]),
        float(accel_m_s2[1]),
        float(accel_m_s2[2]),
        *_UNKNOWN,
    )
    return b"".join((ENCAPSULATION, _STAMP.pack(sec, nsec), _imu_middle(frame_id), body))


# -- replay's peeks: the few fields it needs, read in place ----------------------
# Each returns None when the bytes are not laid out as expected (big-endian,
# foreign definitions, damage); the caller then decodes with the typestore.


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


def _header_end(data: bytes) -> tuple[int, int] | None:
    """(stamp_ns, offset after frame_id) of a little-endian message that starts
    with a std_msgs/Header; None when it is not little-endian."""
    if len(data) < 20 or data[0] != 0 or data[1] != 1:
        return None
    sec, nsec = _STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nsec, 16 + _U32.unpack_from(data, 12)[0]


def peek_compressed_image(data: bytes) -> ImageView | None:
    """sensor_msgs/CompressedImage: (stamp, format, image bytes without a copy)."""
    try:
        if (head := _header_end(data)) is None:
            return None
        stamp, off = head
        off = align(off, 4)
        n = _U32.unpack_from(data, off)[0]
        fmt = bytes(data[off + 4 : off + 3 + n]).decode()
        off = align(off + 4 + n, 4)
        size = _U32.unpack_from(data, off)[0]
        off += 4
        if off + size != len(data):
            return None
        return ImageView(stamp, fmt, memoryview(data)[off:])
    except (struct.error, UnicodeDecodeError):
        return None


def _fixed_body(data: bytes, alignment: int, size: int) -> tuple[int, int] | None:
    """(stamp_ns, body offset) of a header-first message whose body after the header is
    exactly `size` bytes at `alignment`; None when it is not such a message."""
    if (head := _header_end(data)) is None:
        return None
    stamp, off = head
    off = align(off, alignment)
    return (stamp, off) if off + size == len(data) else None


def peek_step(data: bytes) -> StepPeek | None:
    """legnav_msgs/Step: (stamp, index)."""
    try:
        if (body := _fixed_body(data, 4, 4)) is None:
            return None
        return StepPeek(body[0], _U32.unpack_from(data, body[1])[0])
    except struct.error:
        return None


def peek_nav_action(data: bytes) -> ActionPeek | None:
    """legnav_msgs/NavAction: (stamp, step, action, source, confidence, blocked)."""
    try:
        if (body := _fixed_body(data, 4, NAV_ACTION_BODY.size)) is None:
            return None
        s, a, src, conf, blocked = NAV_ACTION_BODY.unpack_from(data, body[1])
        return ActionPeek(body[0], s, a, src, conf, bool(blocked))
    except struct.error:
        return None


def peek_pose_stamped(data: bytes) -> PosePeek | None:
    """geometry_msgs/PoseStamped: (stamp, x, y, yaw about +z)."""
    try:
        if (body := _fixed_body(data, 8, _POSE.size)) is None:
            return None
        return PosePeek(body[0], *_planar_pose_at(data, body[1]))
    except struct.error:
        return None
