"""Hand-rolled CDR for sensor_msgs/CompressedImage: the recorders' hot path.

Building a rosbags message object costs ~10 us (nested dataclasses and a numpy
view), as much as the whole bare MCAP write; cameras write thousands of frames a
second, so they encode the bytes directly. `tests/test_schemas.py` checks the
output is byte-identical to the rosbags serialiser.
"""

from __future__ import annotations

import functools
import struct

_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR, little endian
NS_PER_S = 1_000_000_000


def _string(s: bytes, offset: int) -> tuple[bytes, int]:
    """A CDR string at `offset` (relative to the encapsulation end): aligned
    uint32 length including the NUL, the bytes, the NUL."""
    pad = (-offset) % 4
    out = b"\x00" * pad + struct.pack("<I", len(s) + 1) + s + b"\x00"
    return out, offset + len(out)


@functools.lru_cache(maxsize=256)
def _middle(frame_id: str, fmt: str) -> bytes:
    """Everything between the stamp and the data length: constant per camera."""
    frame, offset = _string(frame_id.encode(), 8)
    form, offset = _string(fmt.encode(), offset)
    return frame + form + b"\x00" * ((-offset) % 4)


_STAMP = struct.Struct("<iI")
_LEN = struct.Struct("<I")


def encode_compressed_image(stamp_ns: int, data: bytes, frame_id: str = "", fmt: str = "jpeg") -> bytes:
    """CDR bytes of a CompressedImage, equal to rosbags' `serialize_cdr`."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return b"".join((_CDR_LE, _STAMP.pack(sec, nsec), _middle(frame_id, fmt), _LEN.pack(len(data)), data))
