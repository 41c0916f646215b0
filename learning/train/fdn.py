"""`legnav train fdn`: train the FDN on aligned multi-camera steps of log folders.

Read top to bottom: options, data, model, loop, checkpoint. Runs unchanged under
`torchrun --nproc_per_node=N` (the global batch is split across ranks).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ...errors import LegnavError, UsageError
from ...schemas import Role
from .budget import Budget, LoopBar
from ..models.checkpoint import load_checkpoint, save_checkpoint
from ..data.datasets import AlignedPairs, Split, StepTable, split_episodes
from ..models.device import autocast, pick_device, resolve_precision, set_threads
from .distributed import DistInfo, StepBatches, barrier, current, init_distributed
from ..models.fdn import FDN, FDNConfig, preset, to_input, to_uint8
from .losses import fdn_loss
from ..options import TrainFDNOptions  # declared with the other commands' options (light, for the CLI)

log = logging.getLogger("legnav")


@dataclass
class TrainResult:
    model: nn.Module
    step: int
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0
    images_per_s: float = 0.0


class FDNObjective(nn.Module):
    """The FDN plus its loss in one forward, so DDP sees every parameter use."""

    def __init__(self, fdn: FDN) -> None:
        super().__init__()
        self.fdn = fdn

    def forward(self, x: torch.Tensor, ids: torch.Tensor) -> tuple[torch.Tensor, ...]:
        cfg = self.fdn.cfg
        out = fdn_loss(self.fdn, x, ids, kind=cfg.loss, margin=cfg.triplet_margin, triplet_weight=cfg.triplet_weight)
        zero = out.loss.detach() * 0
        pred = out.pred_iq if out.pred_iq is not None else x[:, 0] * 0
        return (
            out.loss,
            (out.cycle if out.cycle is not None else zero),
            (out.triplet if out.triplet is not None else zero),
            pred,
        )


def _config_and_state(opts: TrainFDNOptions) -> tuple[FDNConfig, dict[str, Any] | None]:
    out = Path(opts.output)
    if opts.resume:
        if not out.exists():
            raise UsageError(f"--resume: {out} does not exist yet (train without --resume first)")
        payload = load_checkpoint(out, "fdn")
        cfg = FDNConfig.from_dict(payload["config"])
        if opts.loss is not None and cfg.loss != opts.loss:
            raise UsageError(f"--resume: {out} was trained with --loss {cfg.loss}, not {opts.loss}")
        if opts.preset is not None and opts.preset != payload.get("preset"):
            raise UsageError(f"--resume: {out} was trained with --preset {payload.get('preset')}, not {opts.preset}")
        return cfg, payload
    if out.exists() and not opts.force:
        raise UsageError(f"{out} exists; pass --resume to continue it or --force to start again")
    cfg = preset(opts.preset or "cpu", loss=opts.loss or "cycle", batch_size=opts.batch_size, lr=opts.lr)
    return cfg, None


def train_fdn(opts: TrainFDNOptions) -> TrainResult:
    """Train (or continue) an FDN and write its checkpoint to `opts.output` (rank 0)."""
    info = current() if current().enabled else init_distributed()
    set_threads(opts.threads)
    cfg, resumed = _config_and_state(opts)
    preset_name = (opts.preset or "cpu") if resumed is None else resumed.get("preset")
    device = pick_device(info.local_rank, prefer=opts.device)
    precision = resolve_precision(opts.precision, device)
    if cfg.batch_size % info.world_size:
        raise UsageError(f"batch size {cfg.batch_size} does not split over {info.world_size} ranks")
    if opts.steps < 1:
        raise UsageError(f"--steps must be at least 1, got {opts.steps}")

    # -- data ---------------------------------------------------------------------
    table = _load_table(opts, cfg.image_size, info)
    if resumed is not None:
        split = Split.from_dict(resumed["split"])
        cameras = list(resumed["cameras"])
    else:
        split = split_episodes(table.episodes(), val_fraction=opts.val_fraction, seed=opts.seed)
        cameras = list(opts.cameras) if opts.cameras else table.cameras(Role.HUMAN)
    missing = [c for c in cameras if c not in table.cameras()]
    if missing:
        raise UsageError(f"--cameras: {', '.join(missing)} not in the logs (they have {', '.join(table.cameras())})")
    if len(cameras) < 2:
        raise LegnavError(
            f"FDN training needs aligned frames from two or more cameras; the logs have human cameras "
            f"{cameras or 'none'} (all cameras: {', '.join(table.cameras()) or 'none'}); pass --cameras"
        )
    train_set = AlignedPairs(table, cameras=cameras, episodes=split.train)
    val_set = AlignedPairs(table, cameras=cameras, episodes=split.val)
    if len(train_set) == 0:
        raise LegnavError(f"no training steps with frames from two of {', '.join(cameras)} in {' '.join(opts.logs)}")
    batches = StepBatches(len(train_set), cfg.batch_size // info.world_size, info, opts.seed)

    # -- model ----------------------------------------------------------------------
    torch.manual_seed(opts.seed)
    fdn = FDN(cfg).to(device)
    objective: nn.Module = FDNObjective(fdn)
    optimiser = torch.optim.Adam(fdn.parameters(), lr=cfg.lr)
    history: list[dict[str, float]] = []
    start = 0
    prior_cpu_s = prior_wall_s = 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    if resumed is not None:
        prior_cpu_s = float(resumed.get("train_cpu_s", 0.0))
        prior_wall_s = float(resumed.get("train_wall_s", 0.0))
        fdn.load_state_dict(resumed["model"])
        optimiser.load_state_dict(resumed["optimizer"])
        history = list(resumed.get("history", []))
        start = int(resumed["step"])
    if info.enabled:
        objective = nn.parallel.DistributedDataParallel(
            objective,
            device_ids=[device.index] if device.type == "cuda" else None,
            find_unused_parameters=cfg.loss == "triplet",
        )

    def payload(step: int) -> dict[str, Any]:
        return {
            "config": cfg.to_dict(),
            "preset": preset_name,
            "step": step,
            "model": fdn.state_dict(),
            "optimizer": optimiser.state_dict(),
            "split": split.to_dict(),
            "cameras": cameras,
            "image_size": cfg.image_size,
            "history": history,
            "seed": opts.seed,
            "world_size": info.world_size,
            "train_cpu_s": prior_cpu_s + time.process_time() - c0,
            "train_wall_s": prior_wall_s + time.perf_counter() - t0,
        }

    view = None
    if opts.rerun is not None and info.is_main:
        from .training_view import TrainingView

        view = TrainingView(opts.rerun, application="legnav_train_fdn")
    val_batch = (
        val_set.batch(list(range(min(len(val_set), 64))), np.random.default_rng(opts.seed)) if len(val_set) else None
    )

    # -- loop -----------------------------------------------------------------------
    log.info(
        "training FDN (%s, %s loss) on %d steps x %d cameras (%d train / %d val episodes), %s %s, %d rank(s)",
        preset_name, cfg.loss, len(train_set), len(cameras), len(split.train),
        len(split.val), device, precision, info.world_size,
    )  # fmt: skip
    t0, c0 = time.perf_counter(), time.process_time()  # the loop's clock, not data loading
    rate = 0.0
    step = start
    budget = Budget(opts.steps, opts.time_limit_s, opts.cpu_time_limit_s)
    bar = LoopBar(budget, desc=f"FDN {cfg.loss}", initial=start, disable=not (opts.progress and info.is_main))
    try:
        for step in range(start, opts.steps):
            t_step = time.perf_counter()
            b = train_set.batch(batches.indices(step), batches.rng(step))
            x = to_input(torch.from_numpy(b.images), device)
            ids = torch.from_numpy(b.state_ids).to(device)
            with autocast(device, precision):
                loss, cycle, triplet, pred = objective(x, ids)
            optimiser.zero_grad(set_to_none=True)
            loss.float().backward()
            optimiser.step()
            dt = time.perf_counter() - t_step
            images = x.shape[0] * 4 * info.world_size
            rate = images / dt if rate == 0 else 0.9 * rate + 0.1 * images / dt
            done = step + 1
            stop = out_of_time(budget, info)
            last = stop or done == opts.steps
            if info.is_main:
                bar.update(1)
                bar.set_postfix(loss=f"{loss.item():.4f}", img_s=f"{rate:.1f}")
                if done % opts.log_every == 0 or last:
                    row = {
                        "step": done,
                        "loss": loss.item(),
                        "cycle": cycle.item(),
                        "triplet": triplet.item(),
                        "img_s": rate,
                    }
                    if val_batch is not None and (done % (opts.log_every * 10) == 0 or last):
                        row["val_loss"] = validation_loss(fdn, val_batch, device, precision)
                    history.append(row)
                    if view is not None:
                        view.scalars(done, {k: v for k, v in row.items() if k != "step"})
                if view is not None and cfg.loss != "triplet" and (done % opts.figure_every == 0 or last):
                    k = min(4, x.shape[0])
                    cols = [to_uint8(x[:k, 0]), to_uint8(x[:k, 1]), to_uint8(x[:k, 2]), to_uint8(pred[:k].float())]
                    view.figure6(done, [c.numpy() for c in cols])
                if done % opts.checkpoint_every == 0 and not last:
                    save_checkpoint(opts.output, "fdn", payload(done))
            step = done
            if stop:
                break
    finally:
        bar.close()
        if view is not None:
            view.close()
    seconds = time.perf_counter() - t0
    if info.is_main:
        save_checkpoint(opts.output, "fdn", payload(step))
        log.info(
            "saved %s at step %d (%.0f s, %.0f CPU s, %.1f img/s)",
            opts.output, step, seconds, time.process_time() - c0, rate,
        )  # fmt: skip
    barrier(info)
    return TrainResult(fdn, step, history, seconds, rate)


def _load_table(opts: TrainFDNOptions, size: int, info: DistInfo) -> StepTable:
    """Rank 0 fills the frame cache first; the others then only read it."""
    if info.enabled and not info.is_main:
        barrier(info)
    table = StepTable.load(opts.logs, size=size, cache_dir=opts.cache_dir, progress=opts.progress and info.is_main)
    if info.enabled and info.is_main:
        barrier(info)
    return table


def out_of_time(budget: Budget, info: DistInfo) -> bool:
    """Past the wall-clock or CPU-time limit (all ranks stop together)?"""
    if not budget.timed:
        return False
    return _agree_to_stop(budget.over(), info)


def _agree_to_stop(stop: bool, info: DistInfo) -> bool:
    if not info.enabled:
        return stop
    import torch.distributed as dist

    flag = torch.tensor([1.0 if stop else 0.0])
    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
    return bool(flag.item() > 0)


@torch.no_grad()
def validation_loss(fdn: FDN, batch: Any, device: torch.device, precision: str) -> float:
    was_training = fdn.training
    fdn.eval()
    x = to_input(torch.from_numpy(batch.images), device)
    ids = torch.from_numpy(batch.state_ids).to(device)
    with autocast(device, precision):
        out = fdn_loss(
            fdn, x, ids, kind=fdn.cfg.loss, margin=fdn.cfg.triplet_margin, triplet_weight=fdn.cfg.triplet_weight
        )
    fdn.train(was_training)
    return float(out.loss.float().item())
