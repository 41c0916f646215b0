"""legnav logs -> LeRobotDataset v3.0 (the layout: `lerobot_format`).

Log -> LeRobot: one episode per log episode, every camera a video feature
`observation.images.<camera>` (MPEG-4 Part 2 through OpenCV's FFmpeg, the one video
encoder legnav's dependencies carry; the frames are decoded and re-encoded, so they
are lossy) or, with `images=True`, an `image` feature holding the logged JPEG bytes
unchanged. `observation.state` is the `/pose` (x, y, yaw; NaN at a step without one).
The step's move (the log's own action and then its labels, or the sources `labels`
names) is written twice: `action`, float32 (vx m/s, wz rad/s), the velocity command of
the move (`MoveScale`: a walking controller holding it for 1 s), the vector LeRobot's
policies regress; and `action.discrete`, the integer of `legnav.schemas.Action`, so
nothing is lost on the way back. A step without a move (the last of an episode) is
STAY, (0, 0): the robot stands. A log that recorded the command itself (`/cmd_vel`, as
`--from lerobot` keeps a foreign dataset's) gives that command where its own action is
the one taken. Each episode row also carries `legnav/sidecar`, JSON
with what a log needs back: step indices, stamps, every source's actions, the move's
scale, the `/episode` messages and the metadata. What LeRobot's trainer cannot use
(NaN states, unlabelled steps, camera sets a policy refuses) is one warning line each.
Everything streams: a log is read, written and dropped before the next one.
"""

from __future__ import annotations

import json
import logging
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from ..outputs import check_output, replacing_folder
from ..schemas import OWN_SOURCES, Action, CameraSpec, LogMetadata, Role, Source, messages, topics
from ..schemas.messages import NS_PER_S
from ..log.reader import LogReader
from ..log.logset import expand_logs
from ..log.steps import StepView
from .dataset_io import actions_by_source, progress_bar, read_export_log
from .lerobot_format import (
    CODEBASE_VERSION,
    INFO,
    STATS,
    TASKS,
    DATA_PATH,
    VIDEO_PATH,
    EPISODES_PATH,
    CHUNKS_SIZE,
    DATA_FILE_MB,
    VIDEO_FILE_MB,
    IMAGE_PREFIX,
    STATE,
    ACTION,
    ACTION_DISCRETE,
    ACTION_NAMES,
    ACTION_UNITS,
    SIDECAR,
    SIDECAR_FORMAT,
    TASK,
    DEFAULT_FEATURES,
    LeRobotResult,
    MoveScale,
    decode_image,
    log_move_scale,
)

_log = logging.getLogger(__name__)
#: The crop LeRobot 0.4.4's VQ-BeT takes from each image by default (it refuses smaller frames).
VQBET_CROP = (84, 84)


@dataclass(frozen=True)
class LeRobotExportOptions:
    labels: tuple[Source, ...] = ()
    """Sources of `action`, first present wins; (): the log's own action, then its labels."""
    fps: int | None = None
    """Frame rate of the dataset; None: the first log's step rate, rounded."""
    images: bool = False
    """Frames as `image` features (the JPEG bytes unchanged) instead of MP4 video."""
    cameras: tuple[str, ...] = ()
    """The cameras to export, in this order; (): every camera of the first log (the policies
    that take one image, VQ-BeT, need one)."""
    step_m: float | None = None
    """Metres of one FORWARD move, for `action`'s vx; None: each log's (`log_move_scale`)."""
    turn_deg: float | None = None
    """Degrees of one LEFT / RIGHT move, for `action`'s wz; None: each log's."""
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if self.fps is not None and self.fps <= 0:
            raise UsageError(f"--fps must be a positive whole number (got {self.fps})")
        if len(set(self.cameras)) != len(self.cameras):
            raise UsageError(f"--cameras {','.join(self.cameras)}: a camera named twice")
        for flag, v in (("--step-m", self.step_m), ("--turn-deg", self.turn_deg)):
            if v is not None and not (math.isfinite(v) and v > 0):
                raise UsageError(f"{flag} must be a positive number (got {v})")


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    """lerobot's `update_chunk_file_indices`."""
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


class _Stats:
    """Running min / max / mean / std / count of one feature (per component; an
    image per channel, RGB, scaled to [0, 1])."""

    def __init__(self) -> None:
        self.n = 0
        self.sum: np.ndarray | None = None
        self.sq: np.ndarray | None = None
        self.min: np.ndarray | None = None
        self.max: np.ndarray | None = None

    def add(self, rows: np.ndarray) -> None:
        rows = np.asarray(rows, dtype=np.float64).reshape(len(rows), -1)
        ok = ~np.isnan(rows)
        if not ok.any():
            return
        filled = np.where(ok, rows, 0.0)
        s, q = filled.sum(0), (filled * filled).sum(0)
        lo = np.where(ok, rows, np.inf).min(0)
        hi = np.where(ok, rows, -np.inf).max(0)
        if self.sum is None or self.sq is None or self.min is None or self.max is None:
            self.sum, self.sq, self.min, self.max = s, q, lo, hi
        else:
            self.sum, self.sq = self.sum + s, self.sq + q
            self.min, self.max = np.minimum(self.min, lo), np.maximum(self.max, hi)
        self.n += int(ok.all(1).sum())

    def add_pixels(self, count: int, s: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        if self.sum is None or self.sq is None or self.min is None or self.max is None:
            self.sum, self.sq, self.min, self.max = s, q, lo, hi
        else:
            self.sum, self.sq = self.sum + s, self.sq + q
            self.min, self.max = np.minimum(self.min, lo), np.maximum(self.max, hi)
        self.n += count

    def to_json(self, count: int, shape: tuple[int, ...] | None = None) -> dict[str, Any]:
        if self.sum is None or self.min is None or self.max is None or self.sq is None:
            return {}
        denom = max(count, 1)
        mean = self.sum / denom
        std = np.sqrt(np.maximum(self.sq / denom - mean * mean, 0.0))
        out = {"min": self.min, "max": self.max, "mean": mean, "std": std}
        res = {k: (np.asarray(v).reshape(shape) if shape else v).tolist() for k, v in out.items()}
        res["count"] = [int(self.n)]
        return res


class _VideoOut:
    """One MP4 of a video key, frames appended as they come (OpenCV's FFmpeg, MPEG-4 Part 2)."""

    def __init__(self, path: Path, fps: int, width: int, height: int) -> None:
        import cv2

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        # ~6 bits a pixel (near the codec's finest quantiser) and a key frame every 2 frames,
        # as lerobot's own encoder (g=2) for quick random access while training
        bitrate = max(100_000, 6 * width * height * fps)
        self.writer = cv2.VideoWriter(
            str(path),
            cv2.VideoWriter.fourcc(*"mp4v"),
            float(fps),
            (width, height),
            [cv2.VIDEOWRITER_PROP_BITRATE, bitrate, cv2.VIDEOWRITER_PROP_GOP_SIZE, 2],
        )
        if not self.writer.isOpened():
            raise LogError(path, "OpenCV cannot write MPEG-4 video (its FFmpeg has no mpeg4 encoder)")
        self.frames = 0

    def write(self, bgr: np.ndarray) -> None:
        self.writer.write(bgr)
        self.frames += 1

    def close(self) -> None:
        self.writer.release()


@dataclass
class _Camera:
    name: str
    key: str
    width: int
    height: int
    stats: _Stats = field(default_factory=_Stats)
    video: _VideoOut | None = None
    chunk: int = 0
    file: int = 0
    frames_in_file: int = 0


class _Writer:
    """The dataset being written into `root`, one episode at a time."""

    def __init__(self, root: Path, options: LeRobotExportOptions, result: LeRobotResult) -> None:
        self.root, self.options, self.result = root, options, result
        self.fps: int | None = options.fps
        self.cameras: list[_Camera] = []
        self.rig: dict[str, CameraSpec] = {}
        self.first_log: Path | None = None
        self.data_writer: Any = None
        self.data_chunk = self.data_file = 0
        self.data_bytes = 0
        self.episode_rows: list[dict[str, Any]] = []
        self.episodes_writer: Any = None
        self.episodes_file_index = 0
        self.frames = 0
        self.episodes = 0
        self.stats = {k: _Stats() for k in (STATE, ACTION, ACTION_DISCRETE, *DEFAULT_FEATURES)}
        self.rates: list[float] = []
        self.scales: list[MoveScale] = []
        """Each distinct move scale of the logs, in the order first met."""
        self.nan_states = 0
        self.unlabelled = 0
        """Frames before the last of their episode without a move (written as STAY)."""
        self.recorded_commands = 0
        """Frames whose `action` is the log's recorded /cmd_vel, not the move's command."""

    # schema --------------------------------------------------------------
    def start(
        self,
        log: Path,
        cameras: list[str],
        sizes: dict[str, tuple[int, int]],
        period_s: float | None,
        meta: LogMetadata | None,
    ) -> None:
        self.first_log = log
        if self.fps is None:
            self.fps = max(1, round(1 / period_s)) if period_s else 1
        for cam in cameras:
            w, h = sizes[cam]
            self.cameras.append(_Camera(cam, IMAGE_PREFIX + cam, w, h))
            spec = meta.camera(cam) if meta else None
            self.rig[cam] = spec if spec else CameraSpec(cam, Role.ROBOT, width=w, height=h)
        self.result.cameras = list(cameras)
        self.result.fps = float(self.fps)

    def features(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for c in self.cameras:
            ft: dict[str, Any] = {
                "dtype": "image" if self.options.images else "video",
                "shape": [c.height, c.width, 3],
                "names": ["height", "width", "channels"],
            }
            if not self.options.images:
                ft["info"] = {
                    "video.height": c.height,
                    "video.width": c.width,
                    "video.codec": "mpeg4",
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                }
            out[c.key] = ft
        out[STATE] = {"dtype": "float32", "shape": [3], "names": ["x", "y", "yaw"]}
        out[ACTION] = {"dtype": "float32", "shape": [len(ACTION_NAMES)], "names": list(ACTION_NAMES)}
        out[ACTION_DISCRETE] = {"dtype": "int64", "shape": [1], "names": ["move"]}
        out.update({k: dict(v) for k, v in DEFAULT_FEATURES.items()})
        return out

    def _schema(self) -> Any:
        import pyarrow as pa

        cols = [
            (c.key, pa.struct([("bytes", pa.binary()), ("path", pa.string())]))
            for c in self.cameras
            if self.options.images
        ]
        cols += [
            (STATE, pa.list_(pa.float32(), 3)),
            (ACTION, pa.list_(pa.float32(), len(ACTION_NAMES))),
            (ACTION_DISCRETE, pa.int64()),
            ("timestamp", pa.float32()),
            ("frame_index", pa.int64()),
            ("episode_index", pa.int64()),
            ("index", pa.int64()),
            ("task_index", pa.int64()),
        ]
        return pa.schema(cols)

    # episodes ------------------------------------------------------------
    def add_episode(
        self,
        log: Path,
        steps: list[StepView],
        sidecar: dict[str, Any],
        scale: MoveScale,
        commands: dict[int, tuple[float, float]],
    ) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        assert self.fps
        n = len(steps)
        ep = self.episodes
        row: dict[str, Any] = {"episode_index": ep, "tasks": [TASK], "length": n}
        # videos (each camera's file rolls over at an episode boundary, as lerobot's writer does)
        columns: dict[str, Any] = {}
        for c in self.cameras:
            frames = [s.frames[c.name].data for s in steps]
            sums = np.zeros(3)
            sq = np.zeros(3)
            lo = np.full(3, np.inf)
            hi = np.full(3, -np.inf)
            if not self.options.images and c.video is not None and c.video.path.stat().st_size >= VIDEO_FILE_MB * 2**20:
                c.video.close()
                c.video = None
                c.chunk, c.file = _next_file(c.chunk, c.file)
                c.frames_in_file = 0
            if not self.options.images and c.video is None:
                c.video = _VideoOut(
                    self.root / VIDEO_PATH.format(video_key=c.key, chunk_index=c.chunk, file_index=c.file),
                    self.fps,
                    c.width,
                    c.height,
                )
            for data in frames:
                img = decode_image(data, log, f"camera {c.name}")
                if img.shape[:2] != (c.height, c.width):
                    raise LogError(
                        log,
                        f"camera {c.name}: a frame of {img.shape[1]}x{img.shape[0]} in a dataset of "
                        f"{c.width}x{c.height} (the size of {self.first_log}); convert them separately",
                    )
                px = img.reshape(-1, 3)[:, ::-1].astype(np.float64) / 255.0  # BGR -> RGB
                sums += px.sum(0)
                sq += (px * px).sum(0)
                lo, hi = np.minimum(lo, px.min(0)), np.maximum(hi, px.max(0))
                if c.video is not None:
                    c.video.write(img)
            c.stats.add_pixels(n, sums / (c.width * c.height), sq / (c.width * c.height), lo, hi)
            if self.options.images:
                columns[c.key] = [{"bytes": d, "path": None} for d in frames]
            else:
                t0 = c.frames_in_file / self.fps
                c.frames_in_file += n
                row.update(
                    {
                        f"videos/{c.key}/chunk_index": c.chunk,
                        f"videos/{c.key}/file_index": c.file,
                        f"videos/{c.key}/from_timestamp": t0,
                        f"videos/{c.key}/to_timestamp": c.frames_in_file / self.fps,
                    }
                )
        state = np.array([s.pose if s.pose is not None else (math.nan,) * 3 for s in steps], dtype=np.float32)
        order = self.options.labels or None
        records = [s.action(order) for s in steps]
        chosen = [r.action if r else None for r in records]
        self.unlabelled += sum(a is None for a in chosen[:-1])
        self.nan_states += int(np.isnan(state).any(1).sum())
        if scale not in self.scales:
            self.scales.append(scale)
        discrete = np.array([int(a if a is not None else Action.STAY) for a in chosen], dtype=np.int64)
        # the recorded command where the move taken is the log's own (a label is another guess at it)
        raw = [
            commands.get(s.stamp_ns) if r is not None and r.source in OWN_SOURCES else None
            for s, r in zip(steps, records)
        ]
        self.recorded_commands += sum(c is not None for c in raw)
        action = np.array(
            [c if c is not None else scale.command(a) for c, a in zip(raw, chosen)], dtype=np.float32
        ).reshape(n, len(ACTION_NAMES))
        frame_index = np.arange(n, dtype=np.int64)
        index = frame_index + self.frames
        timestamp = (frame_index / self.fps).astype(np.float32)
        columns.update(
            {
                STATE: list(state),
                ACTION: list(action),
                ACTION_DISCRETE: discrete,
                "timestamp": timestamp,
                "frame_index": frame_index,
                "episode_index": np.full(n, ep, dtype=np.int64),
                "index": index,
                "task_index": np.zeros(n, dtype=np.int64),
            }
        )
        table = pa.Table.from_pydict({k: columns[k] for k in self._schema().names}, schema=self._schema())
        if self.data_writer is not None and self.data_bytes + table.nbytes >= DATA_FILE_MB * 2**20:
            self.data_writer.close()
            self.data_writer = None
            self.data_chunk, self.data_file = _next_file(self.data_chunk, self.data_file)
            self.data_bytes = 0
        if self.data_writer is None:
            path = self.root / DATA_PATH.format(chunk_index=self.data_chunk, file_index=self.data_file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.data_writer = pq.ParquetWriter(path, table.schema, compression="snappy")
        self.data_writer.write_table(table)
        self.data_bytes += table.nbytes
        for key, values in (
            (STATE, state),
            (ACTION, action),
            (ACTION_DISCRETE, discrete),
            ("timestamp", timestamp),
            ("frame_index", frame_index),
            ("episode_index", columns["episode_index"]),
            ("index", index),
            ("task_index", columns["task_index"]),
        ):
            self.stats[key].add(np.asarray(values))
        row.update(
            {
                "data/chunk_index": self.data_chunk,
                "data/file_index": self.data_file,
                "dataset_from_index": self.frames,
                "dataset_to_index": self.frames + n,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": self.episodes_file_index,
                SIDECAR: json.dumps(sidecar, separators=(",", ":")),
            }
        )
        self.episode_rows.append(row)
        if len(self.episode_rows) >= 100:
            self._flush_episodes()
        self.frames += n
        self.episodes += 1

    def _flush_episodes(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not self.episode_rows:
            return
        cols = list(self.episode_rows[0])
        table = pa.Table.from_pydict({k: [r[k] for r in self.episode_rows] for k in cols})
        if self.episodes_writer is None:
            path = self.root / EPISODES_PATH.format(chunk_index=0, file_index=self.episodes_file_index)
            path.parent.mkdir(parents=True, exist_ok=True)
            self.episodes_writer = pq.ParquetWriter(path, table.schema, compression="snappy")
        self.episodes_writer.write_table(table)
        self.episode_rows.clear()

    def close(self) -> None:
        """Close every open file (also on the way out after an error)."""
        for c in self.cameras:
            if c.video is not None:
                c.video.close()
                c.video = None
        if self.data_writer is not None:
            self.data_writer.close()
            self.data_writer = None
        if self.episodes_writer is not None:
            self.episodes_writer.close()
            self.episodes_writer = None

    def finish(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        self._flush_episodes()
        self.close()
        # tasks.parquet as pandas writes DataFrame({"task_index": [...]}, index=[task]) (lerobot reads it with pandas)
        pandas_meta = {
            "index_columns": ["__index_level_0__"],
            "column_indexes": [
                {
                    "name": None,
                    "field_name": None,
                    "pandas_type": "unicode",
                    "numpy_type": "object",
                    "metadata": {"encoding": "UTF-8"},
                }
            ],
            "columns": [
                {
                    "name": "task_index",
                    "field_name": "task_index",
                    "pandas_type": "int64",
                    "numpy_type": "int64",
                    "metadata": None,
                },
                {
                    "name": None,
                    "field_name": "__index_level_0__",
                    "pandas_type": "unicode",
                    "numpy_type": "object",
                    "metadata": None,
                },
            ],
            "creator": {"library": "pyarrow", "version": pa.__version__},
            "pandas_version": "2.2.3",
        }
        tasks = pa.table({"task_index": pa.array([0], pa.int64()), "__index_level_0__": pa.array([TASK])})
        tasks = tasks.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})
        pq.write_table(tasks, self.root / TASKS)
        stats: dict[str, Any] = {}
        for c in self.cameras:
            stats[c.key] = c.stats.to_json(c.stats.n, (3, 1, 1))
        for key, st in self.stats.items():
            stats[key] = st.to_json(st.n)
        (self.root / STATS).write_text(json.dumps(stats, indent=4))
        info = {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": None,
            "total_episodes": self.episodes,
            "total_frames": self.frames,
            "total_tasks": 1,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILE_MB,
            "video_files_size_in_mb": VIDEO_FILE_MB,
            "fps": self.fps,
            "splits": {"train": f"0:{self.episodes}"},
            "data_path": DATA_PATH,
            "video_path": None if self.options.images else VIDEO_PATH,
            "features": self.features(),
            "legnav": {
                "written_by": "legnav convert --to lerobot",
                "action": {
                    "names": list(ACTION_NAMES),
                    "units": list(ACTION_UNITS),
                    "meaning": "the velocity command of the step's move, held for period_s (STAY and no move: 0, 0)",
                    "moves": [sc.to_json() for sc in self.scales],
                    "discrete": ACTION_DISCRETE,
                    "values": {a.name.lower(): int(a) for a in Action},
                    "sources": [s.name for s in self.options.labels] or "auto",
                },
                "cameras": {c: self.rig[c].to_json() for c in self.result.cameras},
            },
        }
        (self.root / INFO).write_text(json.dumps(info, indent=4))


def logs_to_lerobot(
    inputs: Sequence[str | Path], out: str | Path, options: LeRobotExportOptions = LeRobotExportOptions()
) -> LeRobotResult:
    """Every episode of the logs in `inputs` as an episode of a LeRobotDataset v3.0 under `out`."""
    logs = expand_logs(inputs)
    out = check_output(out, inputs, force=options.overwrite, folder=True)
    result = LeRobotResult(output=out, direction="legnav logs -> LeRobot dataset v3.0")
    with replacing_folder(out, INFO) as staging:
        writer = _Writer(staging, options, result)
        try:
            (staging / "meta").mkdir()
            with progress_bar(len(logs), "export", options.progress) as bar:
                for log in logs:
                    _export_log(log, writer, result)
                    bar.update(1)
            if not writer.episodes:
                raise UsageError(
                    "no episode to write: "
                    + ("; ".join(f"{k}: {v}" for k, v in result.skipped.items()) or "the logs hold no steps")
                )
            writer.finish()
        finally:
            writer.close()
        result.episodes, result.frames = writer.episodes, writer.frames
        result.warnings += _training_warnings(writer)
        if writer.recorded_commands:
            result.notes.append(
                f"{ACTION} of {writer.recorded_commands} frames is the command the log recorded on {topics.CMD_VEL}"
            )
        for line in result.warnings:
            _log.warning("%s", line)
        if writer.rates and max(writer.rates) - min(writer.rates) > 0.01 * max(writer.rates):
            result.notes.append(
                f"the logs' step rates differ ({min(writer.rates):g}..{max(writer.rates):g} Hz); "
                f"timestamps are frame_index / {writer.fps}, the stamps are kept in {SIDECAR}"
            )
    return result


def _export_log(log: Path, writer: _Writer, result: LeRobotResult) -> None:
    src = read_export_log(log, result.skipped)
    if src is None:
        return
    meta, steps, cameras = src.meta, src.steps, src.cameras
    if writer.options.cameras:
        absent = [c for c in writer.options.cameras if c not in cameras]
        if absent:
            raise LogError(
                log,
                f"--cameras {','.join(writer.options.cameras)}: no camera {', '.join(absent)} in it "
                f"(its cameras: {', '.join(cameras)})",
            )
        cameras = list(writer.options.cameras)
    scale = log_move_scale(log, meta, writer.options.step_m, writer.options.turn_deg)
    commands = _recorded_commands(log)
    stamps = [s.stamp_ns for s in steps]
    period = float(statistics.median(np.diff(stamps) / NS_PER_S)) if len(stamps) > 1 else None
    if period:
        writer.rates.append(1 / period)
    if writer.first_log is None:
        sizes = {}
        for cam in cameras:
            first = next(s.frames[cam].data for s in steps if cam in s.frames)
            img = decode_image(first, log, f"camera {cam}")
            sizes[cam] = (img.shape[1], img.shape[0])
        writer.start(log, cameras, sizes, period, meta)
    elif set(cameras) != set(writer.result.cameras):
        raise LogError(
            log,
            f"cameras {', '.join(cameras)} differ from the dataset's {', '.join(writer.result.cameras)} "
            f"(those of {writer.first_log}); a LeRobot dataset has one set of cameras: convert them "
            "separately",
        )
    for ep, ep_steps in sorted(src.by_episode().items()):
        kept = [s for s in ep_steps if all(c in s.frames for c in writer.result.cameras)]
        result.dropped_steps += len(ep_steps) - len(kept)
        if not kept:
            result.skipped[f"{log} episode {ep}"] = "no step with a frame of every camera"
            continue
        sidecar = _sidecar(log, kept, src.episodes.get(ep, []), src.record, scale)
        if commands:
            sidecar["cmd_vel"] = [list(commands[s.stamp_ns]) if s.stamp_ns in commands else None for s in kept]
        writer.add_episode(log, kept, sidecar, scale, commands)


def _recorded_commands(log: Path) -> dict[int, tuple[float, float]]:
    """The log's /cmd_vel commands (vx, wz) by stamp: what a dataset recorded beside each move."""
    with LogReader(log) as reader:
        if topics.CMD_VEL not in reader.topics():
            return {}
        return {
            messages.stamp_ns(msg): (float(msg.twist.linear.x), float(msg.twist.angular.z))
            for _, msg in reader.decoded([topics.CMD_VEL])
        }


def _training_warnings(writer: _Writer) -> list[str]:
    """One line per way LeRobot's policies cannot train on what was written."""
    out = []
    if writer.nan_states:
        out.append(
            f"{STATE} is NaN at {writer.nan_states} of {writer.frames} frames (steps without a /pose): LeRobot's "
            "policies train on NaN there; export logs with a pose at every step"
        )
    if writer.unlabelled:
        chosen = ",".join(s.name.lower() for s in writer.options.labels)
        out.append(
            f"{writer.unlabelled} frames before the end of their episode have no action "
            f"({'of --labels ' + chosen if chosen else 'in the log or its labels'}): written as STAY (0, 0), "
            "which a policy learns as standing still; label them first (legnav label)"
        )
    sizes = {(c.width, c.height) for c in writer.cameras}
    if len(sizes) > 1:
        out.append(
            "cameras of different sizes ("
            + ", ".join(f"{c.name} {c.width}x{c.height}" for c in writer.cameras)
            + "): LeRobot's Diffusion policy needs one size; export one size with --cameras"
        )
    if len(writer.cameras) > 1:
        out.append(
            f"{len(writer.cameras)} cameras: ACT and Diffusion take them all, VQ-BeT takes one image "
            "(export for it with --cameras NAME)"
        )
    small = [c for c in writer.cameras if c.height < VQBET_CROP[0] or c.width < VQBET_CROP[1]]
    if len(writer.cameras) == 1 and small:
        c = small[0]
        out.append(
            f"frames of {c.width}x{c.height} are smaller than VQ-BeT's default crop of "
            f"{VQBET_CROP[1]}x{VQBET_CROP[0]}: train it with --policy.crop_shape=[H,W] within them"
        )
    if len(writer.scales) > 1:
        out.append(
            "the logs' moves differ ("
            + "; ".join(f"{sc.step_m:g} m, {sc.turn_deg:g} deg per {sc.period_s:g} s" for sc in writer.scales)
            + f"): {ACTION} holds each log's own velocities, so one velocity is not one move across episodes "
            f"({ACTION_DISCRETE} is)"
        )
    return out


def _sidecar(
    log: Path, kept: Sequence[StepView], episodes: list[dict[str, Any]], record: dict[str, str], scale: MoveScale
) -> dict[str, Any]:
    return {
        "format": SIDECAR_FORMAT,
        "log": log.name,
        "step": [s.index for s in kept],
        "stamp_ns": [s.stamp_ns for s in kept],
        "pose": [s.pose is not None for s in kept],
        "actions_by_source": actions_by_source(kept),
        "move": scale.to_json(),
        "episodes": episodes,
        "metadata": record,
    }


__all__: Sequence[str] = ["LeRobotExportOptions", "logs_to_lerobot"]
