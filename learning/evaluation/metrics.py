"""Metrics a researcher can check: each is measured on held-out data and shown
next to its chance level or a do-nothing baseline.

* FDN perspective invariance: top-1 retrieval of the same state from another
  camera among K >= 50 candidate states (chance 1/K), cosine similarity of F.
* FDN reconstruction: mean L1 (pixels in [0, 1]) of R(F(I_i^p), P(I_j^q)) against
  I_i^q, beside copying the state image I_i^p (right state, wrong perspective).
* IDM accuracy on held-out walks, with the confusion matrix.
* Label accuracy against the EXPERT actions of simulated demonstrations.

`eval_fdn`, `eval_idm` and `eval_labels` are `legnav eval fdn|idm|labels`: each returns
the report its `--json` prints, and `format_*` its text.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from ...errors import LegnavError, UsageError
from ...log import expand_logs, read_steps
from ...schemas import LABEL_PRIORITY, Action, Role, Source
from ..data.datasets import AlignedPairs, Split, StepTable, transitions
from ..models.device import autocast
from ..models.fdn import FDN, load_fdn, to_input
from ..models.idm import IDM, encode_frames
from ..options import EvalFDNOptions, EvalIDMOptions, EvalLabelsOptions
from ..train.idm import encode_transitions, load_fdn_and_idm, predict


@dataclass
class RetrievalResult:
    query_camera: str
    gallery_camera: str
    k: int
    top1: float
    queries: int
    states: int
    """Distinct held-out states the candidates were drawn from."""

    @property
    def chance(self) -> float:
        return 1.0 / self.k


def fdn_retrieval(
    fdn: FDN,
    table: StepTable,
    *,
    episodes: Iterable[str],
    query_camera: str,
    gallery_camera: str,
    k: int = 50,
    rounds: int | None = None,
    seed: int = 0,
    device: torch.device,
    precision: str = "fp32",
) -> RetrievalResult:
    """Each round draws K distinct held-out states; every one of them, seen by
    `query_camera`, must find itself among the K seen by `gallery_camera`."""
    if k < 2:
        raise LegnavError(f"--k must be at least 2, got {k}")
    wanted = set(episodes)
    by_state: dict[int, int] = {}
    for sid, s in enumerate(table.steps):
        if s.episode in wanted and query_camera in s.rows and gallery_camera in s.rows:
            by_state.setdefault(s.state_id, sid)
    sids = list(by_state.values())
    if len(sids) < k:
        raise LegnavError(
            f"only {len(sids)} distinct held-out states seen by both {query_camera} and {gallery_camera}; "
            f"need K={k} (give more held-out logs or a smaller --k)"
        )
    q = F.normalize(
        encode_frames(
            fdn, table.gather, [(s, query_camera) for s in sids], device=device, precision=precision, progress=False
        ),
        dim=1,
    )
    g = F.normalize(
        encode_frames(
            fdn, table.gather, [(s, gallery_camera) for s in sids], device=device, precision=precision, progress=False
        ),
        dim=1,
    )
    rng = np.random.default_rng(seed)
    n_rounds = rounds or min(200, max(1, math.ceil(4 * len(sids) / k)))
    hits = total = 0
    for _ in range(n_rounds):
        pick = torch.from_numpy(rng.choice(len(sids), k, replace=False))
        sim = q[pick] @ g[pick].T  # (K, K)
        hits += int((sim.argmax(1) == torch.arange(k)).sum())
        total += k
    return RetrievalResult(query_camera, gallery_camera, k, hits / total, total, len(sids))


@torch.no_grad()
def fdn_reconstruction(
    fdn: FDN,
    table: StepTable,
    *,
    episodes: Iterable[str],
    cameras: Sequence[str],
    n: int = 256,
    seed: int = 0,
    device: torch.device,
    precision: str = "fp32",
) -> dict[str, float]:
    """Mean L1 in [0, 1] pixel units over `n` held-out aligned samples."""
    pairs = AlignedPairs(table, cameras=cameras, episodes=episodes)
    if len(pairs) == 0:
        raise LegnavError(f"no held-out steps seen by two of {', '.join(cameras)}")
    rng = np.random.default_rng(seed)
    ks = rng.choice(len(pairs), min(n, len(pairs)), replace=len(pairs) < n)
    err = copy = other = 0.0
    count = 0
    for start in range(0, len(ks), 64):
        b = pairs.batch(ks[start : start + 64].tolist(), rng)
        x = to_input(torch.from_numpy(b.images), device)
        ip, jq, iq = x[:, 0], x[:, 1], x[:, 2]
        with autocast(device, precision):
            pred = fdn.decode(fdn.state(ip), fdn.perspective(jq)).float()
        m = x.shape[0]
        err += float((pred - iq).abs().mean()) / 2 * m
        copy += float((ip - iq).abs().mean()) / 2 * m
        other += float((jq - iq).abs().mean()) / 2 * m
        count += m
    return {
        "l1": err / count,
        "copy_state_image_l1": copy / count,
        "copy_perspective_image_l1": other / count,
        "samples": count,
    }


@dataclass
class Classification:
    accuracy: float
    n: int
    confusion: list[list[int]] = field(default_factory=list)
    """confusion[true][predicted], rows and columns in Action order."""
    coverage: float | None = None
    """Labelled fraction of the steps that have an expert action (labels only)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _classification(true: Sequence[int], pred: Sequence[int]) -> Classification:
    conf = np.zeros((len(Action), len(Action)), int)
    for t, p in zip(true, pred):
        conf[t, p] += 1
    n = len(true)
    return Classification(float(np.trace(conf)) / n if n else 0.0, n, conf.tolist())


@torch.no_grad()
def idm_accuracy(
    fdn: FDN,
    idm: IDM,
    table: StepTable,
    *,
    episodes: Iterable[str],
    cameras: Sequence[str],
    device: torch.device,
    precision: str = "fp32",
) -> Classification:
    """IDM accuracy on the (non-blocked) transitions of held-out walks."""
    items = transitions(table, cameras=cameras, episodes=episodes)
    if not items:
        raise LegnavError(f"no held-out transitions with an action seen by {', '.join(cameras)}")
    enc = encode_transitions(fdn, table, items, device=device, precision=precision, progress=False)
    pred = predict(idm, enc, device).argmax(1)
    return _classification(enc.actions.tolist(), pred.tolist())


def label_accuracy(
    paths: Iterable[str | Path], sources: Sequence[Source] = (Source.GUI, Source.IDM, Source.FLOW)
) -> dict[str, Classification]:
    """source name -> agreement of its labels with the EXPERT action of the same step."""
    true: dict[Source, list[int]] = {s: [] for s in sources}
    pred: dict[Source, list[int]] = {s: [] for s in sources}
    expert_steps = 0
    for log in expand_logs(paths):
        for v in read_steps(log, with_frames=False):
            exp = v.actions.get(Source.EXPERT)
            if exp is None or exp.blocked:
                continue
            expert_steps += 1
            for s in sources:
                lab = v.actions.get(s)
                if lab is not None:
                    true[s].append(int(exp.action))
                    pred[s].append(int(lab.action))
    if expert_steps == 0:
        raise LegnavError("no steps with EXPERT actions in the logs: label accuracy needs simulated demonstrations")
    out = {}
    for s in sources:
        if pred[s]:
            c = _classification(true[s], pred[s])
            c.coverage = len(pred[s]) / expert_steps
            out[s.name.lower()] = c
    return out


def format_confusion(c: Classification) -> str:
    names = [a.name[:4].lower() for a in Action]
    lines = ["true\\pred " + " ".join(f"{n:>6}" for n in names)]
    for a, row in zip(names, c.confusion):
        lines.append(f"{a:>9} " + " ".join(f"{v:>6}" for v in row))
    return "\n".join(lines)


# -- the commands ------------------------------------------------------------------------


def eval_fdn(opts: EvalFDNOptions) -> dict[str, Any]:
    """`legnav eval fdn`: top-1 retrieval among K states for each camera pair, and the
    reconstruction error, on the episodes the checkpoint did not train on."""
    if opts.fdn is None:
        raise UsageError("--fdn is required (or --all-states --pixels N)")
    device, precision = opts.torch_device()
    fdn, payload = load_fdn(opts.fdn, device)
    table = StepTable.load(opts.logs, size=fdn.cfg.image_size, cache_dir=opts.cache_dir, progress=opts.progress)
    held = Split.from_dict(payload["split"]).held_out(table.episodes())
    if not held:
        raise UsageError(f"every episode of {' '.join(opts.logs)} was used to train {opts.fdn}; give held-out logs")
    have = table.cameras()
    gallery = opts.cameras or [c for c in payload["cameras"] if c in have]
    robots = [c for c in table.cameras(Role.ROBOT) if c not in gallery]
    query = opts.query_camera or (robots[0] if robots else None)
    for c in gallery + ([query] if query else []):
        if c not in have:
            raise UsageError(f"camera {c!r} is not in the logs (they have {', '.join(have)})")
    pairs = [(query, g) for g in gallery] if query else [(a, b) for a in gallery for b in gallery if a != b]
    results = [
        fdn_retrieval(
            fdn, table, episodes=held, query_camera=q, gallery_camera=g, k=opts.k, device=device, precision=precision
        )
        for q, g in pairs
    ]
    recon = fdn_reconstruction(
        fdn, table, episodes=held, cameras=gallery, n=opts.samples, device=device, precision=precision
    )
    return {
        "fdn": str(opts.fdn), "loss": fdn.cfg.loss, "held_out_episodes": len(held), "k": opts.k,
        "retrieval": [{"query": r.query_camera, "gallery": r.gallery_camera, "top1": r.top1, "queries": r.queries,
                       "states": r.states, "chance": r.chance} for r in results],
        "mean_top1": sum(r.top1 for r in results) / len(results),
        "reconstruction": recon,
    }  # fmt: skip


def format_fdn_eval(r: dict[str, Any]) -> str:
    """The stdout of `legnav eval fdn` without --json."""
    recon = r["reconstruction"]
    lines = [
        f"{r['fdn']} ({r['loss']} loss), {r['held_out_episodes']} held-out episodes",
        f"top-1 retrieval among K={r['k']} states (chance {1 / r['k']:.3f}):",
    ]
    lines += [
        f"  {m['query']:>8} -> {m['gallery']:<8} {m['top1']:.3f}  ({m['queries']} queries over {m['states']} states)"
        for m in r["retrieval"]
    ]
    lines.append(f"  mean {r['mean_top1']:.3f}")
    lines.append(
        f"reconstruction L1 (pixels in [0,1]): {recon['l1']:.4f}; copying I_i^p: {recon['copy_state_image_l1']:.4f}; "
        f"copying I_j^q: {recon['copy_perspective_image_l1']:.4f} ({recon['samples']} samples)"
    )
    return "\n".join(lines)


def eval_idm(opts: EvalIDMOptions) -> dict[str, Any]:
    """`legnav eval idm`: accuracy and confusion on the walks' episodes the IDM did not train on."""
    fdn, idm, payload, device, precision = load_fdn_and_idm(opts)
    table = StepTable.load(opts.logs, size=fdn.cfg.image_size, cache_dir=opts.cache_dir, progress=opts.progress)
    held = Split.from_dict(payload["split"]).held_out(table.episodes())
    if not held:
        raise UsageError(f"every episode of {' '.join(opts.logs)} was used to train {opts.idm}; give held-out logs")
    cameras = opts.cameras or list(payload["cameras"])
    result = idm_accuracy(fdn, idm, table, episodes=held, cameras=cameras, device=device, precision=precision)
    return {"idm": str(opts.idm), "held_out_episodes": len(held), **result.to_dict()}


def format_idm_eval(r: dict[str, Any]) -> str:
    """The stdout of `legnav eval idm` without --json."""
    c = Classification(r["accuracy"], r["n"], r["confusion"], r["coverage"])
    return (
        f"{r['idm']}: accuracy {c.accuracy:.3f} on {c.n} held-out transitions ({r['held_out_episodes']} episodes)\n"
        + format_confusion(c)
    )


def eval_labels(opts: EvalLabelsOptions) -> dict[str, dict[str, Any]]:
    """`legnav eval labels`: source name -> its agreement with EXPERT, coverage and confusion."""
    if opts.source:
        try:
            sources: tuple[Source, ...] = (Source.parse(opts.source),)
        except ValueError as e:
            raise UsageError(f"--source: {e}") from None
    else:
        sources = LABEL_PRIORITY
    results = label_accuracy(opts.logs, sources)
    if not results:
        names = ", ".join(s.name.lower() for s in sources)
        raise UsageError(f"no {names} labels in {' '.join(opts.logs)} (run `legnav label idm` or `legnav label flow`)")
    return {k: v.to_dict() for k, v in results.items()}


def format_label_eval(r: dict[str, dict[str, Any]]) -> str:
    """The stdout of `legnav eval labels` without --json."""
    lines = []
    for name, d in r.items():
        c = Classification(**d)
        lines.append(f"{name}: accuracy {c.accuracy:.3f} against EXPERT on {c.n} steps (coverage {c.coverage:.2f})")
        lines.append(format_confusion(c))
    return "\n".join(lines)
