"""`legnav label flow`: action labels from dense optical flow, no training.

The automatic labelling the paper proposes: between the frames of consecutive
steps, OpenCV's Farneback flow (started from zero and from the best global
horizontal shift, keeping the one that explains the pair better; a 30° turn
moves the image by a third of its width) is summarised by an affine fit
(u = a0 + a1 x + a2 y, v = b0 + b1 x + b2 y, x and y in [-1, 1] about the image
centre). Expansion (a1 + b2 > 0) is moving forward, contraction backward; a
horizontal shift a0 larger than the expansion is a turn (scene moving right in
the image is the camera turning left); a small median flow is staying. Each
camera of a step votes with its confidence. `label_demonstrations` is the command.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ...errors import LogError
from ...log import read_steps
from ...schemas import Action, Role, Source
from ...log.labels import Label, check_unlocked
from ..data.log_kinds import require_demonstrations
from ..options import LabelFlowOptions

_log = logging.getLogger("legnav")


@dataclass(frozen=True)
class FlowConfig:
    max_side: int = 128
    """Frames are downscaled to at most this many pixels a side first."""
    stay_fraction: float = 0.004
    """Median flow below this fraction of the image width is STAY."""
    turn_ratio: float = 1.0
    """A turn when |horizontal shift| > turn_ratio * |expansion| (both dimensionless)."""


@dataclass(frozen=True)
class FlowMotion:
    shift_x: float
    """a0: horizontal image motion at the centre, in half-widths."""
    expansion: float
    """a1 + b2: divergence of the flow (> 0 expanding)."""
    magnitude: float
    """Median flow length, as a fraction of the width."""


def _gray(data: bytes, max_side: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ValueError("undecodable frame")
    scale = max_side / max(img.shape)
    if scale < 1:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return img


def global_shift(a: np.ndarray, b: np.ndarray) -> int:
    """The horizontal shift s (pixels) that best maps `a` onto `b` (b(x) ~ a(x - s)),
    searched over half the width: a turn moves the whole image sideways by more
    than Farneback's pyramid can follow on small frames."""
    h, w = a.shape
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    best, best_err = 0, np.inf
    for s in range(-(w // 2), w // 2 + 1):
        if s >= 0:
            err = float(np.abs(fa[:, : w - s] - fb[:, s:]).mean())
        else:
            err = float(np.abs(fa[:, -s:] - fb[:, : w + s]).mean())
        if err < best_err - 1e-6 or (abs(err - best_err) <= 1e-6 and abs(s) < abs(best)):
            best, best_err = s, err
    return best


def _farneback(a: np.ndarray, b: np.ndarray, shift_px: int) -> np.ndarray:
    h, w = a.shape
    init = np.zeros((h, w, 2), np.float32)
    init[..., 0] = shift_px
    return cv2.calcOpticalFlowFarneback(a, b, init, 0.5, 4, max(9, w // 8) | 1, 3, 5, 1.1, cv2.OPTFLOW_USE_INITIAL_FLOW)


def warp_error(a: np.ndarray, b: np.ndarray, flow: np.ndarray) -> float:
    """Mean |a(x) - b(x + flow(x))| over pixels that stay inside `b`: how well a
    flow explains the pair (inf when most of it leaves the image)."""
    h, w = a.shape
    gx, gy = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx, my = gx + flow[..., 0], gy + flow[..., 1]
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    if inside.mean() < 0.3:
        return float("inf")
    warped = cv2.remap(b, mx, my, cv2.INTER_LINEAR)
    return float(np.abs(warped.astype(np.float32) - a.astype(np.float32))[inside].mean())


def measure(a: np.ndarray, b: np.ndarray) -> FlowMotion:
    """Affine summary of the Farneback flow from gray image `a` to `b`. Farneback
    runs from zero and from the best global horizontal shift; the flow with the
    smaller warp error wins (on NavWorld robot walks: 64 % of actions right from
    zero alone, 91 % from the shift alone, 98 % choosing)."""
    h, w = a.shape
    candidates = [_farneback(a, b, 0)]
    shift = global_shift(a, b)
    if shift:
        candidates.append(_farneback(a, b, shift))
    flow = min(candidates, key=lambda fl: warp_error(a, b, fl))
    my, mx = max(1, h // 10), max(1, w // 10)
    f = flow[my : h - my : 2, mx : w - mx : 2]
    ys, xs = np.mgrid[my : h - my : 2, mx : w - mx : 2]
    x = (xs - (w - 1) / 2) / (w / 2)
    y = (ys - (h - 1) / 2) / (h / 2)
    design = np.stack([np.ones_like(x), x, y], -1).reshape(-1, 3)
    u = (f[..., 0] / (w / 2)).reshape(-1)
    v = (f[..., 1] / (h / 2)).reshape(-1)
    (a0, a1, _), *_ = np.linalg.lstsq(design, u, rcond=None)
    (_, _, b2), *_ = np.linalg.lstsq(design, v, rcond=None)
    mag = float(np.median(np.hypot(f[..., 0], f[..., 1]))) / w
    return FlowMotion(float(a0), float(a1 + b2), mag)


def classify(m: FlowMotion, cfg: FlowConfig = FlowConfig()) -> tuple[Action, float]:
    """(action, confidence in [0, 1])."""
    if m.magnitude < cfg.stay_fraction:
        return Action.STAY, 1.0 - m.magnitude / cfg.stay_fraction * 0.5
    turn, grow = abs(m.shift_x), cfg.turn_ratio * abs(m.expansion)
    total = turn + grow + 1e-9
    if turn > grow:
        return (Action.LEFT if m.shift_x > 0 else Action.RIGHT), turn / total
    return (Action.FORWARD if m.expansion > 0 else Action.BACKWARD), grow / total


def vote(per_camera: Sequence[tuple[Action, float]]) -> tuple[Action, float]:
    """Sum of confidences per action; the winner's share is the confidence."""
    score = np.zeros(len(Action))
    for a, c in per_camera:
        score[int(a)] += c
    best = int(score.argmax())
    return Action(best), float(score[best] / max(score.sum(), 1e-9))


def flow_labels(
    log: str | Path, *, cameras: Sequence[str] | None = None, cfg: FlowConfig = FlowConfig()
) -> list[Label]:
    """A label for every step followed by another step of the same episode."""
    log = Path(log)
    steps = read_steps(log, cameras=cameras)
    if cameras is None:
        from ...log import LogReader

        with LogReader(log) as r:
            meta = r.metadata
        human = meta.cameras(Role.HUMAN) if meta else []
        seen = sorted({c for s in steps for c in s.frames})
        cameras = [c for c in human if c in seen] or seen
    labels: list[Label] = []
    gray_cache: dict[tuple[int, str], np.ndarray] = {}

    def gray(k: int, cam: str) -> np.ndarray:
        key = (k, cam)
        if key not in gray_cache:
            try:
                gray_cache[key] = _gray(steps[k].frames[cam].data, cfg.max_side)
            except ValueError:
                raise LogError(log, f"step {steps[k].index}, camera {cam!r}: frame is not a decodable image") from None
        gray_cache.pop((k - 2, cam), None)
        return gray_cache[key]

    for k in range(len(steps) - 1):
        s, t = steps[k], steps[k + 1]
        if s.episode != t.episode:
            continue
        votes = [classify(measure(gray(k, c), gray(k + 1, c)), cfg) for c in cameras if c in s.frames and c in t.frames]
        if votes:
            action, conf = vote(votes)
            labels.append(Label(s.index, s.stamp_ns, action, conf))
    return labels


SOURCE = Source.FLOW


def label_logs(
    logs: Sequence[str | Path],
    *,
    cameras: Sequence[str] | None = None,
    cfg: FlowConfig = FlowConfig(),
    progress: bool = True,
    workers: int = 1,
    per_log: dict[Path, int] | None = None,
) -> int:
    """Flow labels beside every log (`<log>.labels.mcap`, source FLOW); returns the steps labelled
    (and fills `per_log`, when given, with each log's). A log with none gets no sidecar.
    `legnav label flow`, the demo and the experiment call it (the command checks the logs first).
    `workers` > 1 computes the flow in that many processes (this process writes every sidecar)."""
    from concurrent.futures import ProcessPoolExecutor
    from contextlib import nullcontext
    from functools import partial

    from ...progress import progress_bar

    from ...log.labels import write_labels

    paths = list(logs)
    label = partial(flow_labels, cameras=cameras, cfg=cfg)
    total = 0
    with ProcessPoolExecutor(workers) if workers > 1 else nullcontext() as pool:
        results = pool.map(label, paths) if pool is not None else map(label, paths)
        for path, labs in progress_bar(
            zip(paths, results), total=len(paths), desc="flow labels", unit="log", disable=not progress
        ):
            if labs:
                write_labels(path, labs, Source.FLOW)
                total += len(labs)
            if per_log is not None:
                per_log[Path(path)] = len(labs)
    return total


def label_demonstrations(opts: LabelFlowOptions) -> tuple[int, int]:
    """`legnav label flow`: (steps labelled, logs). Refused before any work (a random walk, a log
    without a human camera, a log whose `label gui` is open); an unset threshold is FlowConfig's."""
    overrides: dict[str, Any] = {
        "max_side": opts.max_side,
        "stay_fraction": opts.stay_fraction,
        "turn_ratio": opts.turn_ratio,
    }
    cfg = replace(FlowConfig(), **{k: v for k, v in overrides.items() if v is not None})
    logs = require_demonstrations(opts.logs, command="label flow", human_camera=True, cameras=opts.cameras)
    check_unlocked(logs)
    per_log: dict[Path, int] = {}
    total = label_logs(logs, cameras=opts.cameras, cfg=cfg, progress=opts.progress, per_log=per_log)
    unlabelled = [(log, _why_unlabelled(log)) for log in logs if not per_log.get(log)]
    if total == 0:
        first, why = unlabelled[0]
        more = f" (nor any of the other {len(logs) - 1} logs)" if len(logs) > 1 else ""
        raise LogError(first, f"label flow: no step labelled{more}: it {why}; nothing written")
    for log, why in unlabelled:
        _log.warning("%s: label flow: no step labelled: it %s", log, why)
    return total, len(logs)


def _why_unlabelled(log: Path) -> str:
    from ...log import LogReader

    with LogReader(log) as reader:
        why = reader.why_empty()
    return why or "has no two consecutive steps of one episode with frames of the cameras labelled"
