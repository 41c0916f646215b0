"""`legnav ingest`: video files (GoPro or any) into one time-aligned log.

One decode pass per file (files in parallel) measures the motion signal for
alignment and spools each frame, already cropped, resized and JPEG-encoded, to
a temporary file; the offsets are then estimated (recorder/align.py) or taken
from `--offsets`, and the frames of the window every camera covers are written
in time order on `/camera/<name>/image/compressed` with `/step` at the step
period. Frame times come from the container's timestamps, so 29.97, 30 and
60 fps files and any resolution mix freely.
"""

from __future__ import annotations

import heapq
import json
import logging
import os
import sys
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import cv2
import numpy as np
from tqdm import tqdm

from ..progress import progress_bar
from ..errors import LogError, UsageError
from ..schemas import CameraSpec, LogKind, LogMetadata, Role, messages, topics
from ..schemas.cdr import encode_imu
from .align import (
    AlignConfig,
    GyroSignal,
    MotionMeter,
    MotionSignal,
    OffsetEstimate,
    align,
    creation_time,
    is_weak,
    relative_rotation,
    rotation_angle_deg,
)
from .telemetry import Telemetry, quaternion_of, read_telemetry
from ..media import not_a_video, one_video_twice, same_files, thumbnail
from ..log.writer import LogWriter

log = logging.getLogger("legnav")


@dataclass(frozen=True)
class IngestConfig:
    """One `legnav ingest` run."""

    videos: tuple[Path, ...]
    names: tuple[str, ...]
    output: Path
    size: tuple[int, int] = (128, 128)
    """(width, height) of the frames in the log."""
    offsets_s: tuple[float, ...] | None = None
    """Manual start offsets (s, on the first file's clock); None estimates them."""
    step_period_s: float = 1.0
    max_fps: float | None = None
    """Keep at most this many frames per second and camera (None keeps all)."""
    fit: str = "crop"
    """"crop" the centre to the output's aspect, or "stretch" the whole frame."""
    mounts: dict[str, tuple[float, float]] = field(default_factory=dict)
    jpeg_quality: int = 90
    overwrite: bool = False
    force: bool = False
    """Ingest what the session checks refuse (one file twice, another session, a guessed offset)."""
    telemetry: bool = True
    """Read each file's telemetry (GoPro gpmd): IMU and GPS topics, alignment by gyro."""
    align: AlignConfig = AlignConfig()
    progress: bool = True
    workers: int = 0
    """Files decoded at once (0: one per CPU core)."""

    def __post_init__(self) -> None:
        if not self.videos:
            raise UsageError("ingest: give at least one video file")
        if len(self.names) != len(self.videos):
            raise UsageError(f"--names {','.join(self.names)!r}: {len(self.names)} names for {len(self.videos)} videos")
        if len(set(self.names)) != len(self.names):
            raise UsageError(f"--names {','.join(self.names)!r}: each camera needs its own name")
        for n in self.names:
            try:
                topics.check_camera_name(n)
            except ValueError as e:
                raise UsageError(f"--names: {e}") from None
        if self.offsets_s is not None and len(self.offsets_s) != len(self.videos):
            raise UsageError(f"--offsets: {len(self.offsets_s)} offsets for {len(self.videos)} videos")
        if self.step_period_s <= 0:
            raise UsageError(f"--step-period {self.step_period_s}: must be positive")
        if self.max_fps is not None and self.max_fps <= 0:
            raise UsageError(f"--fps {self.max_fps}: must be positive")
        if self.fit not in ("crop", "stretch"):
            raise UsageError(f"--fit {self.fit!r}: expected crop or stretch")
        unknown = sorted(set(self.mounts) - set(self.names))
        if unknown:
            raise UsageError(f"--mount {unknown[0]}: no camera of that name (names: {', '.join(self.names)})")
        twice = same_files([Path(v) for v in self.videos])
        if twice is not None:
            a, b = twice
            shown = f"{a} is given twice" if str(a) == str(b) else f"{a} and {b} are one file"
            raise UsageError(f"ingest: {shown}; each camera needs its own video")
        for v in self.videos:
            if Path(v).is_file() and (what := not_a_video(v)) is not None:  # FFmpeg would open it anyway
                raise LogError(v, f"{what}, not a video")
        if self.output.exists() and not self.overwrite:
            raise LogError(self.output, "already exists (pass --force to overwrite)")


@dataclass
class VideoTrack:
    """One decoded file: its frames spooled as JPEG, its motion signal."""

    path: Path
    name: str
    fps: float
    source_size: tuple[int, int]
    times_s: list[float]
    """Time of each kept frame on the file's own clock."""
    spans: list[tuple[int, int]]
    """(offset, length) of each kept frame's JPEG in the spool."""
    spool: IO[bytes]
    signal: MotionSignal
    creation_time_s: float | None
    creation_source: str
    first_thumb: np.ndarray
    """The first frame's thumbnail (`media.thumbnail`): two files that start alike are one view."""
    telemetry: Telemetry | None = None
    telemetry_note: str = ""
    """Why there is no telemetry ("" when there is)."""

    @property
    def gyro(self) -> GyroSignal | None:
        t = self.telemetry
        return None if t is None else GyroSignal(t.gyro_times_s, t.gyro_rad_s)

    @property
    def duration_s(self) -> float:
        return self.signal.duration_s

    def jpeg(self, k: int) -> bytes:
        off, n = self.spans[k]
        self.spool.seek(off)
        return self.spool.read(n)


@dataclass
class IngestResult:
    path: Path
    offsets: list[OffsetEstimate]
    tracks: list[dict[str, Any]]
    window_s: tuple[float, float]
    steps: int
    frames: int
    elapsed_s: float
    video_s: float
    imu_samples: int = 0

    @property
    def speed(self) -> float:
        """Video-seconds ingested per wall-clock second (all files together)."""
        return self.video_s / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "cameras": self.tracks,
            "window_s": [round(w, 4) for w in self.window_s],
            "steps": self.steps,
            "frames": self.frames,
            "imu_samples": self.imu_samples,
            "elapsed_s": round(self.elapsed_s, 3),
            "video_s": round(self.video_s, 3),
            "video_s_per_s": round(self.speed, 2),
        }


# -- decoding -----------------------------------------------------------------


def _fit(frame: np.ndarray, size: tuple[int, int], fit: str) -> np.ndarray:
    h, w = frame.shape[:2]
    tw, th = size
    if fit == "crop" and w * th != h * tw:
        if w * th > h * tw:  # source is wider: crop the sides
            cw = max(1, round(h * tw / th))
            x = (w - cw) // 2
            frame = frame[:, x : x + cw]
        else:
            ch = max(1, round(w * th / tw))
            y = (h - ch) // 2
            frame = frame[y : y + ch]
    if frame.shape[1] != tw or frame.shape[0] != th:
        frame = cv2.resize(frame, (tw, th), interpolation=cv2.INTER_AREA)
    return frame


def decode_video(path: Path, name: str, cfg: IngestConfig, bar: tqdm | None = None) -> VideoTrack:
    """Decode every frame once: motion signal, plus kept frames spooled as JPEG."""
    if not path.is_file():
        raise LogError(path, "no such video file")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise LogError(path, "cannot open as a video (unknown format or codec)")
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
    if not 0 < fps <= 1000:
        cap.release()
        raise LogError(path, f"no usable frame rate in the container (reported {fps})")
    size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
    meter = MotionMeter()
    first: np.ndarray | None = None
    spool = tempfile.TemporaryFile(prefix=f"legnav-ingest-{name}-")
    times: list[float] = []
    spans: list[tuple[int, int]] = []
    params = [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)]
    keep_gap = 1.0 / cfg.max_fps if cfg.max_fps else 0.0
    next_keep = -1e18
    prev_t = -1e18
    k = 0
    pos = 0
    try:
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                break
            t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if not np.isfinite(t) or t <= prev_t:  # no usable timestamps: fall back to the nominal rate
                t = prev_t + 1.0 / fps if k else 0.0
            prev_t = t
            if first is None:
                first = thumbnail(frame)
            meter.add(frame, t)
            if t >= next_keep - 1e-6:
                next_keep = (t if next_keep < -1e17 else next_keep) + keep_gap
                ok, buf = cv2.imencode(".jpg", _fit(frame, cfg.size, cfg.fit), params)
                if not ok:
                    raise LogError(path, f"cannot JPEG-encode frame {k}")
                data = buf.tobytes()
                spool.write(data)
                spans.append((pos, len(data)))
                times.append(t)
                pos += len(data)
            k += 1
            if bar is not None and k % 16 == 0:
                bar.update(16)
        if bar is not None:
            bar.update(k % 16)
    except BaseException:
        spool.close()
        raise
    finally:
        cap.release()
    if k < 2:
        spool.close()
        raise LogError(path, f"holds {k} decodable frame(s); need at least 2")
    signal = meter.signal()
    created, how = creation_time(path, signal.duration_s)
    telemetry, note = read_telemetry(path, float(times[-1])) if cfg.telemetry else (None, "not read (--no-telemetry)")
    assert first is not None
    return VideoTrack(path, name, fps, size, times, spans, spool, signal, created, how, first, telemetry, note)


def _frame_count(path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    try:
        return max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0))
    finally:
        cap.release()


# -- the whole ingest -----------------------------------------------------------


def ingest(cfg: IngestConfig) -> IngestResult:
    """Decode, align, write. Returns what was done (the log is complete on return)."""
    t0 = time.monotonic()
    total = sum(_frame_count(p) for p in cfg.videos)
    workers = cfg.workers or min(len(cfg.videos), os.cpu_count() or 1)
    tracks: list[VideoTrack] = []
    bar = progress_bar(total=total or None, unit="frame", desc="decode", file=sys.stderr, disable=not cfg.progress)
    lock = threading.Lock()

    def one(i: int) -> VideoTrack:
        tr = decode_video(Path(cfg.videos[i]), cfg.names[i], cfg, _LockedBar(bar, lock))
        return tr

    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(one, i) for i in range(len(cfg.videos))]
            errors = []
            for f in futures:
                try:
                    tracks.append(f.result())
                except BaseException as e:  # keep the first error, close every spool
                    errors.append(e)
            if errors:
                raise errors[0]
        bar.close()
        if not cfg.force:
            refuse_one_view(tracks)
        offsets = _offsets(cfg, tracks)
        if not cfg.force and cfg.offsets_s is None:
            refuse_other_sessions(tracks, offsets, cfg.align)
        starts = [est.offset_s + tr.times_s[0] for tr, est in zip(tracks, offsets)]
        ends = [est.offset_s + tr.times_s[-1] for tr, est in zip(tracks, offsets)]
        window = (max(starts), min(ends))
        if window[1] - window[0] < cfg.step_period_s:
            spans = ", ".join(f"{tr.name} {a:.2f}..{b:.2f} s" for tr, a, b in zip(tracks, starts, ends))
            raise UsageError(
                f"--offsets: after alignment the videos share {max(0.0, window[1] - window[0]):.2f} s "
                f"(less than one step): {spans}"
            )
        rotations = _rotations(tracks, offsets, cfg.align)
        for tr, est, rot in zip(tracks, offsets, rotations):
            _report(tr, est, cfg, rot)
        ref_created = tracks[0].creation_time_s
        base_ns = int(round(ref_created * 1e9)) if ref_created and ref_created > 0 else 0
        steps, frames, imu = _write(cfg, tracks, offsets, rotations, window, base_ns)
    finally:
        bar.close()
        for tr in tracks:
            tr.spool.close()
    return IngestResult(
        path=cfg.output,
        offsets=offsets,
        tracks=[_track_json(tr, est, cfg.names, rot) for tr, est, rot in zip(tracks, offsets, rotations)],
        window_s=window,
        steps=steps,
        frames=frames,
        imu_samples=imu,
        elapsed_s=time.monotonic() - t0,
        video_s=sum(tr.duration_s for tr in tracks),
    )


class _LockedBar:
    """tqdm.update from several decode threads."""

    def __init__(self, bar: tqdm, lock: threading.Lock) -> None:
        self._bar, self._lock = bar, lock

    def update(self, n: int) -> None:
        if n:
            with self._lock:
                self._bar.update(n)


def _offsets(cfg: IngestConfig, tracks: Sequence[VideoTrack]) -> list[OffsetEstimate]:
    if cfg.offsets_s is not None:
        return [OffsetEstimate(float(o), "manual", 1.0) for o in cfg.offsets_s]
    return align(
        [tr.signal for tr in tracks],
        creation_times_s=[tr.creation_time_s for tr in tracks],
        gyros=[tr.gyro for tr in tracks],
        cfg=cfg.align,
    )


def refuse_one_view(tracks: Sequence[VideoTrack]) -> None:
    """UsageError when two files are one video: the same bytes, or the same first picture."""
    why = one_video_twice([tr.path for tr in tracks], [tr.first_thumb for tr in tracks])
    if why is not None:
        raise UsageError(f"ingest: {why}; each camera needs its own video (--force ingests them)")


def refuse_other_sessions(tracks: Sequence[VideoTrack], offsets: Sequence[OffsetEstimate], cfg: AlignConfig) -> None:
    """UsageError when the files cannot be one walk: their cameras' clocks put them further apart
    than their lengths allow and no gyro agrees on an overlap, or an offset is a guess that the
    clocks cannot back (no confident gyro or motion, and no camera clock)."""
    ref = tracks[0]
    for tr, est in zip(tracks[1:], offsets[1:]):
        confident_gyro = est.method == "gyro" and not is_weak(est, cfg)
        clocks = ref.creation_source == tr.creation_source == "mp4 creation_time"
        if clocks and not confident_gyro:
            gap = abs(float(tr.creation_time_s) - float(ref.creation_time_s))  # type: ignore[arg-type]
            room = ref.duration_s + tr.duration_s + 2.0  # whole seconds in the header
            if gap > room:
                raise UsageError(
                    f"ingest: {ref.path} and {tr.path} cannot be one session: their cameras' clocks put them "
                    f"{_span(gap)} apart (lengths {ref.duration_s:.1f} s and {tr.duration_s:.1f} s) and "
                    f"{'their gyros do not agree' if ref.gyro and tr.gyro else 'no gyro says otherwise'}"
                    f"{_models(ref, tr)}; "
                    "pass --offsets or --force"
                )
        if is_weak(est, cfg) and not (est.method == "creation_time" and clocks):
            clock = "the files' modification times" if est.method == "creation_time" else "no camera clock"
            raise UsageError(
                f"ingest: {tr.path}: no confident offset to {ref.path} (gyro or pictures: correlation "
                f"{est.confidence:.2f}, margin {est.margin:.2f}), and {clock} cannot place it within a frame; "
                "pass --offsets or --force"
            )


def _span(seconds: float) -> str:
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.0f} {unit}"
    return f"{seconds:.1f} s"


def _models(a: VideoTrack, b: VideoTrack) -> str:
    if a.telemetry and b.telemetry and a.telemetry.model != b.telemetry.model:
        return f" ({a.telemetry.model} and {b.telemetry.model})"
    return ""


def _rotations(
    tracks: Sequence[VideoTrack], offsets: Sequence[OffsetEstimate], cfg: AlignConfig
) -> list[np.ndarray | None]:
    """Each camera's rotation into the first camera's frame, from their aligned gyros (the rig's
    extrinsic rotations), or None without two gyros or without an offset to trust."""
    ref = tracks[0].gyro
    out: list[np.ndarray | None] = []
    for tr, est in zip(tracks, offsets):
        g = tr.gyro
        if ref is not None and g is not None and not is_weak(est, cfg):
            out.append(relative_rotation(ref, g, est.offset_s))
        else:
            out.append(None)
    return out


def _report(tr: VideoTrack, est: OffsetEstimate, cfg: IngestConfig, rotation: np.ndarray | None) -> None:
    t = tr.telemetry
    if t is None:
        log.warning("%s (%s): %s; pictures only", tr.path, tr.name, tr.telemetry_note)
    else:
        log.info(
            "%s (%s): %s%s, gyro %d samples at %.0f Hz, accelerometer %.0f Hz%s",
            tr.path,
            tr.name,
            t.model,
            f" (firmware {t.firmware})" if t.firmware else "",
            len(t.gyro_times_s),
            t.gyro_rate_hz,
            t.accel_rate_hz,
            f", GPS {len(t.gps.times_s)} fixes" if t.gps is not None else ", no GPS",
        )
    if rotation is not None and est.method != "reference":
        log.info(
            "%s (%s): rotated %.1f deg from the first camera (from the gyros)",
            tr.path,
            tr.name,
            rotation_angle_deg(rotation),
        )
    if est.method == "creation_time":
        log.warning(
            "%s (%s): motion signal weak (correlation %.2f, margin %.2f); offset %.3f s from creation times (%s)",
            tr.path,
            tr.name,
            est.confidence,
            est.margin,
            est.offset_s,
            tr.creation_source,
        )
    elif est.method in ("motion", "gyro") and is_weak(est, cfg.align):
        log.warning(
            "%s (%s): %s signal weak (correlation %.2f) and no creation time; offset %.3f s is a guess: "
            "check it or pass --offsets",
            tr.path,
            tr.name,
            est.method,
            est.confidence,
            est.offset_s,
        )
    else:
        via = f" via {', '.join(cfg.names[i] for i in est.via)}" if est.via else ""
        log.info(
            "%s (%s): offset %+.3f s (%s%s, confidence %.2f, margin %.2f)",
            tr.path,
            tr.name,
            est.offset_s,
            est.method,
            via,
            est.confidence,
            est.margin,
        )


def _track_json(
    tr: VideoTrack, est: OffsetEstimate, names: Sequence[str], rotation: np.ndarray | None = None
) -> dict[str, Any]:
    return {
        "name": tr.name,
        "file": str(tr.path),
        "fps": round(tr.fps, 4),
        "source_size": f"{tr.source_size[0]}x{tr.source_size[1]}",
        "duration_s": round(tr.duration_s, 4),
        "frames_kept": len(tr.times_s),
        "offset_s": round(est.offset_s, 4),
        "method": est.method,
        "confidence": round(est.confidence, 4),
        "margin": round(est.margin, 4),
        "motion_offset_s": None if est.motion_offset_s is None else round(est.motion_offset_s, 4),
        "via": [names[i] for i in est.via],
        "creation_time_s": tr.creation_time_s,
        "creation_source": tr.creation_source,
        "telemetry": None if tr.telemetry is None else tr.telemetry.summary(),
        "telemetry_note": tr.telemetry_note,
        "rotation_to_first": None
        if rotation is None
        else {
            "quaternion_xyzw": [round(q, 6) for q in quaternion_of(rotation)],
            "angle_deg": round(rotation_angle_deg(rotation), 3),
        },
    }


def _write(
    cfg: IngestConfig,
    tracks: Sequence[VideoTrack],
    offsets: Sequence[OffsetEstimate],
    rotations: Sequence[np.ndarray | None],
    window: tuple[float, float],
    base_ns: int,
) -> tuple[int, int, int]:
    """Frames, IMU samples and GPS fixes of the shared window and the steps, in time order, into the log.
    Returns (steps, frames, IMU samples)."""
    lo, hi = window
    rig = tuple(
        CameraSpec(tr.name, Role.HUMAN, *cfg.mounts.get(tr.name, (0.0, 0.0)), width=cfg.size[0], height=cfg.size[1])
        for tr in tracks
    )
    meta = LogMetadata(
        kind=LogKind.HUMAN,
        rig=rig,
        extra={
            "recorder": "legnav ingest",
            "alignment": json.dumps(  # (each camera's telemetry has its own record below)
                [
                    {k: v for k, v in _track_json(tr, est, cfg.names, rot).items() if not k.startswith("telemetry")}
                    for tr, est, rot in zip(tracks, offsets, rotations)
                ]
            ),
            "step_period_s": str(cfg.step_period_s),
            "telemetry": json.dumps(
                {tr.name: tr.telemetry.summary() if tr.telemetry else {"none": tr.telemetry_note} for tr in tracks}
            ),
        },
    )

    def ns(t_common: float) -> int:
        # The reference file's start is base_ns (its creation time, when known).
        return base_ns + int(round(t_common * 1e9))

    def frames_of(i: int) -> Iterator[tuple[float, int, int]]:
        tr, off = tracks[i], offsets[i].offset_s
        slack = 0.5 / tr.fps
        for k, t in enumerate(tr.times_s):
            tc = t + off
            if lo - slack <= tc <= hi + slack:
                yield tc, i, k

    n = len(tracks)

    def imu_of(i: int) -> Iterator[tuple[float, int, int]]:
        t = tracks[i].telemetry
        if t is None:
            return
        off = offsets[i].offset_s
        for k in np.flatnonzero((t.gyro_times_s + off >= lo) & (t.gyro_times_s + off <= hi)):
            yield float(t.gyro_times_s[k] + off), n + i, int(k)

    def fixes_of(i: int) -> Iterator[tuple[float, int, int]]:
        t = tracks[i].telemetry
        if t is None or t.gps is None:
            return
        off = offsets[i].offset_s
        for k in np.flatnonzero((t.gps.times_s + off >= lo) & (t.gps.times_s + off <= hi)):
            yield float(t.gps.times_s[k] + off), 2 * n + i, int(k)

    accels = [None if tr.telemetry is None else tr.telemetry.accel_at(tr.telemetry.gyro_times_s) for tr in tracks]
    fixes = [None if tr.telemetry is None else tr.telemetry.gps for tr in tracks]
    n_steps = int(np.floor((hi - lo) / cfg.step_period_s + 1e-9)) + 1
    step_stream = ((lo + s * cfg.step_period_s, -1, s) for s in range(n_steps))
    merged = heapq.merge(
        step_stream,
        *(frames_of(i) for i in range(n)),
        *(imu_of(i) for i in range(n)),
        *(fixes_of(i) for i in range(n)),
    )
    n_frames_total = sum(1 for i in range(n) for _ in frames_of(i))
    frames = imu = 0
    with (
        LogWriter(cfg.output, meta, overwrite=cfg.overwrite) as writer,
        progress_bar(
            total=n_frames_total, unit="frame", desc="write", file=sys.stderr, disable=not cfg.progress
        ) as bar,
    ):
        for tc, i, k in merged:
            t_ns = ns(tc)
            if i < 0:
                writer.write(topics.STEP, messages.step(t_ns, k), log_time_ns=t_ns)
                continue
            if i >= 2 * n:
                cam, gps = tracks[i - 2 * n].name, fixes[i - 2 * n]
                assert gps is not None
                msg = messages.navsat_fix(t_ns, cam, gps.lat_deg[k], gps.lon_deg[k], gps.alt_m[k], int(gps.fix[k]))
                writer.write(topics.fix_topic(cam), msg, log_time_ns=t_ns)
                continue
            if i >= n:
                cam, tel, acc = tracks[i - n].name, tracks[i - n].telemetry, accels[i - n]
                assert tel is not None and acc is not None
                data = encode_imu(t_ns, cam, tel.gyro_rad_s[k], acc[k])
                writer.write_raw(topics.imu_topic(cam), data, log_time_ns=t_ns, typename=topics.IMU_TYPE)
                imu += 1
                continue
            tr = tracks[i]
            writer.write_image(tr.name, t_ns, tr.jpeg(k), log_time_ns=t_ns)
            frames += 1
            bar.update(1)
    return n_steps, frames, imu
