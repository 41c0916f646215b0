"""`legnav replay`: stream logs into rerun with legnav's semantic view.

rerun opens MCAP natively, but knows nothing of steps, actions or episodes.
Here each log becomes one rerun recording (named after the file) with camera
panels, a top-down map (trajectory, current pose, start and goal), action lanes
per source with the labellers' agreement, the episode outcome and an event log,
on three timelines: `log_time` (MCAP log time), `step` and `episode`.

Memory stays flat in log length: messages are streamed from the log's index and
held only for a short delay window (twice the step tolerance of log time), so a
frame that arrives just before its `/step` still lands on that step.
"""

from __future__ import annotations

import fnmatch
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from tqdm import tqdm

from ..errors import LegnavError, UsageError
from ..schemas import NO_ACTION, Action, Outcome, Source, topics
from ..schemas.messages import NS_PER_S, stamp_ns, yaw_of
from . import blueprint as bp
from .logset import expand_logs, labels_path
from .reader import LogMessage, LogReader
from .steps import DEFAULT_TOLERANCE_S, ActionRecord, read_labels

#: Points per trajectory line strip; a new strip starts when one is full, so a
#: pose costs O(1) however long the episode (the strips stay visible together).
TRAJECTORY_PIECE = 100
#: Recent steps kept to place frames and poses on the step timeline.
RECENT_STEPS = 256

_COLORS = {"robot": (255, 140, 0), "goal": (40, 200, 80), "start": (150, 150, 150), "path": (255, 200, 60)}
_MEDIA = {"jpeg": "image/jpeg", "jpg": "image/jpeg", "png": "image/png"}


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

    def blueprint(self) -> Any:
        return bp.build_blueprint(self.cameras)


def plan_replay(paths: Sequence[str | Path], options: ReplayOptions) -> ReplayPlan:
    """Expand the log set, check `--topics` against it and gather the cameras.

    Reads only the summaries, so it is quick on any log size.
    """
    logs = expand_logs(paths)
    roots = [Path(p) for p in paths]
    names = [_display_name(log, roots) for log in logs]
    cameras: dict[str, list[str]] = {}
    matched: set[str] = set()
    total = 0
    for log in logs:
        with LogReader(log) as reader:
            roles = _camera_roles(reader)
            log_topics = list(reader.topics())
            shown = [t for t in log_topics if _selected(t, options.topics)]
            for pattern in options.topics:
                if any(_match(t, pattern) for t in log_topics):
                    matched.add(pattern)
            for t in shown:
                cam = topics.camera_of(t)
                if cam is not None:
                    role = roles.get(cam, bp.OTHER)
                    if cam not in cameras.setdefault(role, []):
                        cameras[role].append(cam)
            counts = reader.message_counts() or {}
            total += sum(counts.get(t, 0) for t in set(shown) | {topics.STEP})
    missing = [p for p in options.topics if p not in matched]
    if missing:
        raise UsageError(
            f"--topics {', '.join(missing)}: no such topic in {'the log' if len(logs) == 1 else 'any of the logs'} "
            f"(topics: {', '.join(sorted({t for log in logs for t in _topics_of(log)}))})"
        )
    return ReplayPlan(logs=logs, names=names, cameras=cameras, total_messages=total, options=options)


def stream_plan(plan: ReplayPlan, connect: Callable[[rr.RecordingStream], None]) -> ReplayStats:
    """Stream each log of `plan` into a new recording that `connect` gives a sink.

    One recording per log, all in the `legnav` application, so they share the
    blueprint and each log is its own entry in the viewer's recording list.
    """
    stats = ReplayStats()
    with tqdm(
        total=plan.total_messages or None,
        unit="msg",
        unit_scale=True,
        desc="replay",
        file=sys.stderr,
        disable=None if plan.options.progress else True,
        dynamic_ncols=True,
    ) as bar:
        for log, name in zip(plan.logs, plan.names):
            rec = rr.RecordingStream(bp.APPLICATION_ID, recording_id=uuid.uuid4().hex)
            rec.set_log_time_enabled(False)  # our `log_time` is the MCAP log time, not the wall clock
            connect(rec)
            stream_log(rec, log, name, plan.options, stats=stats, bar=bar)
            rec.flush()
            rec.disconnect()
    return stats


# -- sinks ---------------------------------------------------------------------


def replay_save(paths: Sequence[str | Path], out: str | Path, options: ReplayOptions) -> ReplayStats:
    """Write an `.rrd` (no viewer). Several logs: one recording each, merged into one file."""
    out = Path(out)
    if out.suffix != ".rrd":
        raise UsageError(f"--save {out}: the recording file must end in .rrd")
    if out.is_dir():
        raise UsageError(f"--save {out}: is a directory")
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    out.parent.mkdir(parents=True, exist_ok=True)
    if len(plan.logs) == 1:
        tmp = out.with_name(out.name + ".partial")
        stats = stream_plan(plan, lambda rec: rec.save(tmp, default_blueprint=blueprint))
        tmp.replace(out)
        return stats
    with tempfile.TemporaryDirectory(prefix=".legnav-replay-", dir=out.parent) as tmpdir:
        parts: list[Path] = []

        def save_part(rec: rr.RecordingStream) -> None:
            parts.append(Path(tmpdir) / f"{len(parts):06d}.rrd")
            rec.save(parts[-1], default_blueprint=blueprint)

        stats = stream_plan(plan, save_part)
        merge = subprocess.run(
            [rerun_cli(), "rrd", "merge", "-o", str(out), *map(str, parts)],
            capture_output=True,
            text=True,
        )
        if merge.returncode != 0:
            raise LegnavError(f"--save {out}: `rerun rrd merge` failed: {merge.stderr.strip()[-500:]}")
    return stats


def replay_spawn(paths: Sequence[str | Path], options: ReplayOptions, *, port: int = 9876) -> ReplayStats:
    """Stream to a native viewer, started unless one already listens on `port`."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("no display for a viewer window (DISPLAY is not set): use --save out.rrd or --web")
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    return stream_plan(plan, lambda rec: rec.spawn(port=port, connect=True, default_blueprint=blueprint))


class WebViewer:
    """The rerun web viewer and its gRPC proxy, in a `rerun --serve-web` child
    process bound to `bind` (127.0.0.1 by default; the SDK cannot choose a bind
    address itself). Port 0 picks a free port."""

    def __init__(self, *, bind: str = "127.0.0.1", web_port: int = 9090, grpc_port: int = 9876) -> None:
        self.bind = bind
        self.web_port = web_port or _free_port(bind)
        self.grpc_port = grpc_port or _free_port(bind)
        host = "127.0.0.1" if bind in ("0.0.0.0", "::", "") else bind
        self.grpc_url = f"rerun+http://{host}:{self.grpc_port}/proxy"
        self.url = f"http://{host}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"
        self._proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()

    def start(self, timeout_s: float = 30.0) -> "WebViewer":
        cmd = [
            rerun_cli(), "--serve-web", "--bind", self.bind,
            "--web-viewer-port", str(self.web_port), "--port", str(self.grpc_port),
        ]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        host = self.grpc_url.split("//")[1].split(":")[0]
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                break
            if all(_listening(host, p) for p in (self.grpc_port, self.web_port)):
                return self
            time.sleep(0.1)
        self._log.seek(0)
        tail = self._log.read().decode(errors="replace").strip()[-400:]
        self.close()
        raise LegnavError(f"--web: the rerun web viewer did not start on {self.bind}:{self.web_port}/{self.grpc_port}: {tail}")

    def connect(self, rec: rr.RecordingStream, blueprint: Any) -> None:
        rec.connect_grpc(self.grpc_url, default_blueprint=blueprint)

    def wait(self) -> int:
        assert self._proc is not None
        return self._proc.wait()

    def close(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._log.close()

    def __enter__(self) -> "WebViewer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def replay_web(paths: Sequence[str | Path], options: ReplayOptions, viewer: WebViewer) -> ReplayStats:
    """Stream every log to a started WebViewer (it keeps the data for late browsers)."""
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    return stream_plan(plan, lambda rec: viewer.connect(rec, blueprint))


def stream_log(
    rec: rr.RecordingStream,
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
                rr.AnyValues(kind=meta.kind.value, world=meta.world, seed="" if meta.seed is None else str(meta.seed), log=str(log)),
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
        labels = read_labels(sidecar) if sidecar.exists() and (not options.topics or _selected(topics.ACTION, options.topics)) else {}
        streamer = _LogStreamer(rec, _camera_roles(reader), labels, options, stats, set(shown))
        streamer.run(reader, reader.messages(sorted(set(shown) | {topics.STEP}), **window), bar)
    stats.logs += 1


class _LogStreamer:
    """Maps one log's messages to rerun entities, through a short delay buffer."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        roles: dict[str, str],
        labels: dict[int, dict[Source, ActionRecord]],
        options: ReplayOptions,
        stats: ReplayStats,
        shown: set[str],
    ) -> None:
        self.rec = rec
        self.roles = roles
        self.labels = labels
        self.stats = stats
        self.shown = shown
        self.tol_ns = int(options.tolerance_s * NS_PER_S)
        self.delay_ns = 2 * self.tol_ns
        self.pending: deque[tuple[int, str, str, Any]] = deque()
        self.recent_steps: deque[tuple[int, int]] = deque(maxlen=RECENT_STEPS)  # (stamp, index)
        self.step: tuple[int, int, int] | None = None  # (index, stamp, log time) of the open step
        self.own: dict[int, dict[Source, Action]] = {}
        self.trajectory: list[tuple[float, float]] = []
        self.piece = 0
        self.entities: dict[str, str] = {}
        self.extent: list[float] | None = None  # [min x, min y, max x, max y] drawn so far

    # -- pipeline ------------------------------------------------------------

    def run(self, reader: LogReader, messages: Iterator[LogMessage], bar: Any) -> None:
        for m in messages:
            if bar is not None:
                bar.update(1)
            if not reader.can_decode(m.typename):
                self._skip(m.topic)
                continue
            msg = reader.decode(m)
            if m.topic == topics.STEP and m.typename == topics.STEP_TYPE:
                self.recent_steps.append((stamp_ns(msg), int(msg.index)))
            self.pending.append((m.log_time_ns, m.topic, m.typename, msg))
            horizon = m.log_time_ns - self.delay_ns
            while self.pending and self.pending[0][0] < horizon:
                self._emit(*self.pending.popleft())
        while self.pending:
            self._emit(*self.pending.popleft())
        self._close_step()
        if self.extent is not None:
            # a static frame around everything the map shows: frames the view at any time
            x0, y0, x1, y1 = self.extent
            pad = 0.3
            self.rec.log(
                bp.MAP_EXTENT,
                rr.Boxes2D(mins=[[x0 - pad, -y1 - pad]], sizes=[[x1 - x0 + 2 * pad, y1 - y0 + 2 * pad]], colors=[(90, 90, 90)], radii=0.01),
                static=True,
            )

    def _emit(self, log_time_ns: int, topic: str, typename: str, msg: Any) -> None:
        self.stats.messages += 1
        if topic == topics.STEP and typename == topics.STEP_TYPE:
            self._on_step(log_time_ns, msg)
            return
        if topic not in self.shown:
            return
        camera = topics.camera_of(topic)
        if camera is not None and typename == topics.IMAGE_TYPE:
            self._on_frame(log_time_ns, camera, msg)
        elif topic == topics.POSE and hasattr(msg, "pose"):
            self._on_pose(log_time_ns, msg)
        elif topic == topics.ACTION and typename == topics.ACTION_TYPE:
            self._on_action(log_time_ns, msg)
        elif topic == topics.EPISODE and typename == topics.EPISODE_TYPE:
            self._on_episode(log_time_ns, msg)
        else:
            self._skip(topic)

    def _skip(self, topic: str) -> None:
        self.stats.skipped[topic] = self.stats.skipped.get(topic, 0) + 1

    # -- time ----------------------------------------------------------------

    def _at(self, log_time_ns: int, step: int | None) -> None:
        self.rec.set_time(bp.LOG_TIME, timestamp=np.datetime64(log_time_ns, "ns"))
        if step is None:
            self.rec.disable_timeline(bp.STEP)
        else:
            self.rec.set_time(bp.STEP, sequence=step)

    def _nearest_step(self, t_ns: int) -> int | None:
        best, best_err = None, self.tol_ns + 1
        for s_ns, index in self.recent_steps:
            err = abs(s_ns - t_ns)
            if err < best_err:
                best, best_err = index, err
        return best

    # -- messages --------------------------------------------------------------

    def _on_step(self, log_time_ns: int, msg: Any) -> None:
        self._close_step()
        index = int(msg.index)
        self.step = (index, stamp_ns(msg), log_time_ns)
        self.stats.steps += 1
        for source, label in sorted(self.labels.get(index, {}).items()):
            self._at(log_time_ns, index)
            self.rec.log(bp.action_entity(source.name), rr.StateChange(state=_action_text(label.action, label.blocked)))
            self.rec.log(bp.EVENTS, rr.TextLog(f"step {index}: label {source.name} {label.action.name} ({label.confidence:.2f})", level="DEBUG"))
            self.stats.labels += 1

    def _close_step(self) -> None:
        """Once a step is over: did the log's action and the labels agree?"""
        if self.step is None:
            return
        index, _, log_time_ns = self.step
        said: dict[Source, Action] = dict(self.own.pop(index, {}))
        said.update({s: r.action for s, r in self.labels.get(index, {}).items()})
        for k in [k for k in self.own if k < index]:
            del self.own[k]
        self.step = None
        if len(said) < 2:
            return
        self._at(log_time_ns, index)
        if len(set(said.values())) == 1:
            self.rec.log(bp.AGREEMENT, rr.StateChange(state="agree"))
            return
        detail = " ".join(f"{s.name}={a.name}" for s, a in sorted(said.items()))
        self.rec.log(bp.AGREEMENT, rr.StateChange(state=f"disagree: {detail}"))
        self.rec.log(bp.EVENTS, rr.TextLog(f"step {index}: sources disagree: {detail}", level="WARN"))
        self.stats.disagreements += 1

    def _on_frame(self, log_time_ns: int, camera: str, msg: Any) -> None:
        entity = self.entities.get(camera)
        if entity is None:
            entity = self.entities[camera] = bp.camera_entity(self.roles.get(camera, bp.OTHER), camera)
        fmt = str(msg.format).lower()
        media = next((v for k, v in _MEDIA.items() if k in fmt), "image/jpeg")
        self._at(log_time_ns, self._nearest_step(stamp_ns(msg)))
        self.rec.log(entity, rr.EncodedImage(contents=msg.data.tobytes(), media_type=media))
        self.stats.frames[camera] = self.stats.frames.get(camera, 0) + 1

    def _on_pose(self, log_time_ns: int, msg: Any) -> None:
        p = msg.pose
        x, y, yaw = float(p.position.x), float(p.position.y), yaw_of(p)
        self._at(log_time_ns, self._nearest_step(stamp_ns(msg)))
        point = (x, -y)  # rerun's 2D views grow y downwards; the map shows +y up
        self.rec.log(bp.ROBOT, *_pose_marker(x, y, yaw, "robot", radius=0.05))
        if len(self.trajectory) >= TRAJECTORY_PIECE:
            self.trajectory = self.trajectory[-1:]
            self.piece += 1
        self.trajectory.append(point)
        self.rec.log(
            f"{bp.TRAJECTORY}/{self.piece}",
            rr.LineStrips2D([self.trajectory], colors=[_COLORS["path"]], radii=0.02),
        )
        self._grow_extent(x, y)
        self.stats.poses += 1

    def _grow_extent(self, x: float, y: float) -> None:
        if self.extent is None:
            self.extent = [x, y, x, y]
        else:
            e = self.extent
            e[0], e[1], e[2], e[3] = min(e[0], x), min(e[1], y), max(e[2], x), max(e[3], y)

    def _on_action(self, log_time_ns: int, msg: Any) -> None:
        step = int(msg.step)
        try:
            source = Source(msg.source)
        except ValueError:
            self._skip(topics.ACTION)
            return
        self._at(log_time_ns, step)
        if msg.action == NO_ACTION:
            self.rec.log(bp.action_entity(source.name), rr.StateChange(state=None))
            self.rec.log(bp.EVENTS, rr.TextLog(f"step {step}: {source.name} retracted", level="DEBUG"))
            self.own.get(step, {}).pop(source, None)
            return
        action = Action(msg.action)
        self.own.setdefault(step, {})[source] = action
        self.rec.log(bp.action_entity(source.name), rr.StateChange(state=_action_text(action, bool(msg.blocked))))
        extra = (" (blocked)" if msg.blocked else "") + (f" p={msg.confidence:.2f}" if msg.confidence < 1.0 else "")
        self.rec.log(bp.EVENTS, rr.TextLog(f"step {step}: {source.name} {action.name}{extra}", level="INFO"))
        self.stats.actions += 1

    def _on_episode(self, log_time_ns: int, msg: Any) -> None:
        index = int(msg.index)
        outcome = Outcome(msg.outcome) if msg.outcome in Outcome._value2member_map_ else Outcome.RUNNING
        self.rec.set_time(bp.EPISODE, sequence=index)
        step = self._nearest_step(stamp_ns(msg))
        if step is None and self.step is not None:
            step = self.step[0]
        self._at(log_time_ns, step)
        start = (msg.start.x, msg.start.y, msg.start.theta)
        goal = (msg.goal.x, msg.goal.y, msg.goal.theta)
        if outcome == Outcome.RUNNING:
            self.rec.log(bp.TRAJECTORY, rr.Clear(recursive=True))
            self.trajectory, self.piece = [], self.piece + 1
            text = (
                f"episode {index} starts: start ({_xyyaw(start)}) -> goal ({_xyyaw(goal)})"
                + (f", goal image from '{msg.goal_camera}'" if msg.goal_camera else "")
                + (f", optimal {msg.optimal_distance} steps" if msg.optimal_distance else "")
                + (f", limit {msg.step_limit}" if msg.step_limit else "")
            )
            level = "INFO"
        else:
            text = f"episode {index} {outcome.name} after {msg.steps_taken} steps" + (
                f" (optimal {msg.optimal_distance})" if msg.optimal_distance else ""
            )
            level = "INFO" if outcome == Outcome.SUCCESS else "WARN"
        self._grow_extent(goal[0], goal[1])
        self._grow_extent(start[0], start[1])
        self.rec.log(bp.GOAL, *_pose_marker(*goal, "goal", radius=0.06))
        self.rec.log(bp.START, *_pose_marker(*start, "start", radius=0.04))
        self.rec.log(bp.OUTCOME, rr.StateChange(state=outcome.name))
        self.rec.log(bp.EVENTS, rr.TextLog(text, level=level))
        self.stats.episodes += 1


# -- helpers ------------------------------------------------------------------


def _pose_marker(x: float, y: float, yaw: float, what: str, *, radius: float) -> tuple[Any, Any]:
    """A dot and a heading arrow at (x, y, yaw), drawn with +y up."""
    length = 2.5 * radius
    color = [_COLORS[what]]
    return (
        rr.Points2D([[x, -y]], radii=radius, colors=color, labels=[what]),
        rr.Arrows2D(origins=[[x, -y]], vectors=[[length * math.cos(yaw), -length * math.sin(yaw)]], colors=color, radii=radius / 5),
    )


def _action_text(action: Action, blocked: bool) -> str:
    return action.name + (" (blocked)" if blocked else "")


def _xyyaw(p: tuple[float, float, float]) -> str:
    return f"{p[0]:.2f}, {p[1]:.2f}, {math.degrees(p[2]):.0f} deg"


def _camera_roles(reader: LogReader) -> dict[str, str]:
    meta = reader.metadata
    return {c.name: c.role.value for c in meta.rig} if meta is not None else {}


def _first_log_time(reader: LogReader) -> int | None:
    for m in reader.messages():
        return m.log_time_ns
    return None


def _match(topic: str, pattern: str) -> bool:
    return topic == pattern or fnmatch.fnmatchcase(topic, pattern)


def _selected(topic: str, patterns: Sequence[str]) -> bool:
    return not patterns or any(_match(topic, p) for p in patterns)


def rerun_cli() -> str:
    """The `rerun` binary shipped in the rerun-sdk wheel (run directly, not through
    `python -m rerun`, whose wrapper would outlive a terminate())."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    import rerun_cli as pkg

    exe = Path(pkg.__file__).with_name("rerun.exe" if sys.platform.startswith("win") else "rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if not found:
        raise LegnavError("the `rerun` binary of rerun-sdk was not found; reinstall rerun-sdk")
    return found


def _free_port(bind: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((bind if bind not in ("", "::") else "127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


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


__all__ = [
    "ReplayOptions", "ReplayPlan", "ReplayStats", "WebViewer", "plan_replay", "replay_save",
    "replay_spawn", "replay_web", "stream_log", "stream_plan",
]
