"""Scale-out: the same training command under `torchrun --nproc_per_node=N`.

DDP with gloo on CPU and nccl on GPU; a DistributedSampler gives each rank its
share of every epoch; only rank 0 writes checkpoints, rerun files and the bar.
Batches are a pure function of (seed, step, rank), so `--resume` replays the
exact sequence an uninterrupted run would have seen.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DistributedSampler


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def init_distributed() -> DistInfo:
    """Join the process group torchrun describes in the environment (no-op alone)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def current() -> DistInfo:
    """The DistInfo of an already initialised group (e.g. torch.multiprocessing tests)."""
    if dist.is_available() and dist.is_initialized():
        return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", dist.get_rank())))
    return DistInfo()


def barrier(info: DistInfo) -> None:
    if info.enabled:
        dist.barrier()


class _Range(torch.utils.data.Dataset):  # type: ignore[type-arg]
    def __init__(self, n: int) -> None:
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> int:
        return i


class StepBatches:
    """Item indices of training step `s` on this rank: the rank's share of epoch
    0, then epoch 1, ... read as one stream, `batch_size` at a time."""

    def __init__(self, n_items: int, batch_size: int, info: DistInfo, seed: int) -> None:
        if n_items <= 0:
            raise ValueError("no training items")
        self.batch_size = batch_size
        self.seed = seed
        self.info = info
        self._sampler: DistributedSampler[int] = DistributedSampler(
            _Range(n_items), num_replicas=info.world_size, rank=info.rank, shuffle=True, seed=seed, drop_last=False
        )
        self.per_epoch = len(self._sampler)
        self._cache: dict[int, list[int]] = {}

    def _epoch(self, e: int) -> list[int]:
        if e not in self._cache:
            if len(self._cache) > 4:
                self._cache.clear()
            self._sampler.set_epoch(e)
            self._cache[e] = list(self._sampler)
        return self._cache[e]

    def indices(self, step: int) -> list[int]:
        start = step * self.batch_size
        out = []
        for pos in range(start, start + self.batch_size):
            out.append(self._epoch(pos // self.per_epoch)[pos % self.per_epoch])
        return out

    def rng(self, step: int) -> np.random.Generator:
        """Per-batch randomness (pair partners, cameras): also a function of the step."""
        return np.random.default_rng([self.seed, step, self.info.rank])

    def epoch_of(self, step: int) -> float:
        return step * self.batch_size / self.per_epoch
