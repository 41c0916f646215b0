"""Fast proxy metrics for state features (`legnav eval fdn --all-states`).

On logs recorded with every camera (`legnav sim demos --rig all`: the robot camera
and the human cameras head/chest/waist at every step, with /pose), in minutes:

* robot->human retrieval among ALL states: every robot-camera frame of a held-out
  episode looks up its nearest neighbour (cosine) among the human-camera frames of
  every OTHER episode's steps (per human camera, and pooled over them). `exact` is
  the share whose neighbour is at the same lattice state; `one_move` the share whose
  neighbour is the true state or one action away from it (the world's lattice, for
  metrics only); `covered` the share whose true state appears in the gallery at all
  (the ceiling of `exact`).
* a linear pose probe: ridge regression from features to (x, y, cos yaw, sin yaw),
  fit on the training episodes' frames of every camera, scored on the held-out
  episodes' robot frames (and human frames): R^2 of x, of y, of the heading vector
  (cos, sin) jointly; median position error (m) and heading error (deg).
* throughput: feature extraction img/s (wall) and img per CPU second.

Features are any `encode(images (N, S, S, 3) uint8) -> (N, D)` function: an FDN's
state features, or `PixelFeatures(n)` (n x n mean-centred unit-length pixels), the
baseline every feature must beat. `eval_all_states` is the command: it picks the
features (a checkpoint or pixels) and the held-out episodes, then runs the report.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import UsageError
from ...schemas import Action, Role
from ..data.datasets import Split, StepTable
from ..options import EvalFDNOptions

Encoder = Callable[[np.ndarray], np.ndarray]

#: Candidate ridge strengths (relative to the mean squared centred feature norm), chosen on
#: a validation part of the training episodes, never on the held-out ones.
RIDGE_GRID = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1000.0)
#: The probe solves a min(N, D)-square system; past this many rows and dimensions
#: the training rows are subsampled (deterministically) to keep it to seconds.
MAX_PROBE_SYSTEM = 6000


def episode_index(key: str) -> int:
    """The episode index of a StepTable episode key (`<log>@<sha>#<index>`)."""
    m = re.search(r"#(\d+)$", key)
    return int(m.group(1)) if m else -1


def default_held_out(episodes: Iterable[str], every: int = 5) -> list[str]:
    """Episodes whose index is a multiple of `every` (0, 5, 10, ...)."""
    return [e for e in episodes if episode_index(e) % every == 0]


# -- encoding ---------------------------------------------------------------------------


def fdn_encoder(fdn: Any, *, device: Any, precision: str = "fp32") -> Encoder:
    """An FDN's state features F(I), unit length, as an Encoder."""
    import torch
    import torch.nn.functional as F

    from ..models.device import autocast
    from ..models.fdn import to_input

    fdn.eval()

    @torch.no_grad()
    def encode(images: np.ndarray) -> np.ndarray:
        x = to_input(torch.from_numpy(np.ascontiguousarray(images)), device)
        with autocast(device, precision):
            f = fdn.state(x).float()
        return F.normalize(f, dim=1).cpu().numpy()

    return encode


@dataclass
class Encoded:
    features: np.ndarray
    """(len(keys), D) float32, unit rows."""
    seconds: float
    cpu_seconds: float

    @property
    def images_per_s(self) -> float:
        return len(self.features) / self.seconds if self.seconds > 0 else math.inf

    @property
    def images_per_cpu_s(self) -> float:
        return len(self.features) / self.cpu_seconds if self.cpu_seconds > 0 else math.inf


def encode_all(table: StepTable, keys: Sequence[tuple[int, str]], encode: Encoder, *, batch: int = 256) -> Encoded:
    """Features of (step id, camera) keys, timed (frames gathered from the cache + encoder)."""
    parts: list[np.ndarray] = []
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(0, len(keys), batch):
        parts.append(np.asarray(encode(table.gather(keys[k : k + batch])), np.float32))
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    feats = np.concatenate(parts) if parts else np.zeros((0, 1), np.float32)
    feats /= np.linalg.norm(feats, axis=1, keepdims=True) + 1e-12
    return Encoded(feats, seconds, cpu)


# -- states -------------------------------------------------------------------------------


class StateIndex:
    """Lattice states of the steps (from their poses) and the one-move neighbourhoods."""

    def __init__(self, world: Any, table: StepTable) -> None:
        self.world = world
        self.state_of: list[Any] = [world.nearest_state(*s.pose) if s.pose is not None else None for s in table.steps]
        self._ids: dict[Any, int] = {}
        self.ids = np.array([-1 if st is None else self._id(st) for st in self.state_of], np.int64)

    def _id(self, state: Any) -> int:
        return self._ids.setdefault(state, len(self._ids))

    def one_move(self, state: Any) -> set[int]:
        """Ids of the state and of every state one action from it (STAY included)."""
        out = {self._id(state)}
        for a in Action:
            nxt, _ = self.world.move(state, a)
            out.add(self._id(nxt))
        return out


def world_for(table: StepTable) -> Any:
    """The sim world the logs were recorded in (from their metadata), for metrics only."""
    from ...sim import make_world

    names = {(m.world, m.seed or 0) for m in table.metadata if m is not None and m.world}
    if not names:
        raise UsageError(
            "the logs name no sim world in their metadata; --all-states needs sim logs (legnav sim demos --rig all)"
        )
    if len(names) > 1:
        raise UsageError(
            f"the logs come from several worlds ({', '.join(f'{n} seed {s}' for n, s in sorted(names))}); "
            "give logs of one world"
        )
    name, seed = names.pop()
    return make_world(name, seed, image_size=64, disk_cache=False)


# -- retrieval ----------------------------------------------------------------------------


def all_states_retrieval(
    query: np.ndarray,
    query_episodes: np.ndarray,
    query_states: np.ndarray,
    gallery: np.ndarray,
    gallery_episodes: np.ndarray,
    gallery_states: np.ndarray,
    near: Sequence[set[int]],
    *,
    chunk: int = 512,
) -> dict[str, float]:
    """Nearest gallery row (cosine; unit rows) of each query outside its own episode.

    `near[i]` holds the state ids within one move of query i's state."""
    n = len(query)
    nn = np.empty(n, np.int64)
    for k in range(0, n, chunk):
        sim = query[k : k + chunk] @ gallery.T
        sim[query_episodes[k : k + chunk, None] == gallery_episodes[None, :]] = -np.inf
        nn[k : k + chunk] = sim.argmax(1)
    found = gallery_states[nn]
    exact = found == query_states
    one = np.array([int(f) in near[i] for i, f in enumerate(found)])
    covered = np.zeros(n, bool)
    other: dict[int, set[int]] = {}
    for s, e in zip(gallery_states.tolist(), gallery_episodes.tolist()):
        other.setdefault(s, set()).add(e)
    for i, (s, e) in enumerate(zip(query_states.tolist(), query_episodes.tolist())):
        covered[i] = bool(other.get(s, set()) - {e})
    return {
        "exact": float(exact.mean()),
        "one_move": float(one.mean()),
        "covered": float(covered.mean()),
        "queries": n,
        "gallery": len(gallery),
    }


# -- pose probe ---------------------------------------------------------------------------


def pose_targets(poses: np.ndarray) -> np.ndarray:
    """(N, 3) (x, y, yaw) -> (N, 4) (x, y, cos yaw, sin yaw)."""
    p = np.asarray(poses, np.float64)
    return np.stack([p[:, 0], p[:, 1], np.cos(p[:, 2]), np.sin(p[:, 2])], axis=1)


def _r2(true: np.ndarray, pred: np.ndarray) -> float:
    """1 - SSE / SST over all columns together."""
    true, pred = true.reshape(len(true), -1), pred.reshape(len(pred), -1)
    sst = float(((true - true.mean(0)) ** 2).sum())
    return 1.0 - float(((true - pred) ** 2).sum()) / sst if sst > 0 else float("nan")


def _solve(gram: np.ndarray, rhs: np.ndarray, penalty: float) -> np.ndarray:
    a = gram.copy()
    a[np.diag_indices_from(a)] += penalty
    return np.linalg.solve(a, rhs)


def _gram(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b in float32 (the big product), returned as float64."""
    return (a.astype(np.float32) @ b.astype(np.float32)).astype(np.float64)


def pose_probe(
    train_x: np.ndarray,
    train_pose: np.ndarray,
    tests: dict[str, tuple[np.ndarray, np.ndarray]],
    *,
    train_groups: np.ndarray | None = None,
    ridge: float | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Fit ridge features -> (x, y, cos, sin) on the training rows; score each test set.

    `ridge` is relative to the mean squared (centred) feature norm; when not given it
    is chosen from RIDGE_GRID by R^2 on a quarter of the training groups (episodes),
    fit on the rest. Solved in the primal (D x D) or, when D exceeds the rows, the
    dual; past MAX_PROBE_SYSTEM rows and dimensions the training rows are subsampled.
    Each test set reports r2_x, r2_y, r2_heading (the (cos, sin) vector jointly),
    the median position error (m) and heading error (deg)."""
    x = np.asarray(train_x, np.float64)
    y = pose_targets(train_pose)
    rng = np.random.default_rng(seed)
    groups = np.arange(len(x)) if train_groups is None else np.asarray(train_groups)
    if min(len(x), x.shape[1]) > MAX_PROBE_SYSTEM:
        keep = np.sort(rng.choice(len(x), MAX_PROBE_SYSTEM, replace=False))
        x, y, groups = x[keep], y[keep], groups[keep]
    mu, ym = x.mean(0), y.mean(0)
    xc, yc = x - mu, y - ym
    n, d = xc.shape
    dual = d > n
    scale = float((xc**2).sum()) / n or 1.0
    gram = _gram(xc, xc.T) if dual else _gram(xc.T, xc)
    chosen = ridge
    scores: dict[str, float] = {}
    uniq = np.unique(groups)
    if chosen is None and len(uniq) > 1:
        val_groups = rng.choice(uniq, max(1, len(uniq) // 4), replace=False)
        val = np.isin(groups, val_groups)
        fit = ~val
        yf = yc[fit].mean(0)
        if dual:  # centred on the whole training mean (close enough to choose a strength)
            kff, kvf = gram[np.ix_(fit, fit)], gram[np.ix_(val, fit)]
            preds = {lam: kvf @ _solve(kff, yc[fit] - yf, lam * scale) + yf for lam in RIDGE_GRID}
        else:
            m = xc[fit].mean(0)
            a = _gram(xc[fit].T, xc[fit]) - fit.sum() * np.outer(m, m)
            r = xc[fit].T @ (yc[fit] - yf)
            preds = {lam: (xc[val] - m) @ _solve(a, r, lam * scale) + yf for lam in RIDGE_GRID}
        scores = {f"{lam:g}": _r2(yc[val], p) for lam, p in preds.items()}
        chosen = float(max(RIDGE_GRID, key=lambda lam: scores[f"{lam:g}"]))
    elif chosen is None:
        chosen = 1.0
    w = xc.T @ _solve(gram, yc, chosen * scale) if dual else _solve(gram, xc.T @ yc, chosen * scale)
    out: dict[str, Any] = {"ridge": chosen, "train_rows": n, "validation_r2": scores}
    for name, (tx, pose) in tests.items():
        pose = np.asarray(pose, np.float64)
        true = pose_targets(pose)
        pred = (np.asarray(tx, np.float64) - mu) @ w + ym
        pos_err = np.hypot(pred[:, 0] - true[:, 0], pred[:, 1] - true[:, 1])
        dyaw = np.arctan2(pred[:, 3], pred[:, 2]) - pose[:, 2]
        head_err = np.degrees(np.abs(np.arctan2(np.sin(dyaw), np.cos(dyaw))))
        out[name] = {
            "r2_x": _r2(true[:, 0], pred[:, 0]), "r2_y": _r2(true[:, 1], pred[:, 1]),
            "r2_heading": _r2(true[:, 2:], pred[:, 2:]),
            "median_position_error_m": float(np.median(pos_err)),
            "median_heading_error_deg": float(np.median(head_err)), "rows": len(tx),
        }  # fmt: skip
    return out


# -- the whole report ---------------------------------------------------------------------


def all_states_report(
    table: StepTable,
    encode: Encoder,
    *,
    held_out: Iterable[str] | None = None,
    world: Any | None = None,
    ridge: float | None = None,
    robot_camera: str | None = None,
    human_cameras: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Retrieval among all states, the pose probe and throughput (see the module doc)."""
    robots = [robot_camera] if robot_camera else table.cameras(Role.ROBOT)
    humans = list(human_cameras) if human_cameras else table.cameras(Role.HUMAN)
    have = table.cameras()
    for c in robots[:1] + humans:
        if c not in have:
            raise UsageError(f"camera {c!r} is not in the logs (they have {', '.join(have) or 'none'})")
    if not robots:
        raise UsageError(
            f"the logs have no robot camera (cameras: {', '.join(have) or 'none'}); "
            "--all-states needs logs recorded with every camera (legnav sim demos --rig all)"
        )
    if not humans:
        raise UsageError(
            f"the logs have no human camera (cameras: {', '.join(have) or 'none'}); "
            "--all-states needs logs recorded with every camera (legnav sim demos --rig all)"
        )
    robot = robots[0]
    if not any(s.pose is not None for s in table.steps):
        raise UsageError("the logs record no /pose; --all-states scores states by pose (sim logs)")
    episodes = table.episodes()
    held = set(default_held_out(episodes) if held_out is None else held_out)
    if not held:
        raise UsageError("no held-out episodes (episode index % 5 == 0) in the logs")
    if held >= set(episodes):
        raise UsageError("every episode is held out; the gallery and the probe need other episodes")
    world = world if world is not None else world_for(table)
    states = StateIndex(world, table)
    ep_id = {e: i for i, e in enumerate(episodes)}

    cams = [robot] + humans
    keys = [(sid, c) for sid, s in enumerate(table.steps) if s.pose is not None for c in cams if c in s.rows]
    enc = encode_all(table, keys, encode)
    feats = enc.features
    sid_arr = np.array([k[0] for k in keys], np.int64)
    cam_arr = np.array([k[1] for k in keys])
    eps = np.array([ep_id[table.steps[s].episode] for s in sid_arr.tolist()], np.int64)
    is_held = np.array([table.steps[s].episode in held for s in sid_arr.tolist()])
    st = states.ids[sid_arr]
    poses = np.array([table.steps[s].pose for s in sid_arr.tolist()], np.float64)

    q = (cam_arr == robot) & is_held
    if not q.any():
        raise UsageError(f"no held-out step has a {robot} frame")
    near = [states.one_move(states.state_of[s]) for s in sid_arr[q].tolist()]
    retrieval: dict[str, Any] = {}
    for name, g in [(c, cam_arr == c) for c in humans] + [("pooled", np.isin(cam_arr, humans))]:
        retrieval[name] = all_states_retrieval(feats[q], eps[q], st[q], feats[g], eps[g], st[g], near)

    train = ~is_held
    hq = np.isin(cam_arr, humans) & is_held
    probe = pose_probe(
        feats[train],
        poses[train],
        {robot: (feats[q], poses[q]), "human": (feats[hq], poses[hq])},
        train_groups=eps[train],
        ridge=ridge,
    )
    return {
        "robot_camera": robot, "human_cameras": humans, "held_out_episodes": len(held),
        "episodes": len(episodes), "dim": int(feats.shape[1]),
        "states_in_logs": int(len(set(st.tolist()))),
        "retrieval": retrieval, "probe": probe,
        "encode": {"images": len(keys), "seconds": enc.seconds, "cpu_seconds": enc.cpu_seconds,
                   "images_per_s": enc.images_per_s, "images_per_cpu_s": enc.images_per_cpu_s},
    }  # fmt: skip


def eval_all_states(opts: EvalFDNOptions) -> dict[str, Any]:
    """`legnav eval fdn --all-states`: the report for an FDN checkpoint (on the default held-out
    episodes it did not train on, with its training rate) or for `--pixels N`."""
    if not opts.all_states:
        raise UsageError("--pixels needs --all-states")
    if (opts.fdn is None) == (opts.pixels is None):
        raise UsageError("--all-states: give --fdn FDN.pt or --pixels N (one of them)")
    train = None
    if opts.pixels is not None:
        from ..models.device import set_threads
        from ..nav.features import PixelFeatures

        set_threads(opts.threads)
        table = StepTable.load(opts.logs, size=opts.pixels, cache_dir=opts.cache_dir, progress=opts.progress)
        encode: Encoder = PixelFeatures(opts.pixels).encode
        name = f"pixels {opts.pixels}x{opts.pixels}"
        held = default_held_out(table.episodes())
    elif opts.fdn is not None:  # always, when not pixels (checked above)
        from ..models.fdn import load_fdn

        device, precision = opts.torch_device()
        fdn, payload = load_fdn(opts.fdn, device)
        table = StepTable.load(opts.logs, size=fdn.cfg.image_size, cache_dir=opts.cache_dir, progress=opts.progress)
        held = Split.from_dict(payload["split"]).held_out(default_held_out(table.episodes()))
        if not held:
            raise UsageError(
                f"{opts.fdn} trained on every held-out episode (index % 5 == 0) of these logs; train it on the others"
            )
        encode = fdn_encoder(fdn, device=device, precision=precision)
        name = f"{opts.fdn} ({payload.get('preset')}, {fdn.cfg.loss} loss)"
        hist = payload.get("history") or []
        train = {
            "step": payload.get("step"),
            "cpu_s": payload.get("train_cpu_s"),
            "wall_s": payload.get("train_wall_s"),
            "img_per_s": hist[-1].get("img_s") if hist else None,
        }
        if train["img_per_s"] is None:
            train = None
    report = all_states_report(table, encode, held_out=held, ridge=opts.ridge, human_cameras=opts.cameras)
    return {"features": name, **report, **({"train": train} if train else {})}


def format_report(name: str, r: dict[str, Any]) -> str:
    """The stdout table of `legnav eval fdn --all-states`."""
    e = r["encode"]
    lines = [
        f"{name}: {r['dim']}-d features; {r['held_out_episodes']} held-out of {r['episodes']} episodes, "
        f"{r['states_in_logs']} states seen",
        f"features: {e['images']} images in {e['seconds']:.1f} s ({e['images_per_s']:.0f} img/s, "
        f"{e['images_per_cpu_s']:.0f} img per CPU s)",
    ]
    if r.get("train"):
        t = r["train"]
        lines.append(
            f"training: {t.get('img_per_s', float('nan')):.1f} img/s, step {t.get('step')}, "
            f"{t.get('cpu_s', float('nan')):.0f} CPU s"
        )
    lines.append(f"{r['robot_camera']} -> human nearest neighbour among all other episodes' states:")
    lines.append(f"  {'gallery':<8} {'exact':>6} {'1-move':>7} {'covered':>8} {'queries':>8} {'gallery n':>10}")
    for cam, m in r["retrieval"].items():
        lines.append(
            f"  {cam:<8} {m['exact']:>6.3f} {m['one_move']:>7.3f} {m['covered']:>8.3f} "
            f"{m['queries']:>8} {m['gallery']:>10}"
        )
    p = r["probe"]
    lines.append(f"linear pose probe (ridge {p['ridge']:g}, fit on {p['train_rows']} training frames of every camera):")
    lines.append(f"  {'held-out':<8} {'R2 x':>6} {'R2 y':>6} {'R2 yaw':>7} {'med pos m':>10} {'med yaw deg':>12}")
    for cam in (r["robot_camera"], "human"):
        m = p[cam]
        lines.append(
            f"  {cam:<8} {m['r2_x']:>6.3f} {m['r2_y']:>6.3f} {m['r2_heading']:>7.3f} "
            f"{m['median_position_error_m']:>10.3f} {m['median_heading_error_deg']:>12.1f}"
        )
    return "\n".join(lines)
