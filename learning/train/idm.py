"""`legnav train idm`: the inverse dynamics model on robot random walks.

Options, data (walk transitions, split by episode), features (the frozen FDN's F
of every frame, once), model, loop, checkpoint. Runs under torchrun like
`train fdn`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ...errors import CheckpointError, LegnavError, UsageError
from ...schemas import Role
from .budget import Budget, LoopBar
from ..models.checkpoint import load_checkpoint, save_checkpoint
from ..data.datasets import Split, StepTable, Transition, split_episodes, transitions
from ..models.device import autocast, pick_device, resolve_precision, set_threads
from .distributed import StepBatches, barrier, current, init_distributed
from ..models.fdn import FDN
from ...log.frame_cache import file_sha256
from ..models.idm import IDM, IDMConfig, cosine_lr_at, encode_frames
from ..models.fdn import load_fdn
from ..options import IDMInputs, TrainIDMOptions  # declared with the other commands' options (light, for the CLI)
from .fdn import out_of_time

log = logging.getLogger("legnav")


@dataclass
class IDMTrainResult:
    model: IDM
    step: int
    history: list[dict[str, float]] = field(default_factory=list)
    seconds: float = 0.0


@dataclass
class Encoded:
    """Transitions with the FDN features of their frames."""

    features: torch.Tensor
    """(frames, d)"""
    first: torch.Tensor
    """(n,) row of f_t"""
    second: torch.Tensor
    """(n,) row of f_t+1"""
    actions: torch.Tensor
    """(n,) int64"""


def encode_transitions(
    fdn: FDN, table: StepTable, items: list[Transition], *, device: torch.device, precision: str, progress: bool
) -> Encoded:
    """F of every frame the transitions use, each frame once."""
    keys = list(dict.fromkeys([(t.step, t.camera) for t in items] + [(t.next_step, t.camera) for t in items]))
    row = {k: r for r, k in enumerate(keys)}
    feats = encode_frames(fdn, table.gather, keys, device=device, precision=precision, progress=progress)
    return Encoded(
        feats,
        torch.tensor([row[(t.step, t.camera)] for t in items], dtype=torch.long),
        torch.tensor([row[(t.next_step, t.camera)] for t in items], dtype=torch.long),
        torch.tensor([int(t.action) if t.action is not None else -1 for t in items], dtype=torch.long),
    )


def train_idm(opts: TrainIDMOptions) -> IDMTrainResult:
    info = current() if current().enabled else init_distributed()
    set_threads(opts.threads)
    device = pick_device(info.local_rank, prefer=opts.device)
    precision = resolve_precision(opts.precision, device)
    out = Path(opts.output)
    resumed: dict[str, Any] | None = None
    if opts.resume:
        if not out.exists():
            raise UsageError(f"--resume: {out} does not exist yet (train without --resume first)")
        resumed = load_checkpoint(out, "idm")
    elif out.exists() and not opts.force:
        raise UsageError(f"{out} exists; pass --resume to continue it or --force to start again")
    if opts.steps < 1:
        raise UsageError(f"--steps must be at least 1, got {opts.steps}")
    fdn, fdn_payload = load_fdn(opts.fdn, device)
    fdn_sha = file_sha256(opts.fdn)
    if resumed is not None and resumed["fdn_sha256"] != fdn_sha:
        raise UsageError(f"--resume: {out} was trained on a different FDN than {opts.fdn}")

    # -- data ---------------------------------------------------------------------
    if info.enabled and not info.is_main:
        barrier(info)
    table = StepTable.load(
        opts.logs, size=fdn.cfg.image_size, cache_dir=opts.cache_dir, progress=opts.progress and info.is_main
    )
    if info.enabled and info.is_main:
        barrier(info)
    if resumed is not None:
        split = Split.from_dict(resumed["split"])
        cameras = list(resumed["cameras"])
        cfg = IDMConfig.from_dict(resumed["config"])
    else:
        split = split_episodes(table.episodes(), val_fraction=opts.val_fraction, seed=opts.seed)
        cameras = list(opts.cameras) if opts.cameras else table.cameras(Role.ROBOT)
        cfg = IDMConfig(
            feature_dim=fdn.cfg.feature_dim, hidden=opts.hidden,
            lr=opts.lr or IDMConfig.lr, batch_size=opts.batch_size or IDMConfig.batch_size,
        )  # fmt: skip
    if not cameras:
        raise LegnavError(
            f"no robot camera in {' '.join(opts.logs)} (cameras: {', '.join(table.cameras()) or 'none'}); "
            "pass --cameras"
        )
    if cfg.batch_size % info.world_size:
        raise UsageError(f"batch size {cfg.batch_size} does not split over {info.world_size} ranks")
    train_items = transitions(table, cameras=cameras, episodes=split.train)
    val_items = transitions(table, cameras=cameras, episodes=split.val)
    if not train_items:
        raise LegnavError(f"no consecutive steps with an action seen by {', '.join(cameras)} in {' '.join(opts.logs)}")
    show = opts.progress and info.is_main
    train_enc = encode_transitions(fdn, table, train_items, device=device, precision=precision, progress=show)
    val_enc = (
        encode_transitions(fdn, table, val_items, device=device, precision=precision, progress=show)
        if val_items
        else None
    )

    # -- model ----------------------------------------------------------------------
    torch.manual_seed(opts.seed)
    idm = IDM(cfg)
    idm.set_normalisation(train_enc.features)
    idm = idm.to(device)
    optimiser = torch.optim.Adam(idm.parameters(), lr=cfg.lr)
    history: list[dict[str, float]] = []
    start = 0
    if resumed is not None:
        idm.load_state_dict(resumed["model"])
        optimiser.load_state_dict(resumed["optimizer"])
        history = list(resumed.get("history", []))
        start = int(resumed["step"])
    model: nn.Module = idm
    if info.enabled:
        model = nn.parallel.DistributedDataParallel(idm, device_ids=[device.index] if device.type == "cuda" else None)
    batches = StepBatches(len(train_items), cfg.batch_size // info.world_size, info, opts.seed)
    feats = train_enc.features.to(device)

    def payload(step: int) -> dict[str, Any]:
        return {
            "config": cfg.to_dict(),
            "step": step,
            "model": idm.state_dict(),
            "optimizer": optimiser.state_dict(),
            "split": split.to_dict(),
            "cameras": cameras,
            "fdn_path": str(opts.fdn),
            "fdn_sha256": fdn_sha,
            "image_size": fdn.cfg.image_size,
            "history": history,
            "seed": opts.seed,
            "world_size": info.world_size,
        }

    view = None
    if opts.rerun is not None and info.is_main:
        from .training_view import TrainingView

        view = TrainingView(opts.rerun, application="legnav_train_idm")

    # -- loop -----------------------------------------------------------------------
    log.info(
        "training IDM on %d transitions (%d val) from %s, %s, %d rank(s)",
        len(train_items), len(val_items), ", ".join(cameras), device, info.world_size,
    )  # fmt: skip
    t0 = time.perf_counter()
    step = start
    budget = Budget(opts.steps, opts.time_limit_s, opts.cpu_time_limit_s)
    bar = LoopBar(budget, desc="IDM", initial=start, disable=not show)
    try:
        for step in range(start, opts.steps):
            t_step = time.perf_counter()
            idx = torch.tensor(batches.indices(step), dtype=torch.long)
            a = feats[train_enc.first[idx].to(device)]
            b = feats[train_enc.second[idx].to(device)]
            y = train_enc.actions[idx].to(device)
            with autocast(device, precision):
                logits = model(a, b)
            loss = F.cross_entropy(logits.float(), y)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            for group in optimiser.param_groups:
                # over the steps, or over the time when a limit ends the run first
                group["lr"] = cosine_lr_at(cfg.lr, budget.fraction(step), cfg.final_lr_fraction)
            optimiser.step()
            done = step + 1
            stop = out_of_time(budget, info)
            last = stop or done == opts.steps
            if show:
                bar.update(1)
                rate = 2 * len(idx) * info.world_size / max(time.perf_counter() - t_step, 1e-9)
                bar.set_postfix(loss=f"{loss.item():.4f}", img_s=f"{rate:.0f}")
            if info.is_main and (done % opts.log_every == 0 or last):
                row = {"step": done, "loss": loss.item(), "train_acc": float((logits.argmax(1) == y).float().mean())}
                if val_enc is not None:
                    row["val_acc"] = accuracy(idm, val_enc, device)
                history.append(row)
                if view is not None:
                    view.scalars(done, {k: v for k, v in row.items() if k != "step"})
            if info.is_main and done % opts.checkpoint_every == 0 and not last:
                save_checkpoint(out, "idm", payload(done))
            step = done
            if stop:
                break
    finally:
        bar.close()
        if view is not None:
            view.close()
    if info.is_main:
        save_checkpoint(out, "idm", payload(step))
        log.info("saved %s at step %d", out, step)
    barrier(info)
    return IDMTrainResult(idm, step, history, time.perf_counter() - t0)


@torch.no_grad()
def accuracy(idm: IDM, enc: Encoded, device: torch.device) -> float:
    pred = predict(idm, enc, device).argmax(1)
    return float((pred == enc.actions).float().mean())


@torch.no_grad()
def predict(idm: IDM, enc: Encoded, device: torch.device) -> torch.Tensor:
    """Softmax probabilities (n, 5) on the CPU."""
    was = idm.training
    idm.eval()
    feats = enc.features.to(device)
    out = []
    for k in range(0, len(enc.first), 4096):
        a = feats[enc.first[k : k + 4096].to(device)]
        b = feats[enc.second[k : k + 4096].to(device)]
        out.append(torch.softmax(idm(a, b).float(), 1).cpu())
    idm.train(was)
    return torch.cat(out) if out else torch.zeros(0, 5)


def load_idm(path: str | Path, device: torch.device | str = "cpu") -> tuple[IDM, dict[str, Any]]:
    payload = load_checkpoint(path, "idm")
    idm = IDM(IDMConfig.from_dict(payload["config"]))
    idm.load_state_dict(payload["model"])
    return idm.to(device).eval(), payload


def load_fdn_and_idm(opts: IDMInputs) -> tuple[FDN, IDM, dict[str, Any], torch.device, str]:
    """(fdn, idm, the IDM's payload, device, precision) for `label idm` and `eval idm`,
    refused when the IDM was trained on the features of another FDN (its labels would be noise)."""
    device, precision = opts.torch_device()
    fdn, _ = load_fdn(opts.fdn, device)
    idm, payload = load_idm(opts.idm, device)
    if payload.get("fdn_sha256") != file_sha256(opts.fdn):
        raise CheckpointError(
            f"{opts.idm}: trained on the features of another FDN ({payload.get('fdn_path')}), not {opts.fdn}"
        )
    return fdn, idm, payload, device, precision
