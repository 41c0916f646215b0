"""What a file given as a camera or a video is, looked at before FFmpeg opens it.

OpenCV's FFmpeg backend opens nearly anything as a video: a text file plays as a
"tty" video of its characters, a PNG or a JPEG as a video of one frame. legnav asks
for cameras and videos, so a file is first sniffed (its first bytes), and one that
is plainly something else is refused in one line naming what was found. Text that
FFmpeg plays as a stream description (an HLS playlist, an SDP file, an ffconcat
list) passes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

IMAGE_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89PNG\r\n\x1a\n", "PNG"),
    (b"\xff\xd8\xff", "JPEG"),
    (b"GIF87a", "GIF"),
    (b"GIF89a", "GIF"),
    (b"BM", "BMP"),
    (b"II*\x00", "TIFF"),
    (b"MM\x00*", "TIFF"),
    (b"\x00\x00\x00\x0cjP  ", "JPEG 2000"),
)
"""Leading bytes of still-image formats (an animated GIF is still refused: legnav wants a video)."""
STREAM_TEXT = (b"#EXTM3U", b"v=0", b"ffconcat version")
"""Text files FFmpeg plays as streams: HLS playlists, SDP descriptions, ffconcat lists."""


def not_a_video(path: str | Path) -> str | None:
    """What `path` is when it is plainly not a video: "an empty file", "a text file",
    "a still image (PNG)"; None for anything else (a video, or not a readable file:
    the opener says what is wrong then)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return None
    if not head:
        return "an empty file"
    for magic, name in IMAGE_MAGIC:
        if head.startswith(magic):
            return f"a still image ({name})"
    if head.startswith(b"RIFF") and head[8:12] == b"WEBP":
        return "a still image (WebP)"
    if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(STREAM_TEXT):
        return None
    if b"\x00" not in head:
        try:
            head.decode("utf-8")
        except UnicodeDecodeError as e:
            if e.start < len(head) - 3:  # not just a character cut at the end of the sample
                return None
        return "a text file"
    return None


def single_frame(path: str | Path) -> bool:
    """Whether a video file holds one frame at most: a still image in a format the sniff
    does not know, which FFmpeg's image demuxer opens as a video of one frame (its frame
    count is not to be trusted: a second grab is). Opens a capture of its own."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        return not (cap.isOpened() and cap.grab() and cap.grab())
    finally:
        cap.release()


def same_files(paths: list[Path]) -> tuple[Path, Path] | None:
    """The first two of `paths` that name one file (links and `..` resolved), or None."""

    def same(a: Path, b: Path) -> bool:
        try:
            return os.path.samefile(a, b)
        except OSError:  # one is missing: the same name, then
            return a.resolve() == b.resolve()

    for i, b in enumerate(paths):
        for a in paths[:i]:
            if same(a, b):
                return a, b
    return None


#: Mean absolute difference (0..1) below which two first frames count as one picture (one frame
#: re-encoded differs by ~0.007, frames a sixth of a second apart by ~0.07), and the contrast
#: above which a frame can tell (two lens caps or black frames are alike by chance).
SAME_FRAME = 0.015
TEXTURED = 0.02
THUMB = (64, 48)


def same_bytes(a: Path, b: Path, chunk: int = 1 << 20) -> bool:
    """True when two files hold the same bytes (sizes first, then content)."""
    try:
        if a.stat().st_size != b.stat().st_size:
            return False
        with open(a, "rb") as fa, open(b, "rb") as fb:
            while True:
                x, y = fa.read(chunk), fb.read(chunk)
                if x != y:
                    return False
                if not x:
                    return True
    except OSError:
        return False


def thumbnail(frame_bgr: Any) -> Any:
    """A frame as the small grey picture `same_picture` compares."""
    import cv2

    return cv2.cvtColor(cv2.resize(frame_bgr, THUMB, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY)


def first_thumbnail(path: str | Path) -> Any:
    """The thumbnail of a video's first frame, or None when it has none."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        ok, frame = cap.read()
        return thumbnail(frame) if ok and frame is not None else None
    finally:
        cap.release()


def same_picture(a: Any, b: Any) -> bool:
    """Two thumbnails of one picture (a frame and its re-encoding), and not featureless."""
    import numpy as np

    if a is None or b is None or a.shape != b.shape or float(np.std(a)) / 255 <= TEXTURED:
        return False
    return float(np.mean(np.abs(a.astype(np.float32) - b))) / 255 < SAME_FRAME


def one_video_twice(paths: list[Path], thumbs: list[Any] | None = None) -> str | None:
    """Why two of `paths` are one video (the same bytes under two names, or the same first
    picture), naming them, or None. `thumbs`: their first frames' thumbnails, when decoded already."""
    firsts = thumbs if thumbs is not None else [first_thumbnail(p) for p in paths]
    for i in range(len(paths)):
        for j in range(i + 1, len(paths)):
            a, b = paths[i], paths[j]
            if same_bytes(a, b):
                return f"{a} and {b} are byte-identical copies of one video"
            if same_picture(firsts[i], firsts[j]):
                return f"{a} and {b} start with the same picture (one video twice)"
    return None


__all__ = [
    "IMAGE_MAGIC",
    "STREAM_TEXT",
    "not_a_video",
    "one_video_twice",
    "same_bytes",
    "same_files",
    "same_picture",
    "single_frame",
    "thumbnail",
]
