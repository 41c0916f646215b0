"""Keep the FDN features of each log's frames on disk, keyed by what made them.

Every UPN trained on FDN features starts by encoding each training frame with
the frozen state encoder F: at the cpu preset ~4 CPU-minutes per 30 000 frames,
as much as a short training run. `legnav experiment paper` trains on 100, 300 and
500 of the same demonstrations with the same FDN, and a rerun or a second
`legnav train imitation` repeats it all, so features are kept per log. The key is
the FDN file's content hash, the log's content hash, the cameras and the image
size, so a retrained FDN or a re-recorded log never reuses stale features.
Layout, beside the frame cache (see frame_cache):

    <frame cache dir>/features/<key[:32]>.npy    float32 (N, d), one row per (step, camera) of the log

Written to a temporary name and renamed, so a reader sees a whole file or none.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ...log.frame_cache import default_cache_dir


def feature_key(fdn_sha256: str, log_sha256: str, cameras: Sequence[str], size: int) -> str:
    """The cache key of F(a log's frames): FDN weights, the log, cameras, size."""
    h = hashlib.sha256()
    for part in (fdn_sha256, log_sha256, "|", *cameras, "|", str(size)):
        h.update(part.encode() + b"\0")
    return h.hexdigest()


def cached_features(
    key: str, rows: int, compute: Callable[[], np.ndarray], cache_dir: str | Path | None = None
) -> np.ndarray:
    """Features stored under `key` if a whole entry with `rows` rows exists, else
    `compute()` (an (rows, d) array), stored for next time."""
    root = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / "features"
    path = root / f"{key[:32]}.npy"
    if path.exists():
        try:
            feats = np.load(path)
            if feats.shape[0] == rows:
                return feats
        except (OSError, ValueError, EOFError):
            pass  # unreadable entry: recompute and replace it
    feats = np.ascontiguousarray(compute(), dtype=np.float32)
    root.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, feats)
    os.replace(tmp, path)
    return feats
