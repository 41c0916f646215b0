"""What the dataset converters (GNM, LeRobot) share, both ways.

Export: a log read once for its metadata, episode messages, steps and cameras, and
the legnav sidecar's "actions of every source per step". Import: that sidecar read
back, each step's actions written (the executed ones into the log, labels into its
label sidecar), and episodes re-emitted. (The output folder is built by
`outputs.replacing_folder`, which replaces the target only when complete.)
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..progress import progress_bar as _progress_bar
from ..errors import LogError
from ..schemas import OWN_SOURCES, Action, LogMetadata, Outcome, Source, messages, topics
from ..schemas.messages import NS_PER_S
from ..log.reader import LogReader
from ..log.steps import StepView, read_steps

#: Stamp of the first frame of an episode that records none (a dataset from elsewhere).
T0_NS = 1_700_000_000 * NS_PER_S
JPEG_MAGIC = b"\xff\xd8\xff"
PNG_MAGIC = b"\x89PNG"

#: Per step of an episode: (action, confidence, blocked), or None where the source gave none.
StepActions = list[tuple[Action, float, bool] | None]


# -- export ------------------------------------------------------------------------------


@dataclass
class ExportLog:
    """A log as the exporters read it: once, metadata and episodes first, then its steps."""

    meta: LogMetadata | None
    record: dict[str, str]
    episodes: dict[int, list[dict[str, Any]]]
    steps: list[StepView]
    cameras: list[str]
    """Cameras with frames at the steps, in rig order, then any the rig does not declare."""

    def by_episode(self) -> dict[int, list[StepView]]:
        out: dict[int, list[StepView]] = {}
        for s in self.steps:
            out.setdefault(s.episode, []).append(s)
        return out


def read_export_log(log: Path, skipped: dict[str, str]) -> ExportLog | None:
    """The log, or None (and why, in `skipped`) when it has no steps or no frames at them."""
    with LogReader(log) as reader:
        meta = reader.metadata
        record = dict(reader.metadata_records.get("legnav") or {})
        episodes: dict[int, list[dict[str, Any]]] = {}
        for m, msg in reader.decoded([topics.EPISODE]):
            if m.typename == topics.EPISODE_TYPE:
                episodes.setdefault(int(msg.index), []).append(episode_record(m.log_time_ns, msg))
    steps = read_steps(log)
    if not steps:
        skipped[str(log)] = "no /step messages"
        return None
    found = sorted({c for s in steps for c in s.frames})
    rig = [c for c in (meta.cameras() if meta else []) if c in found]
    cameras = rig + [c for c in found if c not in rig]
    if not cameras:
        skipped[str(log)] = "no camera frames at its steps"
        return None
    return ExportLog(meta, record, episodes, steps, cameras)


def episode_record(log_time_ns: int, msg: Any) -> dict[str, Any]:
    """An /episode message as plain builtins (for a sidecar)."""
    return {
        "log_time_ns": int(log_time_ns),
        "stamp_ns": messages.stamp_ns(msg),
        "index": int(msg.index),
        "start": [float(msg.start.x), float(msg.start.y), float(msg.start.theta)],
        "goal": [float(msg.goal.x), float(msg.goal.y), float(msg.goal.theta)],
        "goal_camera": str(msg.goal_camera),
        "optimal_distance": int(msg.optimal_distance),
        "step_limit": int(msg.step_limit),
        "steps_taken": int(msg.steps_taken),
        "outcome": Outcome(int(msg.outcome)).name,
    }


def actions_by_source(kept: Sequence[StepView]) -> dict[str, list[dict[str, Any] | None]]:
    """Source name -> per kept step {action, confidence, blocked} or None: every action and label."""
    out: dict[str, list[dict[str, Any] | None]] = {}
    for i, s in enumerate(kept):
        for src, rec in s.actions.items():
            out.setdefault(src.name, [None] * len(kept))[i] = {
                "action": rec.action.name.lower(),
                "confidence": float(rec.confidence),
                "blocked": bool(rec.blocked),
            }
    return out


# -- import ------------------------------------------------------------------------------


def parse_actions_by_source(raw: Any, n: int, where: Path, what: str = "") -> dict[Source, StepActions]:
    """`actions_by_source` of a sidecar back, each source's list `n` long; a bad one is a
    LogError naming `where` (`what` prefixes the message)."""
    if not isinstance(raw, dict):
        raise LogError(where, f"{what}'actions_by_source' is not a dict")
    out: dict[Source, StepActions] = {}
    for name, recs in raw.items():
        try:
            source = Source.parse(str(name))
            if not isinstance(recs, list) or len(recs) != n:
                raise ValueError(f"{n} entries expected")
            out[source] = [
                None
                if r is None
                else (Action.parse(str(r["action"])), float(r.get("confidence", 1.0)), bool(r.get("blocked", False)))
                for r in recs
            ]
        except (ValueError, TypeError, KeyError, AttributeError) as e:
            raise LogError(where, f"{what}actions of source {name!r}: {e}") from None
    return out


Labels = dict[Source, list[tuple[int, int, tuple[Action, float, bool]]]]


def write_step_actions(log: Any, t: int, idx: int, i: int, actions: dict[Source, StepActions], labels: Labels) -> None:
    """Step `idx` (stamp `t`, `i`-th of the episode): executed actions into the log, labels
    into `labels` for `write_label_sidecar` once the log is closed."""
    for source, recs in actions.items():
        rec = recs[i]
        if rec is None:
            continue
        if source in OWN_SOURCES:
            log.write(
                topics.ACTION,
                messages.nav_action(t, idx, rec[0], source, confidence=rec[1], blocked=rec[2]),
                log_time_ns=t,
            )
        else:
            labels.setdefault(source, []).append((idx, t, rec))


def write_label_sidecar(path: Path, labels: Labels) -> None:
    """The collected labels as the log's label sidecar (one source after another)."""
    if not labels:
        return
    from ..log.labels import Label, write_labels

    for source, entries in labels.items():
        write_labels(path, [Label(idx, t, rec[0], rec[1]) for idx, t, rec in entries], source)


def write_episode_log(log: Any, e: dict[str, Any]) -> None:
    """An `episode_record` back as an /episode message."""
    t = int(e["log_time_ns"])
    log.write(
        topics.EPISODE,
        messages.episode(
            int(e["stamp_ns"]),
            int(e["index"]),
            start=tuple(e["start"]),
            goal=tuple(e["goal"]),
            goal_camera=str(e.get("goal_camera", "")),
            optimal_distance=int(e.get("optimal_distance", 0)),
            step_limit=int(e.get("step_limit", 0)),
            steps_taken=int(e.get("steps_taken", 0)),
            outcome=Outcome[str(e.get("outcome", "RUNNING"))],
        ),
        log_time_ns=t,
    )


# -- progress --------------------------------------------------------------------------


def progress_bar(total: int, desc: str, progress: bool) -> Any:
    return _progress_bar(
        total=total or None,
        unit="log",
        desc=desc,
        file=sys.stderr,
        disable=None if progress else True,
        dynamic_ncols=True,
    )
