"""`legnav replay`: stream logs into rerun with legnav's semantic view.

rerun opens MCAP natively, but knows nothing of steps, actions or episodes.
Here each log becomes one rerun recording (named after the file) with camera
panels, a top-down map (trajectory, current pose, start and goal), action lanes
per source with the labellers' agreement, the episode outcome and an event log,
on three timelines: `log_time` (MCAP log time), `step` and `episode`.

This module plans a replay (which logs, topics, window, cameras) and streams
each log; `rerun_mapping` turns messages into rows, `rerun_sinks` says where
the recording goes (file, native viewer, web viewer).
"""

from __future__ import annotations

import atexit
import contextlib
import fnmatch
import gc
import logging
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import LogError, UsageError
from ..schemas import deserialize, topics
from ..schemas.messages import NS_PER_S
from ._rerun import blueprint as bp
from ._rerun import arrow as rerun_arrow, cameras as rerun_cameras, rows as rerun_rows
from ..log.logset import expand_logs, labels_path
from ..log.reader import LogReader
from ._rerun.mapping import LogStreamer, image_camera
from ._rerun.native import Recording
from ._rerun.spans import SpanMapper
from ..log.steps import DEFAULT_TOLERANCE_S

_log = logging.getLogger("legnav")


@dataclass(frozen=True)
class ReplayOptions:
    """What to replay from each log. Validated once, here."""

    topics: tuple[str, ...] = ()
    """Topic names or glob patterns (`/camera/*`) to show; empty shows all."""
    from_s: float | None = None
    """Start of the window, seconds after the log's first message."""
    to_s: float | None = None
    """End of the window (exclusive), seconds after the log's first message."""
    tolerance_s: float = DEFAULT_TOLERANCE_S
    """A frame or pose belongs to the step nearest in time within this tolerance."""
    progress: bool = True

    def __post_init__(self) -> None:
        if self.from_s is not None and self.from_s < 0:
            raise UsageError(f"--from must be >= 0 seconds (got {self.from_s})")
        if self.to_s is not None and self.to_s <= 0:
            raise UsageError(f"--to must be > 0 seconds (got {self.to_s})")
        if self.from_s is not None and self.to_s is not None and self.to_s <= self.from_s:
            raise UsageError(f"--to ({self.to_s}) must be after --from ({self.from_s})")
        if self.tolerance_s <= 0:
            raise UsageError("the step tolerance must be positive")


@dataclass
class ReplayStats:
    """What a replay sent, per kind; `legnav replay` prints it and tests check it."""

    logs: int = 0
    messages: int = 0
    frames: dict[str, int] = field(default_factory=dict)
    steps: int = 0
    poses: int = 0
    actions: int = 0
    labels: int = 0
    disagreements: int = 0
    episodes: int = 0
    skipped: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        frames = ", ".join(f"{c} {n}" for c, n in sorted(self.frames.items())) or "none"
        text = (
            f"{self.logs} log(s), {self.messages} messages: {self.steps} steps, frames ({frames}), "
            f"{self.poses} poses, {self.actions} actions, {self.labels} labels "
            f"({self.disagreements} steps where labellers disagree), {self.episodes} episode records"
        )
        if self.skipped:
            text += "; not shown: " + ", ".join(f"{t} ({n})" for t, n in sorted(self.skipped.items()))
        return text


@dataclass(frozen=True)
class ReplayPlan:
    """The logs to replay, their cameras by role and the shared blueprint."""

    logs: list[Path]
    names: list[str]
    cameras: dict[str, list[str]]
    total_messages: int
    options: ReplayOptions
    telemetry: list[str] = field(default_factory=list)
    """Cameras with an IMU topic: their gyro and accelerometer are plotted beside their pictures."""

    def blueprint(self) -> bp.Layout:
        return bp.build_blueprint(self.cameras, self.telemetry)


def plan_replay(paths: Sequence[str | Path], options: ReplayOptions) -> ReplayPlan:
    """Expand the log set, check `--topics` against it and gather the cameras.

    Reads only the summaries, so it is quick on any log size. A log with no message (cut
    short before its first whole chunk, or empty) is left out with a warning; when every
    log is, that is the error.
    """
    logs = expand_logs(paths)
    roots = [Path(p) for p in paths]
    cameras: dict[str, list[str]] = {}
    telemetry: list[str] = []
    matched: set[str] = set()
    total = 0
    empty: list[tuple[Path, str]] = []
    for log in logs:
        with LogReader(log) as reader:
            why = reader.why_empty()
            if why is not None:
                empty.append((log, why))
                continue
            roles = _camera_roles(reader)
            types = reader.topics()
            log_topics = list(types)
            shown = [t for t in log_topics if _selected(t, options.topics)]
            for pattern in options.topics:
                if any(_match(t, pattern) for t in log_topics):
                    matched.add(pattern)
            for t in shown:
                cam = image_camera(t, types[t])
                if cam is not None:
                    role = roles.get(cam, bp.OTHER)
                    if cam not in cameras.setdefault(role, []):
                        cameras[role].append(cam)
                imu_cam = topics.imu_camera_of(t) if types[t] == topics.IMU_TYPE else None
                if imu_cam is not None and imu_cam not in telemetry:
                    telemetry.append(imu_cam)
            counts = reader.message_counts() or {}
            total += sum(counts.get(t, 0) for t in set(shown) | {topics.STEP})
    if len(empty) == len(logs):
        first, why = empty[0]
        more = f" (and the other {len(empty) - 1} logs given: none has a message)" if len(empty) > 1 else ""
        raise LogError(first, f"nothing to replay: it {why}{more}")
    for log, why in empty:
        _log.warning("%s: nothing to replay: it %s; left out", log, why)
    logs = [log for log in logs if log not in {e for e, _ in empty}]
    names = [_display_name(log, roots) for log in logs]
    missing = [p for p in options.topics if p not in matched]
    if missing:
        raise UsageError(
            f"--topics {', '.join(missing)}: no such topic in {'the log' if len(logs) == 1 else 'any of the logs'} "
            f"(topics: {', '.join(sorted({t for log in logs for t in _topics_of(log)}))})"
        )
    return ReplayPlan(
        logs=logs, names=names, cameras=cameras, total_messages=total, options=options, telemetry=telemetry
    )


def stream_plan(plan: ReplayPlan, connect: Callable[[Recording], None]) -> ReplayStats:
    """Stream each log of `plan` into a new recording that `connect` gives a sink.

    One recording per log, all in the `legnav` application, so they share the
    blueprint and each log is its own entry in the viewer's recording list.
    """
    stats = ReplayStats()
    # the replay allocates many short-lived containers and no cycles of note: with the
    # modules imported so far (rerun's are many) out of the collector's sight and a
    # larger first generation, collections stop rescanning them (~5 % of the CPU)
    thresholds = gc.get_threshold()
    gc.freeze()
    _skip_collection_at_exit()
    gc.set_threshold(max(thresholds[0], 20_000), *thresholds[1:])
    try:
        return _stream_plan(plan, connect, stats)
    finally:
        gc.set_threshold(*thresholds)
        gc.unfreeze()


_EXIT_FREEZE: list[bool] = []


def _skip_collection_at_exit() -> None:
    """At exit Python's collector scans every object once more (rerun's modules:
    ~0.15-0.3 s, as long as a tenth of the replay); frozen objects it leaves alone.
    Registered once per process that replays; by then nothing is left to collect."""
    if not _EXIT_FREEZE:
        atexit.register(gc.freeze)
        _EXIT_FREEZE.append(True)


def _stream_plan(plan: ReplayPlan, connect: Callable[[Recording], None], stats: ReplayStats) -> ReplayStats:
    with _progress(plan) as bar:
        for log, name in zip(plan.logs, plan.names):
            rec = Recording(bp.APPLICATION_ID)
            rec.set_log_time_enabled(False)  # our `log_time` is the MCAP log time, not the wall clock
            connect(rec)
            stream_log(rec, log, name, plan.options, stats=stats, bar=bar)
            rec.flush()
            rec.disconnect()
    return stats


def _progress(plan: ReplayPlan) -> Any:
    """A tqdm bar over the plan's messages, or none (`bar` None) without `progress`."""
    if not plan.options.progress:
        return contextlib.nullcontext(None)
    from ..progress import progress_bar  # (tqdm's import is ~30 ms: not paid when nothing is shown)

    return progress_bar(
        total=plan.total_messages or None,
        unit="msg",
        unit_scale=True,
        desc="replay",
        file=sys.stderr,
        disable=None,
        dynamic_ncols=True,
    )


def stream_log(
    rec: Recording,
    log: Path,
    name: str,
    options: ReplayOptions,
    *,
    stats: ReplayStats,
    bar: Any = None,
) -> None:
    """Send one log to `rec` (the caller chose its sink and blueprint)."""
    with LogReader(log) as reader:
        meta = reader.metadata
        rec.send_recording_name(name)
        if meta is not None:
            rec.send_property(
                "legnav",
                {
                    "kind": meta.kind.value,
                    "world": meta.world,
                    "seed": "" if meta.seed is None else str(meta.seed),
                    "log": str(log),
                },
            )
        shown = [t for t in reader.topics() if _selected(t, options.topics)]
        start_ns = _first_log_time(reader)
        window: dict[str, int] = {}
        if start_ns is not None:
            rec.send_recording_start_time_nanos(start_ns)
            if options.from_s is not None:
                window["start_ns"] = start_ns + int(options.from_s * NS_PER_S)
            if options.to_s is not None:
                window["end_ns"] = start_ns + int(options.to_s * NS_PER_S)
        sidecar = labels_path(log)
        with_labels = sidecar.exists() and (
            not options.topics or any(_selected(t, options.topics) for t in topics.LABEL_TOPICS)
        )
        log_topics = reader.topics()
        # the labels are read once rerun's reader is under way (frames need none of them)
        streamer = LogStreamer(rec, _camera_roles(reader), {}, options.tolerance_s, stats, set(shown))
        streamer.types = dict(log_topics)

        def load_labels() -> None:
            streamer.labels = rerun_rows.read_labels(sidecar) if with_labels else {}

        # compressed frames go through rerun's own MCAP reader, on a thread beside
        # ours; so do the small topics when all of them are ones it reads for us
        bulk = [t for t in shown if log_topics.get(t) == topics.IMAGE_TYPE and streamer.camera_entity(t) is not None]
        imus = [t for t in shown if log_topics.get(t) == topics.IMU_TYPE and topics.imu_camera_of(t)]
        rest = sorted((set(shown) - set(bulk) - set(imus)) | {topics.STEP})
        fused = all(t not in log_topics or log_topics[t] == rerun_rows.TYPES.get(t) for t in rest)
        frames = rerun_cameras.open_frames(
            log, bulk, small=rest if fused else (), with_episodes=topics.EPISODE in shown, recover=reader.truncated
        )
        if frames is None:
            load_labels()
            _stream_python(streamer, reader, sorted(set(shown) | {topics.STEP}), window, bar)
        else:
            _stream_with_rerun(rec, streamer, reader, frames, rest, window, stats, bar, load_labels)
        for t in imus:
            _stream_imu(rec, reader, t, window, bar)
    stats.logs += 1


def _stream_imu(rec: Recording, reader: LogReader, topic: str, window: dict[str, int], bar: Any) -> None:
    """One camera's IMU as time series on the log-time timeline its pictures are on:
    `telemetry/<camera>/gyro/{x,y,z}` (rad/s) and `.../accel/{x,y,z}` (m/s^2)."""
    import numpy as np

    camera = topics.imu_camera_of(topic)
    times: list[int] = []
    rows: list[tuple[float, float, float, float, float, float]] = []
    for m in reader.messages([topic], **window):
        msg = deserialize(m.data, m.typename)
        w, a = msg.angular_velocity, msg.linear_acceleration
        times.append(m.log_time_ns)
        rows.append((w.x, w.y, w.z, a.x, a.y, a.z))
    if bar is not None:
        bar.update(len(rows))
    if not rows:
        return
    import pyarrow as pa

    timeline = {bp.LOG_TIME: pa.array(times, pa.timestamp("ns"))}
    values = np.asarray(rows, dtype=np.float64)
    chunks = [
        rerun_arrow.chunk(
            f"{bp.TELEMETRY}/{camera}/{what}/{axis}",
            timeline,
            rerun_arrow.columns("scalar", {"value": values[:, k].tolist()}),
        )
        for k, (what, axis) in enumerate((q, a) for q in ("gyro", "accel") for a in "xyz")
    ]
    rec.send_chunks(chunks)


def _stream_python(
    streamer: LogStreamer, reader: LogReader, wanted: list[str], window: dict[str, int], bar: Any
) -> None:
    """Every message through our reader: logs rerun's reader cannot open."""
    streamer.run(reader, reader.messages(wanted, **window), bar)


def _stream_with_rerun(
    rec: Recording,
    streamer: LogStreamer,
    reader: LogReader,
    frames: rerun_cameras.FrameSource,
    rest: list[str],
    window: dict[str, int],
    stats: ReplayStats,
    bar: Any,
    load_labels: Callable[[], None],
) -> None:
    """Frames (and the small topics, when `frames.small` has them) from rerun's
    reader on a worker thread; the mapping of the small topics here, once
    `load_labels` has given the streamer its labels."""
    entities = {t: ce for t in frames.topics if (ce := streamer.camera_entity(t)) is not None}
    worker = rerun_cameras.FrameWorker(rec, frames, entities, window, tol_ns=streamer.tol_ns, bar=bar)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.001)  # the worker needs the GIL briefly and often
    done = False
    try:
        worker.start()
        load_labels()
        if worker.fused:
            mapper = SpanMapper(streamer)  # a span's small topics at once, in numpy columns
            for span in worker.spans():
                read = mapper.feed(span)
                if bar is not None:
                    bar.update(read)
            mapper.close()
        else:
            streamer.run(reader, reader.messages(rest, **window), bar)
        done = True
    finally:
        if not done:  # our side failed: let the worker stop waiting on us
            worker.cancel()
            worker.join(timeout=5)
        sys.setswitchinterval(switch)
    worker.finish(stats)


def _camera_roles(reader: LogReader) -> dict[str, str]:
    meta = reader.metadata
    return {c.name: c.role.value for c in meta.rig} if meta is not None else {}


def _first_log_time(reader: LogReader) -> int | None:
    if not reader.truncated:
        first = rerun_cameras.first_log_time(reader.path)  # from the summary: no chunk to read
        if first is not None:
            return first
    for m in reader.messages():
        return m.log_time_ns
    return None


def _match(topic: str, pattern: str) -> bool:
    return topic == pattern or fnmatch.fnmatchcase(topic, pattern)


def _selected(topic: str, patterns: Sequence[str]) -> bool:
    return not patterns or any(_match(topic, p) for p in patterns)


def _topics_of(log: Path) -> list[str]:
    with LogReader(log) as reader:
        return list(reader.topics())


def _display_name(log: Path, roots: list[Path]) -> str:
    """The log's path relative to the folder it was found in (its file name otherwise)."""
    for root in roots:
        if root.is_dir():
            try:
                return str(log.resolve().relative_to(root.resolve()))
            except ValueError:
                continue
    return log.name


__all__ = ["ReplayOptions", "ReplayPlan", "ReplayStats", "plan_replay", "stream_log", "stream_plan"]
