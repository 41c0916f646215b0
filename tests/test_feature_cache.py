"""The FDN feature cache: computed once per key, never stale, never half-read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from legnav.learning.feature_cache import cached_features, feature_key


def test_features_are_computed_once_per_key_and_recomputed_when_unusable(tmp_path: Path) -> None:
    calls: list[int] = []

    def compute(n: int = 6) -> np.ndarray:
        calls.append(n)
        return np.arange(n * 4, dtype=np.float32).reshape(n, 4) + len(calls)

    first = cached_features("a" * 64, 6, compute, cache_dir=tmp_path)
    again = cached_features("a" * 64, 6, compute, cache_dir=tmp_path)
    assert len(calls) == 1 and np.array_equal(first, again)
    # Another key (other FDN, frames, cameras or size) is its own entry.
    other = cached_features("b" * 64, 6, compute, cache_dir=tmp_path)
    assert len(calls) == 2 and not np.array_equal(first, other)
    # An entry with the wrong number of rows, or a damaged one, is recomputed and replaced.
    cached_features("a" * 64, 5, lambda: compute(5), cache_dir=tmp_path)
    assert len(calls) == 3
    entry = tmp_path / "features" / f"{'a' * 32}.npy"
    entry.write_bytes(entry.read_bytes()[:40])
    fixed = cached_features("a" * 64, 5, lambda: compute(5), cache_dir=tmp_path)
    assert len(calls) == 4 and fixed.shape == (5, 4)
    assert not list((tmp_path / "features").glob("*.tmp"))


def test_key_changes_with_the_fdn_file_frames_cameras_and_size(tmp_path: Path) -> None:
    fdn = tmp_path / "fdn.pt"
    fdn.write_bytes(b"weights one")
    base = feature_key(fdn, ["s1", "s2"], ["head", "chest"], 64)
    assert feature_key(fdn, ["s1", "s2"], ["head", "chest"], 64) == base
    assert feature_key(fdn, ["s2", "s1"], ["head", "chest"], 64) != base
    assert feature_key(fdn, ["s1", "s2"], ["head"], 64) != base
    assert feature_key(fdn, ["s1", "s2"], ["head", "chest"], 32) != base
    fdn.write_bytes(b"weights two")
    assert feature_key(fdn, ["s1", "s2"], ["head", "chest"], 64) != base
