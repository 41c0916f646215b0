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
from .align import AlignConfig, MotionMeter, MotionSignal, OffsetEstimate, align, creation_time
from ..media import not_a_video, same_files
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
    return VideoTrack(path, name, fps, size, times, spans, spool, signal, created, how)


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
        offsets = _offsets(cfg, tracks)
        starts = [est.offset_s + tr.times_s[0] for tr, est in zip(tracks, offsets)]
        ends = [est.offset_s + tr.times_s[-1] for tr, est in zip(tracks, offsets)]
        window = (max(starts), min(ends))
        if window[1] - window[0] < cfg.step_period_s:
            spans = ", ".join(f"{tr.name} {a:.2f}..{b:.2f} s" for tr, a, b in zip(tracks, starts, ends))
            raise UsageError(
                f"--offsets: after alignment the videos share {max(0.0, window[1] - window[0]):.2f} s "
                f"(less than one step): {spans}"
            )
        for tr, est in zip(tracks, offsets):
            _report(tr, est, cfg)
        ref_created = tracks[0].creation_time_s
        base_ns = int(round(ref_created * 1e9)) if ref_created and ref_created > 0 else 0
        steps, frames = _write(cfg, tracks, offsets, window, base_ns)
    finally:
        bar.close()
        for tr in tracks:
            tr.spool.close()
    return IngestResult(
        path=cfg.output,
        offsets=offsets,
        tracks=[_track_json(tr, est, cfg.names) for tr, est in zip(tracks, offsets)],
        window_s=window,
        steps=steps,
        frames=frames,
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
        cfg=cfg.align,
    )


def _report(tr: VideoTrack, est: OffsetEstimate, cfg: IngestConfig) -> None:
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
    elif est.method == "motion" and (est.confidence < cfg.align.min_confidence or est.margin < cfg.align.min_margin):
        log.warning(
            "%s (%s): motion signal weak (correlation %.2f) and no creation time; offset %.3f s is a guess: "
            "check it or pass --offsets",
            tr.path,
            tr.name,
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


def _track_json(tr: VideoTrack, est: OffsetEstimate, names: Sequence[str]) -> dict[str, Any]:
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
    }


def _write(
    cfg: IngestConfig,
    tracks: Sequence[VideoTrack],
    offsets: Sequence[OffsetEstimate],
    window: tuple[float, float],
    base_ns: int,
) -> tuple[int, int]:
    """Frames of the shared window and the steps, in time order, into the log."""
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
            "alignment": json.dumps([_track_json(tr, est, cfg.names) for tr, est in zip(tracks, offsets)]),
            "step_period_s": str(cfg.step_period_s),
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

    n_steps = int(np.floor((hi - lo) / cfg.step_period_s + 1e-9)) + 1
    step_stream = ((lo + s * cfg.step_period_s, -1, s) for s in range(n_steps))
    merged = heapq.merge(step_stream, *(frames_of(i) for i in range(len(tracks))))
    n_frames_total = sum(1 for i in range(len(tracks)) for _ in frames_of(i))
    frames = 0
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
            tr = tracks[i]
            writer.write_image(tr.name, t_ns, tr.jpeg(k), log_time_ns=t_ns)
            frames += 1
            bar.update(1)
    return n_steps, frames
