"""Train the UPN imitation model on labelled demonstrations (paper Section IV-B).

    legnav train imitation --fdn fdn.pt logs/navworld/human -o upn.pt --labels idm --steps 3000

Data: `learning/data/datasets.py`'s `StepTable` + `ImitationWindows` (every (i, i+h, a_i..a_{i+h-1})
with 1 <= h <= H inside an episode, actions from the chosen label source), plus
the paper's augmentations: time-reversed windows (FORWARD<->BACKWARD, LEFT<->RIGHT)
and stay-in-place windows. With an FDN the frames are encoded once by its frozen
state encoder F and training runs on features; `--encoder pixels` (the UPN
baselines) trains the model's own conv encoder on the frames. Start and goal
cameras are drawn per sample among the training cameras, so a window teaches the
same plan from any perspective pair.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ...progress import progress_bar
from ...errors import LegnavError
from ...schemas import REVERSE_ACTION, Action, Role, Source
from .budget import Budget, LoopBar
from ..models.fdn import FDN
from ..models.imitation import UPN, UPNConfig

#: `--labels` values -> the action sources read, in order.
LABEL_SOURCES: dict[str, tuple[Source, ...]] = {
    "expert": (Source.EXPERT,),
    "idm": (Source.IDM,),
    "gui": (Source.GUI,),
    "flow": (Source.FLOW,),
}


@dataclass
class ImitationTrainConfig:
    """How a UPN is trained; saved in its checkpoint beside the model config."""

    steps: int = 3000
    batch_size: int = 32
    """Windows per step through the inner planner (the costly part)."""
    prior_batch_size: int = 256
    """Windows per step for the cheap heads (plan prior, horizon, dynamics) when the
    model has a plan prior: the prior is a goal-conditioned policy and needs far more
    samples than the planner can afford per step."""
    lr: float = 1e-3
    labels: str = "expert"
    """Action source of the demonstrations: expert, idm, gui or flow."""
    cameras: tuple[str, ...] = ()
    """Training cameras; empty = every human camera (every camera if the logs have none)."""
    reverse: bool = True
    """Add time-reversed windows (paper's augmentation)."""
    stay: bool = True
    """Add stay-in-place windows (paper's augmentation)."""
    val_fraction: float = 0.1
    seed: int = 0
    time_limit_s: float | None = None
    """Stop early (and save) after this much CPU time in the loop; for budgeted runs."""
    wall_limit_s: float | None = None
    """Stop early (and save) after this much wall time in the loop (`legnav demo`)."""
    threads: int | None = 1
    """Torch intra-op threads while training (None: leave as is). The model's ops are
    small: on a shared CPU one thread is several times faster than two (bench/mpc.py)."""

    def __post_init__(self) -> None:
        if self.labels not in LABEL_SOURCES:
            raise LegnavError(f"--labels must be one of {', '.join(LABEL_SOURCES)}; got {self.labels!r}")
        if self.steps < 1 or self.batch_size < 1 or self.prior_batch_size < 1 or self.lr <= 0:
            raise LegnavError("--steps, --batch-size and --prior-batch-size must be >= 1 and --lr > 0")
        self.cameras = tuple(self.cameras)


@dataclass(frozen=True)
class TrainWindow:
    """A window over step ids of the table: start, goal, and the h actions between."""

    start: int
    goal: int
    actions: tuple[Action, ...]


def build_windows(
    table: Any, episodes: Sequence[str], *, horizon: int, cfg: ImitationTrainConfig, cameras: Sequence[str]
) -> list[TrainWindow]:
    """Imitation windows of `episodes` plus the augmentations."""
    from ..data.datasets import ImitationWindows

    base = ImitationWindows(
        table, horizon=horizon, sources=LABEL_SOURCES[cfg.labels], start_cameras=cameras, episodes=episodes
    )
    out = [TrainWindow(w.steps[0], w.steps[-1], tuple(w.actions)) for w in base.windows]
    if cfg.reverse:
        out += [TrainWindow(w.goal, w.start, tuple(REVERSE_ACTION[a] for a in reversed(w.actions))) for w in list(out)]
    if cfg.stay:
        firsts = sorted({w.start for w in out})
        rng = np.random.default_rng(cfg.seed)
        for sid in firsts[:: max(1, len(firsts) // max(1, len(out) // (4 * horizon)))]:
            h = int(rng.integers(1, horizon + 1))
            out.append(TrainWindow(sid, sid, (Action.STAY,) * h))
    return out


def _pick_cameras(table: Any, wanted: Sequence[str]) -> list[str]:
    have = table.cameras()
    if wanted:
        missing = [c for c in wanted if c not in have]
        if missing:
            raise LegnavError(f"--cameras: {', '.join(missing)} not in the logs (they have {', '.join(have)})")
        return list(wanted)
    return table.cameras(Role.HUMAN) or have


def table_keys(table: Any, cameras: Sequence[str]) -> list[tuple[int, str]]:
    """Every (step id, camera) of `cameras` that has a frame, in table order."""
    return [(sid, cam) for sid, s in enumerate(table.steps) for cam in cameras if cam in s.rows]


@torch.no_grad()
def encode_frames(
    fdn: FDN, table: Any, keys: Sequence[tuple[int, str]], device: torch.device, *, batch: int = 64
) -> torch.Tensor:
    """F(I) of the frames `keys` ((step id, camera) pairs): (N, d) float32 on the CPU."""
    from ..models.fdn import to_input

    fdn.eval()
    feats = [
        fdn.state(to_input(torch.from_numpy(table.gather(keys[i : i + batch])), device)).float().cpu()
        for i in range(0, len(keys), batch)
    ]
    return torch.cat(feats) if feats else torch.zeros(0, int(fdn.cfg.feature_dim))


def encode_table(
    fdn: FDN,
    table: Any,
    cameras: Sequence[str],
    device: torch.device,
    *,
    fdn_path: str | Path | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> tuple[torch.Tensor, dict[tuple[int, str], int]]:
    """F(I) of every (step, camera) frame of `cameras`: (N, d) features and the index.

    With `fdn_path` each log's features are kept on disk (feature_cache), so models
    trained with the same FDN on the same logs, or on subsets of them (Table II's
    100 / 300 / 500 demonstrations), encode each frame once.
    """
    from ..data.feature_cache import cached_features, feature_key
    from ...log.frame_cache import file_sha256

    keys = table_keys(table, cameras)
    index = {k: i for i, k in enumerate(keys)}
    if fdn_path is None:
        return encode_frames(fdn, table, keys, device), index
    rows_by_log: dict[int, list[int]] = {}
    for i, (sid, _) in enumerate(keys):
        rows_by_log.setdefault(table.steps[sid].log_id, []).append(i)
    feats = torch.zeros(len(keys), int(fdn.cfg.feature_dim))
    fdn_sha = file_sha256(fdn_path)
    for log_id, rows in progress_bar(
        rows_by_log.items(), desc="FDN features", unit="log", disable=not progress, leave=False
    ):
        log_keys = [keys[r] for r in rows]
        key = feature_key(fdn_sha, table.stores[log_id].sha256, cameras, table.size)
        feats[rows] = torch.from_numpy(
            cached_features(
                key, len(rows), lambda: encode_frames(fdn, table, log_keys, device).numpy(), cache_dir=cache_dir
            )
        )
    return feats, index


class _Batches:
    """Draws batches of windows as tensors (features or images)."""

    def __init__(
        self,
        windows: list[TrainWindow],
        table: Any,
        cameras: Sequence[str],
        H: int,
        feats: torch.Tensor | None,
        index: dict[tuple[int, str], int] | None,
    ) -> None:
        self.windows, self.table, self.cameras, self.H = windows, table, list(cameras), H
        self.feats, self.index = feats, index

    def _cam(self, sid: int, rng: np.random.Generator) -> str:
        cams = [c for c in self.cameras if c in self.table.steps[sid].rows]
        return cams[int(rng.integers(len(cams)))]

    def draw(
        self, ks: Sequence[int] | np.ndarray, rng: np.random.Generator, device: torch.device
    ) -> tuple[torch.Tensor, ...]:
        ws = [self.windows[int(k)] for k in ks]
        starts = [(w.start, self._cam(w.start, rng)) for w in ws]
        goals = [(w.goal, self._cam(w.goal, rng)) for w in ws]
        actions = torch.full((len(ws), self.H), int(Action.STAY), dtype=torch.long)
        for b, w in enumerate(ws):
            actions[b, : len(w.actions)] = torch.tensor([int(a) for a in w.actions])
        horizon = torch.tensor([len(w.actions) for w in ws], dtype=torch.long)
        if self.feats is not None and self.index is not None:
            s = self.feats[[self.index[k] for k in starts]]
            g = self.feats[[self.index[k] for k in goals]]
        else:
            s, g = (
                torch.from_numpy(self.table.gather(k)).permute(0, 3, 1, 2).float().div_(255.0) for k in (starts, goals)
            )
        return s.to(device), g.to(device), actions.to(device), horizon.to(device)


def train_imitation(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    fdn_path: str | Path | None,
    model_cfg: UPNConfig | None = None,
    cfg: ImitationTrainConfig | None = None,
    device: str | None = None,
    cache_dir: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train a UPN on the demonstrations in `paths` and save it to `out`.

    With `fdn_path` the model plans in FDN features (`encoder="features"`); without
    it, in its own pixel latents (`encoder="pixels"`). Returns the final metrics.
    """
    from ..models.device import pick_device

    cfg = cfg or ImitationTrainConfig()
    dev = pick_device(prefer=device or "auto")
    threads_before = torch.get_num_threads()
    if cfg.threads is not None and dev.type == "cpu":
        torch.set_num_threads(cfg.threads)
    try:
        return _train(
            paths, out, fdn_path=fdn_path, model_cfg=model_cfg, cfg=cfg, dev=dev, cache_dir=cache_dir, progress=progress
        )
    finally:
        torch.set_num_threads(threads_before)


def _train(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    fdn_path: str | Path | None,
    model_cfg: UPNConfig | None,
    cfg: ImitationTrainConfig,
    dev: torch.device,
    cache_dir: str | Path | None,
    progress: bool,
) -> dict[str, Any]:
    from ..data.datasets import StepTable, split_episodes
    from ..models.fdn import load_frozen_fdn as load_fdn

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    t0 = time.process_time()

    # -- data ------------------------------------------------------------------
    fdn = load_fdn(fdn_path, dev) if fdn_path is not None else None
    base = model_cfg or UPNConfig()
    if fdn is not None:
        mcfg = dataclasses.replace(
            base, encoder="features", feature_dim=fdn.cfg.feature_dim, image_size=fdn.cfg.image_size
        )
    else:
        mcfg = dataclasses.replace(base, encoder="pixels")
    table = StepTable.load(paths, size=mcfg.image_size, cache_dir=cache_dir, progress=progress)
    cameras = _pick_cameras(table, cfg.cameras)
    split = split_episodes(table.episodes(), val_fraction=cfg.val_fraction, seed=cfg.seed)
    train_w = build_windows(table, split.train, horizon=mcfg.horizon, cfg=cfg, cameras=cameras)
    val_cfg = dataclasses.replace(cfg, reverse=False, stay=False)
    val_w = build_windows(table, split.val, horizon=mcfg.horizon, cfg=val_cfg, cameras=cameras) if split.val else []
    if not train_w:
        raise LegnavError(
            f"no imitation windows with {cfg.labels} actions seen by {', '.join(cameras)} in "
            f"{', '.join(map(str, paths))}"
            + (" (label the demonstrations first: `legnav label idm ...`)" if cfg.labels != "expert" else "")
        )
    feats = index = None
    if fdn is not None:
        feats, index = encode_table(fdn, table, cameras, dev, fdn_path=fdn_path, cache_dir=cache_dir, progress=progress)
        del fdn

    # -- model -------------------------------------------------------------------
    model = UPN(mcfg).to(dev)
    if feats is not None:
        model.set_feature_stats(feats.to(dev))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    batches = _Batches(train_w, table, cameras, mcfg.horizon, feats, index)
    val_batches = _Batches(val_w, table, cameras, mcfg.horizon, feats, index) if val_w else None

    # -- loop --------------------------------------------------------------------
    model.train()
    budget = Budget(cfg.steps, cfg.wall_limit_s, cfg.time_limit_s)
    bar = LoopBar(budget, desc=f"train imitation ({mcfg.encoder})", disable=not progress)
    ema: dict[str, float] = {}
    steps_done = 0
    for step in range(cfg.steps):
        if step > 0 and budget.over():
            break
        steps_done = step + 1
        wide = max(cfg.prior_batch_size, cfg.batch_size) if model.prior is not None else cfg.batch_size
        ks = rng.integers(len(train_w), size=min(wide, len(train_w)))
        loss, metrics = model.imitation_loss(*batches.draw(ks, rng, dev), plan_samples=cfg.batch_size)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
        opt.step()
        bar.update()
        for k, v in metrics.items():
            ema[k] = v if k not in ema else 0.95 * ema[k] + 0.05 * v
        if step % 20 == 0:
            bar.set_postfix(ce=f"{ema['ce']:.3f}", acc=f"{ema['acc']:.2f}", dyn=f"{ema['dyn']:.2f}")
    bar.close()

    # -- validation and checkpoint ---------------------------------------------------
    result: dict[str, Any] = {f"train_{k}": round(v, 4) for k, v in ema.items()}
    if val_batches is not None:
        result["val_acc"] = round(evaluate_windows(model, val_batches, dev, seed=cfg.seed), 4)
    result.update(
        steps=steps_done, windows=len(train_w), val_windows=len(val_w), cpu_s=round(time.process_time() - t0, 1)
    )
    save_upn(out, model, cfg, split=split.to_dict(), fdn_path=fdn_path, cameras=cameras, metrics=result)
    return result


@torch.no_grad()
def evaluate_windows(model: UPN, batches: _Batches, device: torch.device, *, seed: int = 0, limit: int = 2048) -> float:
    """Planned-action accuracy (masked) on held-out windows."""
    rng = np.random.default_rng(seed)
    n = min(limit, len(batches.windows))
    correct = total = 0
    model.eval()
    for i in range(0, n, 64):
        s, g, a, h = batches.draw(range(i, min(n, i + 64)), rng, device)
        z0, zg = model.encode(s), model.encode(g)
        logits, _ = model.plan(z0, zg, h)
        mask = torch.arange(model.config.horizon, device=device)[None] < h[:, None]
        correct += int(((logits.argmax(-1) == a) & mask).sum())
        total += int(mask.sum())
    model.train()
    return correct / max(1, total)


def save_upn(path: str | Path, model: UPN, cfg: ImitationTrainConfig, **extra: Any) -> Path:
    """The checkpoint `load_upn` reads (the checkpoint format of models/checkpoint.py, kind "upn"): configs,
    weights and what it was trained on."""
    from ..models.checkpoint import save_checkpoint

    fdn_path = extra.pop("fdn_path", None)
    payload = {
        "config": model.config.to_dict(),
        "train": {**dataclasses.asdict(cfg), "cameras": list(extra.pop("cameras", cfg.cameras))},
        "model": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "fdn_path": "" if fdn_path is None else str(fdn_path),
        **extra,
    }
    return save_checkpoint(path, "upn", payload)
