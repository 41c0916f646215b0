"""Training data from log directories: aligned multi-camera samples (FDN),
consecutive robot steps with their action (IDM), and (start, goal, action
sequence) windows (imitation).

Everything goes through replay's per-step views (`read_steps`, which merges the
label sidecars) and the frame cache: a `StepTable` holds the light per-step
records of a log set and the memory-mapped frames; the datasets are index lists
over it, and `batch(...)` gathers uint8 arrays straight from the memmaps.
Splits are by episode, from a hash of the episode key, so they are the same on
every run and every machine and are saved in checkpoints.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import LegnavError
from ...progress import progress_bar
from ...log import expand_logs, read_steps
from ...log.reader import LogReader
from ...log.steps import ActionRecord
from ...schemas import OWN_SOURCES, Action, LogMetadata, Role, Source
from ...log.frame_cache import FrameStore, file_sha256, open_frames


@dataclass
class StepRecord:
    """One step of a log set, without pixels."""

    log_id: int
    episode: str
    """Episode key: `<log name>@<sha256[:8]>#<episode index>`, unique across folders."""
    index: int
    stamp_ns: int
    pose: tuple[float, float, float] | None
    actions: dict[Source, ActionRecord]
    rows: dict[str, int]
    """camera -> row of the log's frame store."""
    state_id: int
    """Equal for steps at the same pose (sim lattice); unique per step without a pose."""

    def action(self, sources: Sequence[Source]) -> ActionRecord | None:
        for s in sources:
            if s in self.actions:
                return self.actions[s]
        return None


def _state_id(pose: tuple[float, float, float] | None, log_id: int, index: int) -> int:
    if pose is None:
        key = f"step:{log_id}:{index}"
    else:
        yaw_deg = round(np.degrees(pose[2])) % 360
        key = f"pose:{round(pose[0], 2)}:{round(pose[1], 2)}:{yaw_deg}"
    return int.from_bytes(hashlib.blake2b(key.encode(), digest_size=8).digest(), "little", signed=True)


class StepTable:
    """The steps of a log set with their frames decoded once (see frame_cache).

    >>> table = StepTable.load(["logs/navworld/human"], size=64)
    >>> table.image(0, "head").shape
    (64, 64, 3)
    """

    def __init__(
        self, logs: list[Path], stores: list[FrameStore], steps: list[StepRecord], metadata: list[LogMetadata | None]
    ) -> None:
        self.logs = logs
        self.stores = stores
        self.steps = steps
        self.metadata = metadata
        self.size = stores[0].size if stores else 0
        self.decoded = sum(s.decoded for s in stores)

    @classmethod
    def load(
        cls,
        paths: Iterable[str | Path],
        *,
        size: int,
        cache_dir: str | Path | None = None,
        progress: bool = True,
        tolerance_s: float = 0.1,
    ) -> "StepTable":
        """Read every log of `paths` (files and folders); raises LegnavError if none."""
        logs = expand_logs(paths)
        stores: list[FrameStore] = []
        steps: list[StepRecord] = []
        metas: list[LogMetadata | None] = []
        bar = progress_bar(logs, desc="reading logs", unit="log", disable=not progress, leave=False)
        for log_id, log in enumerate(bar):
            sha = file_sha256(log)
            with LogReader(log) as reader:
                metas.append(reader.metadata)
            store = open_frames(log, size, cache_dir=cache_dir, sha256=sha)
            stores.append(store)
            by_step: dict[int, dict[str, int]] = {}
            for (step_index, cam), row in store.rows.items():
                by_step.setdefault(step_index, {})[cam] = row
            for v in read_steps(log, with_frames=False, tolerance_s=tolerance_s):
                steps.append(
                    StepRecord(
                        log_id=log_id,
                        episode=f"{log.name}@{sha[:8]}#{v.episode}",
                        index=v.index,
                        stamp_ns=v.stamp_ns,
                        pose=v.pose,
                        actions=v.actions,
                        rows=by_step.get(v.index, {}),
                        state_id=_state_id(v.pose, log_id, v.index),
                    )
                )
            bar.set_postfix(steps=len(steps), decoded=sum(s.decoded for s in stores))
        table = cls(logs, stores, steps, metas)
        if not table.cameras():  # every learner needs frames; say so before a message lists no camera
            names = ", ".join(map(str, logs[:3])) + (f" and {len(logs) - 3} more" if len(logs) > 3 else "")
            raise LegnavError(
                f"{names}: no camera frames at any step (no /camera/NAME/image/compressed topic "
                f"with frames near a /step)"
            )
        return table

    # -- what it holds ---------------------------------------------------------

    def cameras(self, role: Role | None = None) -> list[str]:
        """Cameras with frames, in rig order; `role` filters by the rig's declared role."""
        seen: list[str] = []
        for meta in self.metadata:
            for c in meta.rig if meta else ():
                if (role is None or c.role == role) and c.name not in seen:
                    seen.append(c.name)
        with_frames = {cam for s in self.steps for cam in s.rows}
        if role is None:
            seen += sorted(with_frames - set(seen))
        return [c for c in seen if c in with_frames]

    def episodes(self) -> list[str]:
        return list(dict.fromkeys(s.episode for s in self.steps))

    def episode_steps(self, episodes: Iterable[str] | None = None) -> dict[str, list[int]]:
        """episode -> step ids in time order."""
        wanted = None if episodes is None else set(episodes)
        out: dict[str, list[int]] = {}
        for sid, s in enumerate(self.steps):
            if wanted is None or s.episode in wanted:
                out.setdefault(s.episode, []).append(sid)
        for ids in out.values():
            ids.sort(key=lambda i: (self.steps[i].log_id, self.steps[i].stamp_ns))
        return out

    def image(self, sid: int, camera: str) -> np.ndarray:
        s = self.steps[sid]
        return self.stores[s.log_id].frames[s.rows[camera]]

    def gather(self, keys: Sequence[tuple[int, str]]) -> np.ndarray:
        """(len(keys), size, size, 3) uint8 for (step id, camera) pairs."""
        out = np.empty((len(keys), self.size, self.size, 3), np.uint8)
        for k, (sid, cam) in enumerate(keys):
            out[k] = self.image(sid, cam)
        return out


# -- splits ------------------------------------------------------------------------


@dataclass
class Split:
    """Which episodes train and which are held out; saved in checkpoints."""

    val_fraction: float
    seed: int
    train: list[str] = field(default_factory=list)
    val: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"val_fraction": self.val_fraction, "seed": self.seed, "train": self.train, "val": self.val}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Split":
        return cls(float(d["val_fraction"]), int(d["seed"]), list(d["train"]), list(d["val"]))

    def held_out(self, episodes: Iterable[str]) -> list[str]:
        """Episodes not trained on: the split's validation ones and any it never saw."""
        train = set(self.train)
        return [e for e in episodes if e not in train]


def split_episodes(episodes: Sequence[str], *, val_fraction: float, seed: int = 0) -> Split:
    """Each episode goes to validation when a hash of (seed, key) falls below
    `val_fraction`; at least one episode is held out when there are two or more."""
    if not 0.0 <= val_fraction < 1.0:
        raise LegnavError(f"--val-fraction must be in [0, 1), got {val_fraction}")

    def u(key: str) -> float:
        digest = hashlib.sha256(f"{seed}:{key}".encode()).digest()
        return int.from_bytes(digest[:8], "little") / 2**64

    scores = {e: u(e) for e in episodes}
    val = [e for e in episodes if scores[e] < val_fraction]
    if not val and val_fraction > 0 and len(episodes) >= 2:
        val = [min(episodes, key=scores.__getitem__)]
    held = set(val)
    return Split(val_fraction, seed, [e for e in episodes if e not in held], val)


# -- FDN: aligned multi-camera samples -----------------------------------------------


@dataclass
class AlignedBatch:
    images: np.ndarray
    """(B, 4, size, size, 3) uint8: I_i^p, I_j^q, I_i^q (target), I_j^p (target)."""
    state_ids: np.ndarray
    """(B, 2) int64: state ids of i and j."""
    keys: list[tuple[int, int, str, str]]
    """(i, j, p, q) per sample."""


class AlignedPairs:
    """The paper's FDN samples (Section IV-A): two steps i != j of aligned
    multi-camera data and two cameras p != q, giving I_i^p, I_j^q and the
    targets I_i^q, I_j^p. The triplet baseline uses the same four images
    (anchor I_i^p, positive I_i^q, negative I_j^p)."""

    def __init__(self, table: StepTable, *, cameras: Sequence[str], episodes: Iterable[str]) -> None:
        self.table = table
        self.cameras = list(cameras)
        wanted = set(episodes)
        self.items = [
            sid
            for sid, s in enumerate(table.steps)
            if s.episode in wanted and sum(c in s.rows for c in self.cameras) >= 2
        ]

    def __len__(self) -> int:
        return len(self.items)

    def draw(self, k: int, rng: np.random.Generator) -> tuple[int, int, str, str]:
        steps = self.table.steps
        i = self.items[k]
        cams_i = [c for c in self.cameras if c in steps[i].rows]
        j, common = i, cams_i
        for _ in range(20):
            j = self.items[int(rng.integers(len(self.items)))]
            common = [c for c in cams_i if c in steps[j].rows]
            if steps[j].state_id != steps[i].state_id and len(common) >= 2:
                break
        if len(common) < 2:
            j, common = i, cams_i
        p, q = (common[x] for x in rng.choice(len(common), 2, replace=False))
        return i, j, p, q

    def batch(self, ks: Sequence[int], rng: np.random.Generator) -> AlignedBatch:
        keys = [self.draw(int(k), rng) for k in ks]
        flat = [pair for i, j, p, q in keys for pair in ((i, p), (j, q), (i, q), (j, p))]
        images = self.table.gather(flat).reshape(len(keys), 4, self.table.size, self.table.size, 3)
        steps = self.table.steps
        ids = np.array([[steps[i].state_id, steps[j].state_id] for i, j, _, _ in keys], np.int64)
        return AlignedBatch(images, ids, keys)


# -- IDM: consecutive steps with their action ------------------------------------------


@dataclass(frozen=True)
class Transition:
    step: int
    next_step: int
    camera: str
    action: Action | None
    """None when unlabelled (labelling human demonstrations)."""


def transitions(
    table: StepTable,
    *,
    cameras: Sequence[str],
    episodes: Iterable[str] | None = None,
    sources: Sequence[Source] | None = OWN_SOURCES,
    include_blocked: bool = False,
) -> list[Transition]:
    """(step t, step t+1, camera, action of t) for consecutive steps of one episode
    seen by `camera`. With `sources`, only steps whose action comes from them;
    blocked moves (a collision looks like STAY) are left out unless asked."""
    out: list[Transition] = []
    for ids in table.episode_steps(episodes).values():
        for a, b in zip(ids, ids[1:]):
            sa, sb = table.steps[a], table.steps[b]
            action: Action | None = None
            if sources is not None:
                rec = sa.action(sources)
                if rec is None or (rec.blocked and not include_blocked):
                    continue
                action = rec.action
            for cam in cameras:
                if cam in sa.rows and cam in sb.rows:
                    out.append(Transition(a, b, cam, action))
    return out


# -- imitation: (start, goal, action sequence) windows --------------------------------


@dataclass(frozen=True)
class Window:
    steps: tuple[int, ...]
    """Step ids i .. i+h."""
    actions: tuple[Action, ...]
    """a_i .. a_{i+h-1}."""

    @property
    def horizon(self) -> int:
        return len(self.actions)


@dataclass
class WindowBatch:
    start: np.ndarray
    """(B, size, size, 3) uint8, frames of step i from a start camera."""
    goal: np.ndarray
    """(B, size, size, 3) uint8, frames of step i+h from a goal camera."""
    actions: np.ndarray
    """(B, H) int64, a_i..a_{i+h-1} then STAY padding."""
    mask: np.ndarray
    """(B, H) bool, True for the h real actions."""
    horizon: np.ndarray
    """(B,) int64, h."""


class ImitationWindows:
    """Every (step i, step i+h, a_i..a_{i+h-1}, h) with 1 <= h <= H inside one
    episode, the actions taken from the first of `sources` each step has (EXPERT,
    or a label source: IDM, GUI, FLOW). Windows with an unlabelled step are left out."""

    def __init__(
        self,
        table: StepTable,
        *,
        horizon: int,
        sources: Sequence[Source],
        start_cameras: Sequence[str],
        goal_cameras: Sequence[str] | None = None,
        episodes: Iterable[str] | None = None,
    ) -> None:
        if horizon < 1:
            raise LegnavError(f"--horizon must be at least 1, got {horizon}")
        self.table = table
        self.H = horizon
        self.start_cameras = list(start_cameras)
        self.goal_cameras = list(goal_cameras or start_cameras)
        self.windows: list[Window] = []
        for ids in table.episode_steps(episodes).values():
            recs = [table.steps[i].action(sources) for i in ids]
            seen_by = [set(table.steps[i].rows) for i in ids]
            for i in range(len(ids)):
                if not seen_by[i] & set(self.start_cameras):
                    continue
                for h in range(1, horizon + 1):
                    if i + h >= len(ids) or recs[i + h - 1] is None:
                        break
                    if not seen_by[i + h] & set(self.goal_cameras):
                        continue
                    self.windows.append(
                        Window(tuple(ids[i : i + h + 1]), tuple(r.action for r in recs[i : i + h]))  # type: ignore[union-attr]
                    )

    def __len__(self) -> int:
        return len(self.windows)

    def batch(self, ks: Sequence[int], rng: np.random.Generator) -> WindowBatch:
        steps = self.table.steps
        starts, goals = [], []
        actions = np.full((len(ks), self.H), int(Action.STAY), np.int64)
        mask = np.zeros((len(ks), self.H), bool)
        hs = np.zeros(len(ks), np.int64)
        for b, k in enumerate(ks):
            w = self.windows[int(k)]
            s0, sg = w.steps[0], w.steps[-1]
            c0 = [c for c in self.start_cameras if c in steps[s0].rows]
            cg = [c for c in self.goal_cameras if c in steps[sg].rows]
            starts.append((s0, c0[int(rng.integers(len(c0)))]))
            goals.append((sg, cg[int(rng.integers(len(cg)))]))
            actions[b, : w.horizon] = [int(a) for a in w.actions]
            mask[b, : w.horizon] = True
            hs[b] = w.horizon
        return WindowBatch(self.table.gather(starts), self.table.gather(goals), actions, mask, hs)
