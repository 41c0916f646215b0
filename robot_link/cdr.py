"""Hand-rolled little-endian CDR for the link's small fixed messages.

rosbags builds nested message objects (~20-80 us a message); on the link's hot
path (every frame, command, pose and status) that is most of the cost, so the
link encodes and decodes these layouts directly. `tests/test_link_safety.py`
checks every encoder byte-for-byte against the rosbags serialiser and every
decoder against rosbags' output, so the bytes on the wire stay the log's.
Alignment is relative to the end of the 4-byte encapsulation header.
"""

from __future__ import annotations

import struct

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian
NS_PER_S = 1_000_000_000


class Writer:
    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def _align(self, n: int) -> None:
        pad = (-(len(self.buf) - 4)) % n
        if pad:
            self.buf += b"\x00" * pad

    def u8(self, v: int) -> "Writer":
        self.buf.append(v & 0xFF)
        return self

    def u32(self, v: int) -> "Writer":
        self._align(4)
        self.buf += struct.pack("<I", v)
        return self

    def f32(self, v: float) -> "Writer":
        self._align(4)
        self.buf += struct.pack("<f", v)
        return self

    def f64s(self, *vs: float) -> "Writer":
        self._align(8)
        self.buf += struct.pack(f"<{len(vs)}d", *vs)
        return self

    def string(self, s: str) -> "Writer":
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"
        return self

    def header(self, stamp_ns: int, frame_id: str) -> "Writer":
        sec, nsec = divmod(int(stamp_ns), NS_PER_S)
        self._align(4)
        self.buf += struct.pack("<iI", sec, nsec)
        return self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


class Reader:
    """Raises ValueError (struct.error, UnicodeDecodeError) on short or bad input."""

    def __init__(self, data: bytes | memoryview) -> None:
        self.data = memoryview(data)
        if len(self.data) < 4 or bytes(self.data[:2]) != b"\x00\x01":
            raise ValueError("not little-endian CDR (bad encapsulation header)")
        self.pos = 4

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def _take(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise ValueError(f"payload ends at {len(self.data)} bytes, needs {self.pos + n}")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u8(self) -> int:
        return self._take(1)[0]

    def u32(self) -> int:
        self._align(4)
        return int(struct.unpack("<I", self._take(4))[0])

    def f32(self) -> float:
        self._align(4)
        return float(struct.unpack("<f", self._take(4))[0])

    def f64s(self, n: int) -> tuple[float, ...]:
        self._align(8)
        return struct.unpack(f"<{n}d", self._take(8 * n))

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            raise ValueError("CDR string without its terminating NUL")
        raw = self._take(n)
        if raw[n - 1] != 0:
            raise ValueError("CDR string not NUL-terminated")
        return bytes(raw[: n - 1]).decode()

    def blob(self) -> bytes:
        n = self.u32()
        return bytes(self._take(n))

    def header(self) -> tuple[int, str]:
        self._align(4)
        sec, nsec = struct.unpack("<iI", self._take(8))
        if nsec >= NS_PER_S:
            raise ValueError(f"header.stamp.nanosec {nsec} out of range")
        return sec * NS_PER_S + nsec, self.string()

    def end(self) -> None:
        # CDR pads a message to 4 bytes at most; anything more is not this message
        if len(self.data) - self.pos > 3:
            raise ValueError(f"{len(self.data) - self.pos} unexpected trailing bytes")
