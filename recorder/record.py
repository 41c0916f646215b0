"""`legnav record`: several live cameras into one human-demonstration log.

Every camera runs on its own threads (recorder/cameras.py) and writes its
frames through one LogWriter, stamped at capture on one clock; the main thread
writes `/step` at the step period, watches for cameras that stop delivering
(reported, and the recording goes on with the others) and keeps a status line.
Ctrl-C or SIGTERM ends the recording and finalises the log.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..progress import progress_bar
from ..errors import LogError, UsageError
from ..schemas import CameraSpec, LogKind, LogMetadata, Role, messages, topics
from .cameras import Camera, CameraConfig, CameraStats, open_cameras
from ..log.signals import exit_on_signals
from ..log.writer import LogWriter
from ..media import not_a_video, one_video_twice, same_files

log = logging.getLogger("legnav")


@dataclass(frozen=True)
class RecordConfig:
    """One `legnav record` run."""

    output: Path
    cameras: tuple[CameraConfig, ...]
    step_period_s: float = 1.0
    """`/step` is written this often (the instant each step's observation is taken)."""
    duration_s: float | None = None
    """Stop after this long; None records until Ctrl-C (or every camera has stopped)."""
    mounts: dict[str, tuple[float, float]] = field(default_factory=dict)
    """camera -> (height_m, pitch_deg), written into the rig metadata."""
    view: str | None = None
    """Live rerun view: "spawn" (a viewer window) or a `.rrd` path to stream into."""
    view_hz: float = 10.0
    """Frames per camera and second sent to the live view (the log keeps them all)."""
    stall_timeout_s: float = 2.0
    """A camera without a frame for this long is reported as stalled."""
    overwrite: bool = False
    force: bool = False
    """Record video files the check refuses as one camera twice (the same bytes or first picture)."""
    status: bool = True

    def __post_init__(self) -> None:
        if self.step_period_s <= 0:
            raise UsageError(f"--step-period {self.step_period_s}: must be positive")
        if self.duration_s is not None and self.duration_s <= 0:
            raise UsageError(f"--duration {self.duration_s}: must be positive")
        names = {c.name for c in self.cameras}
        unknown = sorted(set(self.mounts) - names)
        if unknown:
            raise UsageError(f"--mount {unknown[0]}: no camera of that name (cameras: {', '.join(sorted(names))})")
        if self.view is not None and self.view != "spawn" and not self.view.endswith(".rrd"):
            raise UsageError(f"--view {self.view!r}: expected 'spawn' or a path ending in .rrd")
        # (what is not a video is refused, in its own words, when the camera opens)
        files = [c for c in self.cameras if Path(c.source).is_file() and not_a_video(c.source) is None]
        twice = same_files([Path(c.source) for c in files])
        if twice is not None:
            raise UsageError(f"--camera: {twice[1]} is given for two cameras; each camera needs its own video")
        if not self.force and (why := one_video_twice([Path(c.source) for c in files])) is not None:
            raise UsageError(f"--camera: {why}; each camera needs its own video (--force records them)")


@dataclass
class RecordSummary:
    """What a recording kept, per camera and in all."""

    path: Path
    duration_s: float
    steps: int
    cameras: dict[str, dict[str, Any]]
    size_bytes: int
    cpu_s: float
    """Process CPU time (all threads) spent while recording."""
    interrupted: bool

    @property
    def dropped(self) -> int:
        return sum(int(c["dropped"]) for c in self.cameras.values())

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "duration_s": round(self.duration_s, 3),
            "steps": self.steps,
            "cameras": self.cameras,
            "dropped": self.dropped,
            "size_bytes": self.size_bytes,
            "cpu_s": round(self.cpu_s, 3),
            "interrupted": self.interrupted,
        }


class LiveView:
    """Frames into a rerun recording as they are captured, at most `max_hz` per camera."""

    def __init__(self, target: str, max_hz: float) -> None:
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream("legnav_record")
        if target == "spawn":
            from ..replay.rerun_sinks import NativeViewer

            viewer = NativeViewer(instead="use --view FILE.rrd instead").open()
            self.rec.connect_grpc(viewer.url)
        else:
            self.rec.save(target)
        self._min_gap_ns = int(1e9 / max_hz) if max_hz > 0 else 0
        self._last: dict[str, int] = {}
        self._lock = threading.Lock()

    def frame(self, camera: str, stamp_ns: int, jpeg: bytes) -> None:
        with self._lock:
            if stamp_ns - self._last.get(camera, -(1 << 62)) < self._min_gap_ns:
                return
            self._last[camera] = stamp_ns
        self.rec.set_time("capture", timestamp=stamp_ns * 1e-9)  # time is per thread in rerun
        self.rec.log(f"camera/{camera}", self._rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))

    def step(self, stamp_ns: int, index: int) -> None:
        self.rec.set_time("capture", timestamp=stamp_ns * 1e-9)
        self.rec.log("step", self._rr.Scalars(float(index)))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def _log_cut_short(path: Path, problem: str) -> LogError:
    """The error of a recording a failed write ended, whichever thread's write it was."""
    return LogError(path, f"{problem}; what reached the disk is kept, `legnav recover {path}` makes it a complete log")


def _camera_line(cam: Camera, now: float) -> str:
    st = cam.stats
    if st.ended:
        return f"{cam.name} STOPPED ({st.frames} fr)"
    return f"{cam.name} {st.fps(now):4.1f} fps {st.dropped} drop"


def record(cfg: RecordConfig) -> RecordSummary:
    """Record until the duration is reached, Ctrl-C/SIGTERM, or every camera stops."""
    cams = open_cameras(list(cfg.cameras))
    rig = tuple(
        CameraSpec(c.name, Role.HUMAN, *cfg.mounts.get(c.name, (0.0, 0.0)), width=c.size[0], height=c.size[1])
        for c in cams
    )
    meta = LogMetadata(
        kind=LogKind.HUMAN,
        rig=rig,
        extra={
            "recorder": "legnav record",
            "sources": json.dumps({c.name: c.cfg.source for c in cams}),
            "step_period_s": str(cfg.step_period_s),
        },
    )
    try:
        view = LiveView(cfg.view, cfg.view_hz) if cfg.view else None
    except Exception as e:
        for c in cams:
            c.stop(0.0)
        raise UsageError(f"--view {cfg.view}: cannot open the rerun view: {e}") from None
    steps = 0
    interrupted = False
    cpu0 = time.process_time()
    t_start = time.monotonic()
    reported: dict[str, str] = {}
    bar = progress_bar(
        total=cfg.duration_s,
        file=sys.stderr,
        disable=not cfg.status,
        bar_format="{desc}",
        dynamic_ncols=True,
    )
    try:
        with exit_on_signals(), LogWriter(cfg.output, meta, overwrite=cfg.overwrite) as writer:

            def sink(name: str, stamp_ns: int, jpeg: bytes, _size: tuple[int, int]) -> None:
                writer.write_image(name, stamp_ns, jpeg, log_time_ns=time.time_ns())  # log time: when written
                if view is not None:
                    view.frame(name, stamp_ns, jpeg)

            for c in cams:
                c.start(sink)
            try:
                next_step = t_start
                next_status = t_start
                while True:
                    now = time.monotonic()
                    elapsed = now - t_start
                    if cfg.duration_s is not None and elapsed >= cfg.duration_s:
                        break
                    if now >= next_step:
                        stamp = time.time_ns()
                        try:
                            writer.write(topics.STEP, messages.step(stamp, steps))
                        except LogError:
                            if writer.failed is None:
                                raise
                            raise _log_cut_short(cfg.output, writer.failed.problem) from None
                        if view is not None:
                            view.step(stamp, steps)
                        steps += 1
                        next_step = t_start + steps * cfg.step_period_s
                    _watch(cams, now, t_start, cfg.stall_timeout_s, reported)
                    if writer.failed is not None:  # a camera's write hit a full disk: the log ends here
                        raise _log_cut_short(cfg.output, writer.failed.problem)
                    if all(not c.alive for c in cams):
                        log.warning("every camera has stopped delivering; finishing the log")
                        break
                    if now >= next_status:
                        size = cfg.output.stat().st_size if cfg.output.exists() else 0
                        lines = " | ".join(_camera_line(c, now) for c in cams)
                        bar.set_description_str(
                            f"rec {elapsed:6.1f} s | {lines} | {size / 2**20:.1f} MiB | steps {steps}"
                        )
                        next_status = now + 0.5
                    wake = min(next_step, next_status, now + 0.1)
                    if cfg.duration_s is not None:
                        wake = min(wake, t_start + cfg.duration_s)
                    time.sleep(max(0.0, wake - time.monotonic()))
            except KeyboardInterrupt:
                interrupted = True
            finally:
                for c in cams:
                    c.stop()
                if view is not None:
                    view.close()
    finally:
        bar.close()
    duration = time.monotonic() - t_start
    per_cam = {c.name: _stats_json(c.stats, c, duration) for c in cams}
    return RecordSummary(
        path=cfg.output,
        duration_s=duration,
        steps=steps,
        cameras=per_cam,
        size_bytes=cfg.output.stat().st_size,
        cpu_s=time.process_time() - cpu0,
        interrupted=interrupted,
    )


def _watch(cams: list[Camera], now: float, t_start: float, stall_s: float, reported: dict[str, str]) -> None:
    """Report each camera that stalls, resumes or stops, once per change."""
    for c in cams:
        st = c.stats
        if st.ended:
            state = "ended"
            msg = f"camera {c.name} stopped delivering at {now - t_start:.1f} s ({st.ended}); recording goes on"
        elif now - st.last_frame_monotonic > stall_s:
            state = "stalled"
            msg = f"camera {c.name}: no frame for {now - st.last_frame_monotonic:.1f} s; recording goes on"
        else:
            state = "ok"
            msg = f"camera {c.name} delivers again"
        if state != reported.get(c.name, "ok"):
            (log.info if state == "ok" else log.warning)(msg)
            reported[c.name] = state


def _stats_json(st: CameraStats, cam: Camera, duration_s: float) -> dict[str, Any]:
    return {
        "source": cam.cfg.source,
        "frames": st.frames,
        "dropped": st.dropped,
        "dropped_source": st.dropped_source,
        "dropped_queue": st.dropped_queue,
        "fps": round(st.frames / duration_s, 2) if duration_s > 0 else 0.0,
        "size": f"{cam.size[0]}x{cam.size[1]}",
        "bytes": st.bytes,
        "ended": st.ended if st.ended not in ("stopped",) else "",
    }
