"""Files that are not cameras or videos: FFmpeg would open a text file or a still image
as a "video", so `record --camera`, `robot serve --camera` and `ingest` look first and
refuse each in one line naming what they found (exit 2, nothing written). The same
video given twice to `ingest` is refused too: it would align with itself."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from legnav.media import not_a_video


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("media")
    (d / "notes.txt").write_text("shopping list\neggs, milk\nund ein Umlaut: ü\n")
    (d / "empty.mp4").write_bytes(b"")
    cv2.imwrite(str(d / "img.png"), np.full((48, 64, 3), 90, np.uint8))
    cv2.imwrite(str(d / "img.jpg"), np.full((48, 64, 3), 90, np.uint8))
    noise = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    cv2.imwrite(str(d / "img.ppm"), noise)  # binary, and no magic the sniff knows: FFmpeg opens it
    out = cv2.VideoWriter(str(d / "walk.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(20):
        out.write(np.full((48, 64, 3), 10 * i, np.uint8))
    out.release()
    return d


def legnav(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "legnav", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


CASES = [
    (
        ["record", "--camera", "a=notes.txt", "-o", "out.mcap", "--duration", "2", "--quiet"],
        "--camera a=notes.txt: a text file, not a camera or a video",
    ),
    (
        ["record", "--camera", "a=img.png", "-o", "out.mcap", "--duration", "2", "--quiet"],
        "--camera a=img.png: a still image (PNG), not a camera or a video",
    ),
    (
        ["record", "--camera", "a=walk.avi", "--camera", "b=img.ppm", "-o", "out.mcap", "--duration", "2", "--quiet"],
        "--camera b=img.ppm: a single frame (a still image), not a camera or a video",
    ),
    (
        ["record", "--camera", "a=empty.mp4", "-o", "out.mcap", "--duration", "2", "--quiet"],
        "--camera a=empty.mp4: an empty file, not a camera or a video",
    ),
    (
        ["robot", "serve", "--camera", "notes.txt", "--duration", "2"],
        "--camera notes.txt: a text file, not a camera device or a video",
    ),
    (
        ["robot", "serve", "--camera", "img.jpg", "--duration", "2"],
        "--camera img.jpg: a still image (JPEG), not a camera device or a video",
    ),
    (
        ["robot", "serve", "--camera", "img.ppm", "--duration", "2"],
        "--camera img.ppm: a single frame (a still image), not a camera device or a video",
    ),
    (
        ["ingest", "walk.avi", "walk.avi", "--names", "a,b", "-o", "out.mcap"],
        "ingest: walk.avi is given twice; each camera needs its own video",
    ),
    (
        ["ingest", "walk.avi", "../media0/walk.avi", "--names", "a,b", "-o", "out.mcap"],
        "ingest: walk.avi and ../media0/walk.avi are one file; each camera needs its own video",
    ),
    (["ingest", "walk.avi", "notes.txt", "--names", "a,b", "-o", "out.mcap"], "notes.txt: a text file, not a video"),
    (
        ["ingest", "img.png", "walk.avi", "--names", "a,b", "-o", "out.mcap"],
        "img.png: a still image (PNG), not a video",
    ),
]


@pytest.mark.parametrize("argv,said", CASES, ids=[" ".join(c[0][:3]) for c in CASES])
def test_a_file_that_is_not_a_video_is_refused_in_one_line(files: Path, argv: list[str], said: str) -> None:
    before = sorted(p.name for p in files.iterdir())
    if "../media0/walk.avi" in argv and files.name != "media0":
        argv = [a.replace("media0", files.name) for a in argv]
        said = said.replace("media0", files.name)
    out = legnav(*argv, cwd=files)
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.strip() == f"legnav: error: {said}", out.stderr
    assert sorted(p.name for p in files.iterdir()) == before  # no log, no temporary file


def test_a_real_video_still_records(files: Path, tmp_path: Path) -> None:
    out = legnav(
        "record", "--camera", "a=walk.avi", "-o", str(tmp_path / "r.mcap"), "--duration", "1", "--quiet", cwd=files
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "r.mcap").stat().st_size > 0


def test_the_sniff(tmp_path: Path) -> None:
    cases = {
        "playlist.m3u8": (b"#EXTM3U\n#EXT-X-VERSION:3\nseg0.ts\n", None),  # FFmpeg plays it: a stream
        "cam.sdp": (b"v=0\no=- 0 0 IN IP4 127.0.0.1\n", None),
        "cut.txt": (("a" + "é" * 2048).encode(), "a text file"),  # the 4096 bytes read end inside an é
        "latin1.txt": (b"caf\xe9 au lait, " * 50, None),  # not UTF-8: not sure it is text, so FFmpeg decides
        "clip.bin": (bytes(range(256)) * 8, None),
        "anim.gif": (b"GIF89a" + bytes(100), "a still image (GIF)"),
        "pic.webp": (b"RIFF\x00\x00\x00\x00WEBPVP8 " + bytes(64), "a still image (WebP)"),
        "clip.avi": (b"RIFF\x00\x00\x00\x00AVI LIST" + bytes(64), None),
    }
    for name, (data, want) in cases.items():
        (tmp_path / name).write_bytes(data)
        assert not_a_video(tmp_path / name) == want, name
    assert not_a_video(tmp_path / "missing.mp4") is None  # the opener says what is wrong
