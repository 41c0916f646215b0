"""The FDN feature cache: computed once per key, never stale, never half-read."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from legnav.learning.data.feature_cache import cached_features, feature_key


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


def test_key_changes_with_the_fdn_the_log_cameras_and_size() -> None:
    base = feature_key("fdn1", "log1", ["head", "chest"], 64)
    assert feature_key("fdn1", "log1", ["head", "chest"], 64) == base
    assert feature_key("fdn2", "log1", ["head", "chest"], 64) != base
    assert feature_key("fdn1", "log2", ["head", "chest"], 64) != base
    assert feature_key("fdn1", "log1", ["chest", "head"], 64) != base
    assert feature_key("fdn1", "log1", ["head"], 64) != base
    assert feature_key("fdn1", "log1", ["head", "chest"], 32) != base


def test_encode_table_reuses_each_logs_features_across_subsets(tmp_path: Path) -> None:
    """A model trained on a subset of the logs (Table II's 100 of 500 demos) reads the
    features the full set cached; the cached features equal a fresh encoding."""
    import torch
    from logfactory import write_walk_log

    from legnav.learning.models.checkpoint import save_checkpoint
    from legnav.learning.data.datasets import StepTable
    from legnav.learning.models.fdn import FDN, preset
    from legnav.learning.train.imitation import encode_table

    torch.manual_seed(0)
    fdn = FDN(preset("tiny")).eval()
    fdn_path = save_checkpoint(tmp_path / "fdn.pt", "fdn", {"config": fdn.cfg.to_dict(), "model": fdn.state_dict()})
    logs = [write_walk_log(tmp_path / f"ep{i}.mcap", steps=3 + i) for i in range(3)]
    cache = tmp_path / "cache"
    full = StepTable.load(logs, size=32, cache_dir=cache, progress=False)
    cams = full.cameras()
    plain, index = encode_table(fdn, full, cams, torch.device("cpu"), progress=False)
    cached, index2 = encode_table(
        fdn, full, cams, torch.device("cpu"), fdn_path=fdn_path, cache_dir=cache, progress=False
    )
    assert index == index2 and torch.allclose(plain, cached, atol=1e-5)
    assert len(list((cache / "features").glob("*.npy"))) == 3  # one entry per log

    sub = StepTable.load(logs[1:], size=32, cache_dir=cache, progress=False)
    entries = {p: p.stat().st_mtime_ns for p in (cache / "features").glob("*.npy")}
    again, sub_index = encode_table(
        fdn, sub, cams, torch.device("cpu"), fdn_path=fdn_path, cache_dir=cache, progress=False
    )
    assert {p: p.stat().st_mtime_ns for p in (cache / "features").glob("*.npy")} == entries  # nothing re-encoded
    offset = sum(1 for sid, _ in index if full.steps[sid].log_id == 0)
    for (sid, cam), row in sub_index.items():
        assert torch.equal(again[row], cached[index[(sid + len(full.steps) - len(sub.steps), cam)]])
    assert again.shape[0] == cached.shape[0] - offset
