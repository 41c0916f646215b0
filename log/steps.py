"""Per-step synchronised views of a log.

Each `/step` (the instant an observation is taken) gets the nearest frame of
every camera within a tolerance, the pose, the action taken from it, and the
labels from the `<log>.labels.mcap` sidecar (newest per source; GUI over IDM
over FLOW when asked for "the label").

In a log of kind `robot` (a run recorded over the robot link) a step takes the
newest frame and pose at or before its stamp, never a later one: the robot
publishes a pose after each command it executes, so a pose (or a frame) stamped
after a step can show the robot after that step's own move, however close in time.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..schemas import LABEL_PRIORITY, NO_ACTION, Action, LogKind, Source, topics
from ..schemas.messages import stamp_ns, yaw_of
from .logset import expand_logs, labels_path
from .reader import LogReader

DEFAULT_TOLERANCE_S = 0.1


@dataclass(frozen=True)
class Frame:
    """A camera frame: JPEG bytes and its capture time."""

    camera: str
    stamp_ns: int
    data: bytes
    format: str = "jpeg"


@dataclass(frozen=True)
class ActionRecord:
    """An action or label of one step."""

    action: Action
    source: Source
    confidence: float
    blocked: bool
    stamp_ns: int
    log_time_ns: int


@dataclass
class StepView:
    """Everything the log says about one step."""

    log: Path
    index: int
    stamp_ns: int
    episode: int = 0
    log_time_ns: int = 0
    """The log time of the `/step` message (labels of this step are written at it)."""
    frames: dict[str, Frame] = field(default_factory=dict)
    pose: tuple[float, float, float] | None = None
    """(x_m, y_m, yaw_rad) nearest to the step, within the tolerance."""
    actions: dict[Source, ActionRecord] = field(default_factory=dict)
    """The newest action of each source (the log's own and the sidecar's labels)."""

    def action(self, sources: Sequence[Source] | None = None) -> ActionRecord | None:
        """The action from the first of `sources` present. Default: the log's own
        action (EXPERT, TELEOP or POLICY), then the labels in priority order."""
        order = sources or (Source.EXPERT, Source.TELEOP, Source.POLICY, *LABEL_PRIORITY)
        for s in order:
            if s in self.actions:
                return self.actions[s]
        return None

    def label(self) -> ActionRecord | None:
        """The label a labeller gave: GUI over IDM over FLOW."""
        return self.action(LABEL_PRIORITY)


def _add_action(into: dict[int, dict[Source, ActionRecord]], log_time_ns: int, msg: Any) -> None:
    """Keep the newest action per (step, source); NO_ACTION retracts."""
    try:
        source = Source(msg.source)
    except ValueError:
        return
    per_step = into.setdefault(int(msg.step), {})
    old = per_step.get(source)
    if old is not None and old.log_time_ns > log_time_ns:
        return
    if msg.action == NO_ACTION:
        per_step.pop(source, None)
        return
    per_step[source] = ActionRecord(
        action=Action(msg.action),
        source=source,
        confidence=float(msg.confidence),
        blocked=bool(msg.blocked),
        stamp_ns=stamp_ns(msg),
        log_time_ns=log_time_ns,
    )


def read_labels(sidecar: str | Path) -> dict[int, dict[Source, ActionRecord]]:
    """step index -> source -> newest label, from a `.labels.mcap` file."""
    labels: dict[int, dict[Source, ActionRecord]] = {}
    with LogReader(sidecar) as reader:
        for m, msg in reader.decoded(topics.LABEL_TOPICS):
            if m.typename == topics.ACTION_TYPE:
                _add_action(labels, m.log_time_ns, msg)
    return labels


def _nearest(stamps: list[int], t: int) -> int | None:
    """Index of the stamp nearest to t in a sorted list."""
    if not stamps:
        return None
    i = bisect.bisect_left(stamps, t)
    if i == 0:
        return 0
    if i == len(stamps):
        return i - 1
    return i if stamps[i] - t < t - stamps[i - 1] else i - 1


def _as_of(stamps: list[int], t: int) -> int | None:
    """Index of the newest stamp at or before t in a sorted list."""
    i = bisect.bisect_right(stamps, t) - 1
    return i if i >= 0 else None


def read_steps(
    log: str | Path,
    *,
    tolerance_s: float = DEFAULT_TOLERANCE_S,
    cameras: Iterable[str] | None = None,
    with_frames: bool = True,
) -> list[StepView]:
    """All steps of one log, in step-time order.

    Frames are kept only for steps they belong to, so memory is one frame per
    step and camera, whatever the camera rate.
    """
    tol_ns = int(tolerance_s * 1e9)
    log = Path(log)
    with LogReader(log) as reader:
        as_of = reader.metadata is not None and reader.metadata.kind == LogKind.ROBOT
        steps: list[StepView] = []
        episodes: list[tuple[int, int]] = []  # (stamp, index)
        poses: list[tuple[int, tuple[float, float, float]]] = []
        by_step: dict[int, dict[Source, ActionRecord]] = {}
        fixed = [topics.STEP, topics.EPISODE, topics.POSE, topics.ACTION]
        for m, msg in reader.decoded(fixed):
            if m.topic == topics.ACTION and m.typename == topics.ACTION_TYPE:
                _add_action(by_step, m.log_time_ns, msg)
            elif m.topic == topics.STEP and m.typename == topics.STEP_TYPE:
                steps.append(StepView(log=log, index=int(msg.index), stamp_ns=stamp_ns(msg), log_time_ns=m.log_time_ns))
            elif m.topic == topics.EPISODE and m.typename == topics.EPISODE_TYPE:
                episodes.append((stamp_ns(msg), int(msg.index)))
            elif m.topic == topics.POSE and hasattr(msg, "pose"):
                p = msg.pose
                poses.append((stamp_ns(msg), (float(p.position.x), float(p.position.y), yaw_of(p))))
        steps.sort(key=lambda s: s.stamp_ns)
        step_stamps = [s.stamp_ns for s in steps]
        episodes.sort()
        poses.sort(key=lambda p: p[0])
        pose_stamps = [p[0] for p in poses]
        episode_stamps = [e[0] for e in episodes]
        for s in steps:
            k = bisect.bisect_right(episode_stamps, s.stamp_ns) - 1
            s.episode = episodes[k][1] if k >= 0 else 0
            j = (_as_of if as_of else _nearest)(pose_stamps, s.stamp_ns)
            if j is not None and abs(pose_stamps[j] - s.stamp_ns) <= tol_ns:
                s.pose = poses[j][1]

        if with_frames and steps:
            wanted = set(cameras) if cameras is not None else None
            image_topics = [
                t for t in reader.topics() if (c := topics.camera_of(t)) and (wanted is None or c in wanted)
            ]
            best: dict[tuple[int, str], tuple[int, Frame]] = {}
            for m, msg in reader.decoded(image_topics):
                cam = topics.camera_of(m.topic)
                if cam is None or not hasattr(msg, "data"):
                    continue
                t = stamp_ns(msg)
                if as_of:  # every step within the tolerance at or after the frame
                    lo = bisect.bisect_left(step_stamps, t)
                    hits = range(lo, bisect.bisect_right(step_stamps, t + tol_ns, lo=lo))
                else:
                    i = _nearest(step_stamps, t)
                    hits = range(0) if i is None or abs(step_stamps[i] - t) > tol_ns else range(i, i + 1)
                for i in hits:
                    err = abs(step_stamps[i] - t)
                    key = (i, cam)
                    if key not in best or err < best[key][0]:
                        best[key] = (err, Frame(cam, t, bytes(msg.data), str(msg.format)))
            for (i, cam), (_, frame) in best.items():
                steps[i].frames[cam] = frame

    sidecar = labels_path(log)
    if sidecar.exists():
        for idx, per_source in read_labels(sidecar).items():
            by_step.setdefault(idx, {}).update(per_source)
    for s in steps:
        s.actions = dict(by_step.get(s.index, {}))
    return steps


def iter_steps(paths: Iterable[str | Path], **kwargs: Any) -> Iterator[StepView]:
    """Steps of every log in a log set, log by log."""
    for log in expand_logs(paths):
        yield from read_steps(log, **kwargs)
