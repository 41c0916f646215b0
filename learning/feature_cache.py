"""Keep the FDN features of a log set's frames on disk, keyed by what made them.

Every UPN trained on FDN features starts by encoding each training frame with
the frozen state encoder F; `legnav experiment paper` trains five such models on
the same frames with the same FDN, and at the cpu preset the encoding alone is
~4 CPU-minutes per 30 000 frames. The key is the FDN file's content hash, the
frames' (each log's content hash, in order), the cameras and the image size, so
a retrained FDN or a re-recorded log never reuses stale features. Layout, beside
the frame cache (see frame_cache):

    <frame cache dir>/features/<key[:32]>.npy    float32 (N, d), one row per (step, camera)

Written to a temporary name and renamed, so a reader sees a whole file or none.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from .frame_cache import default_cache_dir, file_sha256


def feature_key(fdn_path: str | Path, frame_shas: Sequence[str], cameras: Sequence[str], size: int) -> str:
    """The cache key of F(frames): FDN weights, frames, cameras, size."""
    h = hashlib.sha256()
    for part in (file_sha256(fdn_path), *frame_shas, "|", *cameras, "|", str(size)):
        h.update(part.encode() + b"\0")
    return h.hexdigest()


def cached_features(key: str, rows: int, compute: Callable[[], np.ndarray],
                    cache_dir: str | Path | None = None) -> np.ndarray:
    """Features stored under `key` if a whole entry with `rows` rows exists, else
    `compute()` (an (rows, d) array), stored for next time."""
    root = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / "features"
    path = root / f"{key[:32]}.npy"
    if path.exists():
        try:
            feats = np.load(path, mmap_mode="r")
            if feats.shape[0] == rows:
                return np.array(feats)
        except (OSError, ValueError):
            pass  # unreadable entry: recompute and replace it
    feats = np.ascontiguousarray(compute(), dtype=np.float32)
    root.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, feats)
    os.replace(tmp, path)
    return feats
