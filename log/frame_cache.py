"""Decode a log's JPEG frames once, at the training size, into a memory-mapped file.

Training revisits every frame many times; decoding JPEG each time would cost more
than the model on small images. The cache is keyed by the log's content hash and
the size, so a re-recorded log never reuses stale frames and the same log at two
sizes gets two entries. Layout under the cache dir ($LEGNAV_CACHE_DIR/frames,
default ~/.cache/legnav/frames, beside the sim's render cache; or a --cache-dir
flag, used as is):

    <sha256[:32]>-<size>.u8     raw uint8, shape (N, size, size, 3), RGB
    <sha256[:32]>-<size>.json   which (step index, camera) each row holds

Both are written to temporary names and renamed, the index last, so a reader
sees a whole entry or none.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import LogError
from . import StepView, read_steps

CACHE_ENV = "LEGNAV_CACHE_DIR"
CACHE_VERSION = 1


def cache_root() -> Path:
    """legnav's cache folder: `$LEGNAV_CACHE_DIR`, else `~/.cache/legnav`."""
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path.home() / ".cache" / "legnav"


def default_cache_dir() -> Path:
    """The decoded-frame store: `frames/` under `cache_root()`."""
    return cache_root() / "frames"


def file_sha256(path: str | Path) -> str:
    """Content hash of a file (the cache key and the label sidecars' `log_sha256`)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def decode_frame(data: bytes, size: int) -> np.ndarray:
    """JPEG (or PNG) bytes -> (size, size, 3) uint8 RGB; None if undecodable."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        return None  # type: ignore[return-value]
    if bgr.shape[0] != size or bgr.shape[1] != size:
        shrink = bgr.shape[0] > size
        bgr = cv2.resize(bgr, (size, size), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@dataclass
class FrameStore:
    """The decoded frames of one log at one size."""

    log: Path
    sha256: str
    size: int
    frames: np.ndarray
    """(N, size, size, 3) uint8, memory-mapped read-only."""
    rows: dict[tuple[int, str], int]
    """(step index, camera) -> row of `frames`."""
    decoded: int = 0
    """Frames decoded while opening this store (0 on a cache hit)."""

    def row(self, step_index: int, camera: str) -> int | None:
        return self.rows.get((step_index, camera))


def open_frames(
    log: str | Path,
    size: int,
    *,
    cache_dir: str | Path | None = None,
    sha256: str | None = None,
) -> FrameStore:
    """The frame store of `log` at `size`, decoding and caching it on first use
    (`sha256`: the log's content hash, if the caller has computed it)."""
    log = Path(log)
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    sha = sha256 or file_sha256(log)
    key = f"{sha[:32]}-{size}"
    data_path, index_path = root / f"{key}.u8", root / f"{key}.json"
    store = _load(log, sha, size, data_path, index_path)
    if store is not None:
        return store
    return _build(log, sha, size, read_steps(log), root, data_path, index_path)


def _load(log: Path, sha: str, size: int, data_path: Path, index_path: Path) -> FrameStore | None:
    try:
        index = json.loads(index_path.read_text())
    except (OSError, ValueError):
        return None
    if index.get("version") != CACHE_VERSION or index.get("sha256") != sha or index.get("size") != size:
        return None
    count = int(index["count"])
    if not data_path.exists() or data_path.stat().st_size != count * size * size * 3:
        return None
    frames = (
        np.memmap(data_path, dtype=np.uint8, mode="r", shape=(count, size, size, 3))
        if count
        else np.zeros((0, size, size, 3), np.uint8)
    )
    cams = index["cameras"]
    rows = {(int(s), cams[c]): int(r) for s, c, r in index["rows"]}
    return FrameStore(log=log, sha256=sha, size=size, frames=frames, rows=rows)


def _build(
    log: Path, sha: str, size: int, steps: list[StepView], root: Path, data_path: Path, index_path: Path
) -> FrameStore:
    wanted = [(s.index, cam, fr) for s in steps for cam, fr in sorted(s.frames.items())]
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise LogError(root, f"cannot create the frame cache folder: {e.strerror}") from None
    tmp = data_path.with_name(f"{data_path.name}.tmp-{os.getpid()}")
    count = len(wanted)
    cameras = sorted({cam for _, cam, _ in wanted})
    cam_id = {c: i for i, c in enumerate(cameras)}
    rows: dict[tuple[int, str], int] = {}
    if count:
        out = np.memmap(tmp, dtype=np.uint8, mode="w+", shape=(count, size, size, 3))
        for r, (step_index, cam, frame) in enumerate(wanted):
            img = decode_frame(frame.data, size)
            if img is None:
                tmp.unlink(missing_ok=True)
                raise LogError(
                    log, f"step {step_index}, camera {cam!r}: frame is not a decodable image ({frame.format})"
                )
            out[r] = img
            rows[(step_index, cam)] = r
        out.flush()
        del out
    else:
        tmp.write_bytes(b"")
    os.replace(tmp, data_path)
    index = {
        "version": CACHE_VERSION,
        "sha256": sha,
        "size": size,
        "count": count,
        "log": str(log),
        "cameras": cameras,
        "rows": [[s, cam_id[c], r] for (s, c), r in rows.items()],
    }
    tmp_index = index_path.with_name(f"{index_path.name}.tmp-{os.getpid()}")
    tmp_index.write_text(json.dumps(index))
    os.replace(tmp_index, index_path)
    store = _load(log, sha, size, data_path, index_path)
    assert store is not None
    store.decoded = count
    return store
