"""LeRobotDataset v3.0, both ways.

A v3.0 dataset (lerobot's `CODEBASE_VERSION = "v3.0"`) is a folder of:

* `meta/info.json`: `codebase_version`, `fps`, `features` (per key `dtype`, `shape`,
  `names`, and for a video its `info`), `total_episodes`, `total_frames`,
  `total_tasks`, `chunks_size`, the file size limits, `splits`, and the path
  templates `data_path` (`data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet`)
  and `video_path` (`videos/{video_key}/chunk-…/file-….mp4`, null without videos);
* `meta/stats.json`: per feature `min`, `max`, `mean`, `std`, `count` (images per
  channel, in [0, 1], shaped (3, 1, 1));
* `meta/tasks.parquet`: one row per task, the task text as the (pandas) index and
  `task_index`;
* `meta/episodes/chunk-…/file-….parquet`: one row per episode: `episode_index`,
  `tasks`, `length`, `data/chunk_index`, `data/file_index`, `dataset_from_index`,
  `dataset_to_index`, per video key `videos/<key>/chunk_index`, `…/file_index`,
  `…/from_timestamp`, `…/to_timestamp` (where in the shared MP4 the episode lies);
* `data/chunk-…/file-….parquet`: one row per frame: `index` (over the dataset),
  `episode_index`, `frame_index`, `timestamp` (frame_index / fps), `task_index` and
  the features (`image` features as a struct of encoded `bytes` and `path`);
* `videos/<key>/chunk-…/file-….mp4`: the frames of many episodes, one after another.

Log -> LeRobot: one episode per log episode, every camera a video feature
`observation.images.<camera>` (MPEG-4 Part 2 through OpenCV's FFmpeg, the one video
encoder legnav's dependencies carry; the frames are decoded and re-encoded, so they
are lossy) or, with `images=True`, an `image` feature holding the logged JPEG bytes
unchanged. `observation.state` is the `/pose` (x, y, yaw; NaN at a step without one),
`action` the step's action as the integer of `legnav.schemas.Action` (-1: none),
from the log's own action and then its labels, or the sources `labels` names. Each
episode row also carries `legnav/sidecar`, JSON with what a log needs back: step
indices, stamps, every source's actions, the `/episode` messages and the metadata.
Everything streams: a log is read, written and dropped before the next one.

LeRobot -> log: one log per episode, `/step` per frame (at the original stamps when
the sidecar has them, else at the dataset's fps), every camera's frames as
CompressedImage (decoded video re-encoded as JPEG; image bytes as they are),
`/pose` from a 3-component `observation.state` named like x, y, yaw, and the
actions: the sidecar's (own on `/action`, labels into the sidecar), else an integer
`action` of shape (1,) as the actions of `labels` (default teleop).
"""

from __future__ import annotations

import fnmatch
import json
import math
import re
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from ..outputs import check_output, replacing_folder
from ..schemas import Action, CameraSpec, LogKind, LogMetadata, Role, Source, messages, topics
from ..schemas.messages import NS_PER_S
from .bag_import import TopicMap
from .dataset_io import (
    JPEG_MAGIC,
    PNG_MAGIC,
    T0_NS,
    Labels,
    StepActions,
    actions_by_source,
    parse_actions_by_source,
    progress_bar,
    read_export_log,
    write_episode_log,
    write_label_sidecar,
    write_step_actions,
)
from ..schemas.log.logset import expand_logs
from ..schemas.log.steps import StepView

CODEBASE_VERSION = "v3.0"
INFO = "meta/info.json"
STATS = "meta/stats.json"
TASKS = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = EPISODES_DIR + "/" + CHUNK_FILE + ".parquet"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
IMAGE_PREFIX = "observation.images."
STATE = "observation.state"
ACTION = "action"
SIDECAR = "legnav/sidecar"
SIDECAR_FORMAT = "legnav-lerobot/1"
TASK = "navigate to the goal"
NO_ACTION = -1
#: lerobot's own per-frame columns (`DEFAULT_FEATURES`).
DEFAULT_FEATURES: dict[str, dict[str, Any]] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
_POSE_NAMES = (("x",), ("y",), ("yaw", "theta", "heading", "psi"))
_LABEL_SOURCES = ", ".join(s.name.lower() for s in Source)


def parse_sources(text: str | None) -> tuple[Source, ...]:
    """`--labels`: `auto` (None: the log's own action, then GUI over IDM over FLOW) or
    SOURCE[,SOURCE...] in the order they are preferred."""
    if not text or text.strip().lower() == "auto":
        return ()
    try:
        return tuple(Source.parse(t) for t in text.split(",") if t.strip())
    except ValueError as e:
        raise UsageError(f"--labels {text}: {e}") from None


@dataclass(frozen=True)
class LeRobotExportOptions:
    labels: tuple[Source, ...] = ()
    """Sources of `action`, first present wins; (): the log's own action, then its labels."""
    fps: int | None = None
    """Frame rate of the dataset; None: the first log's step rate, rounded."""
    images: bool = False
    """Frames as `image` features (the JPEG bytes unchanged) instead of MP4 video."""
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if self.fps is not None and self.fps <= 0:
            raise UsageError(f"--fps must be a positive whole number (got {self.fps})")


@dataclass(frozen=True)
class LeRobotImportOptions:
    maps: tuple[TopicMap, ...] = ()
    """`KEY=camera:NAME[:ROLE]`, `KEY=skip` or `KEY=pose`; KEY is a glob on feature keys."""
    labels: tuple[Source, ...] = ()
    """Source of the actions of a dataset without legnav's sidecar; (): teleop."""
    kind: LogKind | None = None
    overwrite: bool = False
    progress: bool = True


@dataclass
class LeRobotResult:
    output: Path
    direction: str
    episodes: int = 0
    frames: int = 0
    cameras: list[str] = field(default_factory=list)
    fps: float = 0.0
    dropped_steps: int = 0
    """Steps left out because a camera had no frame at them (export)."""
    notes: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        text = (
            f"{self.direction}: wrote {self.episodes} episodes, {self.frames} frames "
            f"({', '.join(self.cameras) or 'no camera'}, {self.fps:g} fps) to {self.output}"
        )
        if self.dropped_steps:
            text += f"; {self.dropped_steps} steps without a frame of every camera left out"
        if self.notes:
            text += "; " + "; ".join(self.notes)
        if self.skipped:
            text += "; skipped " + "; ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
        return text


# -- shared -------------------------------------------------------------------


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


def _decode(data: bytes, where: Path, what: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise LogError(where, f"{what}: a frame is not an image OpenCV decodes")
    return img


# -- log -> LeRobot -------------------------------------------------------------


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
        self.stats = {k: _Stats() for k in (STATE, ACTION, *DEFAULT_FEATURES)}
        self.rates: list[float] = []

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
        out[ACTION] = {"dtype": "int64", "shape": [1], "names": ["action"]}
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
            (ACTION, pa.int64()),
            ("timestamp", pa.float32()),
            ("frame_index", pa.int64()),
            ("episode_index", pa.int64()),
            ("index", pa.int64()),
            ("task_index", pa.int64()),
        ]
        return pa.schema(cols)

    # episodes ------------------------------------------------------------
    def add_episode(self, log: Path, steps: list[StepView], sidecar: dict[str, Any]) -> None:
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
                img = _decode(data, log, f"camera {c.name}")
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
        chosen = [s.action(order) for s in steps]
        action = np.array([int(r.action) if r else NO_ACTION for r in chosen], dtype=np.int64)
        frame_index = np.arange(n, dtype=np.int64)
        index = frame_index + self.frames
        timestamp = (frame_index / self.fps).astype(np.float32)
        columns.update(
            {
                STATE: list(state),
                ACTION: action,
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
            (ACTION, action.astype(np.float64)),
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
                    "values": {a.name.lower(): int(a) for a in Action},
                    "none": NO_ACTION,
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
    stamps = [s.stamp_ns for s in steps]
    period = float(statistics.median(np.diff(stamps) / NS_PER_S)) if len(stamps) > 1 else None
    if period:
        writer.rates.append(1 / period)
    if writer.first_log is None:
        sizes = {}
        for cam in cameras:
            first = next(s.frames[cam].data for s in steps if cam in s.frames)
            img = _decode(first, log, f"camera {cam}")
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
        writer.add_episode(log, kept, _sidecar(log, kept, src.episodes.get(ep, []), src.record))


def _sidecar(
    log: Path, kept: Sequence[StepView], episodes: list[dict[str, Any]], record: dict[str, str]
) -> dict[str, Any]:
    return {
        "format": SIDECAR_FORMAT,
        "log": log.name,
        "step": [s.index for s in kept],
        "stamp_ns": [s.stamp_ns for s in kept],
        "pose": [s.pose is not None for s in kept],
        "actions_by_source": actions_by_source(kept),
        "episodes": episodes,
        "metadata": record,
    }


# -- LeRobot -> log -------------------------------------------------------------


@dataclass
class _Dataset:
    root: Path
    info: dict[str, Any]
    fps: float
    features: dict[str, dict[str, Any]]
    cameras: dict[str, str]
    """Feature key -> camera name, for the cameras kept."""
    roles: dict[str, Role | None]
    pose_key: str | None
    tasks: list[str]


def read_info(src: Path) -> dict[str, Any]:
    """`meta/info.json`, checked: a v3.0 dataset with fps, features and data_path."""
    if not src.exists():
        raise LogError(src, "no such file or directory")
    if not src.is_dir():
        raise LogError(src, "not a LeRobot dataset (a LeRobot dataset is a folder holding meta/info.json)")
    path = src / INFO
    if not path.is_file():
        raise LogError(src, f"not a LeRobot dataset: no {INFO} in it")
    try:
        info = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise LogError(path, f"not readable JSON: {e}") from None
    if not isinstance(info, dict):
        raise LogError(path, "expected a JSON object")
    version = info.get("codebase_version")
    if version != CODEBASE_VERSION:
        raise LogError(
            path,
            f"codebase_version is {version!r}; legnav reads LeRobotDataset {CODEBASE_VERSION} "
            "(lerobot's convert_dataset_v21_to_v30 converts older ones)",
        )
    fps = info.get("fps")
    if not isinstance(fps, (int, float)) or isinstance(fps, bool) or not math.isfinite(fps) or fps <= 0:
        raise LogError(path, f"'fps' must be a positive number (got {fps!r})")
    features = info.get("features")
    if not isinstance(features, dict) or not all(
        isinstance(v, dict) and "dtype" in v and "shape" in v for v in features.values()
    ):
        raise LogError(path, "'features' must map each key to an object with 'dtype' and 'shape'")
    if not isinstance(info.get("data_path"), str):
        raise LogError(path, "no 'data_path' template")
    if any(v["dtype"] == "video" for v in features.values()) and not isinstance(info.get("video_path"), str):
        raise LogError(path, "video features but no 'video_path' template")
    return info


def _is_pose(ft: dict[str, Any]) -> bool:
    names = ft.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if list(ft.get("shape") or []) != [3] or not isinstance(names, list) or len(names) != 3:
        return False
    return all(str(n).strip().lower() in ok for n, ok in zip(names, _POSE_NAMES))


def _camera_name(key: str) -> str:
    name = key[len(IMAGE_PREFIX) :] if key.startswith(IMAGE_PREFIX) else key
    name = re.sub(r"[^A-Za-z0-9_]", "_", name) or "camera"
    return name if not name[0].isdigit() else f"camera_{name}"


def open_dataset(src: Path, options: LeRobotImportOptions, result: LeRobotResult) -> _Dataset:
    import pyarrow.parquet as pq

    info = read_info(src)
    features = info["features"]
    visual = [k for k, v in features.items() if v["dtype"] in ("video", "image")]
    cameras: dict[str, str] = {}
    roles: dict[str, Role | None] = {}
    pose_key = STATE if STATE in features and _is_pose(features[STATE]) else None
    m: TopicMap | None
    for m in options.maps:
        hits = [k for k in features if fnmatch.fnmatchcase(k, m.topic)]
        if not hits:
            raise UsageError(f"--map {m.topic}: matches no feature of {src} ({', '.join(features)})")
        if m.target == "pose":
            if len(hits) != 1 or list(features[hits[0]].get("shape") or []) != [3]:
                raise UsageError(f"--map {m.topic}=pose: needs one feature of shape [3] (x, y, yaw), got {hits}")
            pose_key = hits[0]
        elif m.target == "camera" and any(k not in visual for k in hits):
            raise UsageError(f"--map {m.topic}: {[k for k in hits if k not in visual]} are not image or video features")
    for key in visual:
        m = next((x for x in options.maps if x.target != "pose" and fnmatch.fnmatchcase(key, x.topic)), None)
        if m is not None and m.target == "skip":
            result.skipped[key] = "--map skip"
            continue
        cameras[key] = m.camera if m is not None else _camera_name(key)
        roles[key] = m.role if m is not None else None
    if len(set(cameras.values())) != len(cameras):
        raise UsageError(
            f"{src}: two features map to one camera name ({sorted(cameras.values())}); name them with --map"
        )
    if not cameras:
        raise LogError(src / INFO, "no image or video feature to make cameras of")
    if pose_key is None:
        result.notes.append(
            f"no /pose ({STATE} is not 3 components named x, y, yaw)" if STATE in features else f"no /pose (no {STATE})"
        )
    tasks: list[str] = []
    tasks_path = src / TASKS
    if tasks_path.is_file():
        try:
            table = pq.read_table(tasks_path)
            meta = json.loads((table.schema.metadata or {}).get(b"pandas", b"{}"))
            col = next((c for c in (meta.get("index_columns") or []) if isinstance(c, str)), None)
            col = col if col in table.column_names else "task" if "task" in table.column_names else None
            if col and "task_index" in table.column_names:
                pairs = sorted(zip(table["task_index"].to_pylist(), table[col].to_pylist()))
                tasks = [str(t) for _, t in pairs]
        except (OSError, ValueError) as e:
            raise LogError(tasks_path, f"not a readable parquet file: {e}") from None
    return _Dataset(src, info, float(info["fps"]), features, cameras, roles, pose_key, tasks)


def read_episodes(ds: _Dataset) -> Iterable[dict[str, Any]]:
    """The episode rows of `meta/episodes/`, file by file, checked for what a log needs."""
    import pyarrow.parquet as pq

    files = sorted((ds.root / EPISODES_DIR).glob("*/*.parquet"))
    if not files:
        raise LogError(
            ds.root / EPISODES_DIR, "missing: no episodes parquet file (meta/episodes/chunk-*/file-*.parquet)"
        )
    need = ["episode_index", "length", "data/chunk_index", "data/file_index"]
    for key, ft in ds.features.items():
        if ft["dtype"] == "video" and key in ds.cameras:
            need += [f"videos/{key}/{c}" for c in ("chunk_index", "file_index", "from_timestamp", "to_timestamp")]
    for path in files:
        try:
            pf = pq.ParquetFile(path)
        except (OSError, ValueError) as e:
            raise LogError(path, f"not a readable parquet file: {e}") from None
        names = pf.schema_arrow.names
        missing = [c for c in need if c not in names]
        if missing:
            raise LogError(path, f"not an episodes table of this dataset: no column {', '.join(missing)}")
        cols = [c for c in names if not c.startswith("stats/")]
        for batch in pf.iter_batches(batch_size=64, columns=cols):
            yield from batch.to_pylist()


class _VideoIn:
    """The frames of one MP4 in order, with their timestamps (OpenCV's FFmpeg)."""

    def __init__(self, path: Path) -> None:
        import cv2

        if not path.is_file():
            raise LogError(path, "missing video file")
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise LogError(path, "not a video OpenCV's FFmpeg opens")
        self.pending: tuple[float, np.ndarray] | None = None
        self.last_t = -math.inf

    def _read(self) -> tuple[float, np.ndarray] | None:
        import cv2

        if self.pending is not None:
            item, self.pending = self.pending, None
            return item
        ok, frame = self.cap.read()
        if not ok:
            return None
        return self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0, frame

    def between(self, t0: float, t1: float, tol: float) -> list[np.ndarray]:
        """Frames with a timestamp in [t0 - tol, t1 - tol)."""
        if t0 - tol < self.last_t:
            self.close()
            self.__init__(self.path)  # type: ignore[misc]
        out = []
        while True:
            item = self._read()
            if item is None:
                break
            t, frame = item
            if t < t0 - tol:
                continue
            if t >= t1 - tol:
                self.pending = item
                break
            out.append(frame)
        self.last_t = t0
        return out

    def close(self) -> None:
        self.cap.release()


def lerobot_to_logs(
    src: str | Path, out: str | Path, options: LeRobotImportOptions = LeRobotImportOptions()
) -> LeRobotResult:
    """Every episode of the LeRobotDataset v3.0 `src` as a log `episode_<k>.mcap` under `out`."""
    src = Path(src)
    result = LeRobotResult(output=Path(out), direction="LeRobot dataset v3.0 -> legnav logs")
    ds = open_dataset(src, options, result)
    out = check_output(out, [src], force=options.overwrite, folder=True)
    result.output, result.fps = out, ds.fps
    result.cameras = list(ds.cameras.values())
    videos: dict[Path, _VideoIn] = {}
    total = int(ds.info.get("total_episodes") or 0)
    with replacing_folder(out, "*.mcap") as staging:
        try:
            with progress_bar(total, "import", options.progress) as bar:
                for row in read_episodes(ds):
                    n = _import_episode(ds, row, staging, videos, options, result)
                    result.episodes += 1
                    result.frames += n
                    bar.update(1)
        finally:
            for v in videos.values():
                v.close()
        if not result.episodes:
            raise LogError(src / EPISODES_DIR, "holds no episode")
    return result


def _field(row: dict[str, Any], key: str, where: Path, kind: type = int) -> Any:
    """An episodes-table cell as `kind`; an empty one (lerobot can leave video fields unset
    until its batch encoding runs) is a one-line error naming the table."""
    value = row.get(key)
    if value is None:
        raise LogError(
            where,
            f"episode {row.get('episode_index')}: {key} is empty (was the dataset finalised, its videos encoded?)",
        )
    try:
        return kind(value)
    except (TypeError, ValueError):
        raise LogError(where, f"episode {row.get('episode_index')}: {key} is {value!r}, not a number") from None


def _episode_table(ds: _Dataset, row: dict[str, Any]) -> tuple[Path, Any]:
    import pyarrow.parquet as pq

    where = ds.root / EPISODES_DIR
    ep = _field(row, "episode_index", where)
    path = ds.root / ds.info["data_path"].format(
        chunk_index=_field(row, "data/chunk_index", where), file_index=_field(row, "data/file_index", where)
    )
    if not path.is_file():
        raise LogError(path, f"missing data file (episode {ep})")
    try:
        table = pq.read_table(path, filters=[("episode_index", "=", ep)])
    except (OSError, ValueError) as e:
        raise LogError(path, f"not a readable parquet file of this dataset: {e}") from None
    need = (
        ["frame_index", "timestamp"]
        + ([ds.pose_key] if ds.pose_key else [])
        + [k for k in ds.cameras if ds.features[k]["dtype"] == "image"]
    )
    missing = [c for c in need if c not in table.column_names]
    if missing:
        raise LogError(path, f"no column {', '.join(missing)} (info.json lists it)")
    if table.num_rows != _field(row, "length", where):
        raise LogError(path, f"episode {ep} has {table.num_rows} rows, the episodes table says {row['length']}")
    return path, table.sort_by("frame_index")


def _column(table: Any, key: str, width: int, path: Path) -> np.ndarray:
    """A numeric feature column as an (N, width) float64 array, its shape checked."""
    try:
        values = table[key].to_pylist()
        arr = np.array([v if isinstance(v, list) else [v] for v in values], dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros((0, 0))
    if arr.ndim != 2 or arr.shape != (table.num_rows, width):
        raise LogError(path, f"column {key}: expected {width} numbers per row, got shape {arr.shape}")
    return arr


def _import_episode(
    ds: _Dataset,
    row: dict[str, Any],
    staging: Path,
    videos: dict[Path, _VideoIn],
    options: LeRobotImportOptions,
    result: LeRobotResult,
) -> int:
    import cv2

    ep = int(row["episode_index"])
    data_path, table = _episode_table(ds, row)
    n = table.num_rows
    side = _read_sidecar(row, data_path, n)
    frames: dict[str, list[bytes]] = {}
    tol = 0.5 / ds.fps
    for key, cam in ds.cameras.items():
        ft = ds.features[key]
        if ft["dtype"] == "image":
            cells = table[key].to_pylist()
            got = []
            for cell in cells:
                data = cell.get("bytes") if isinstance(cell, dict) else None
                if not data:
                    raise LogError(data_path, f"column {key}: an image without embedded bytes")
                if not (data.startswith(JPEG_MAGIC) or data.startswith(PNG_MAGIC)):
                    ok, buf = cv2.imencode(".jpg", _decode(data, data_path, key), [cv2.IMWRITE_JPEG_QUALITY, 95])
                    data = buf.tobytes()
                got.append(bytes(data))
            frames[cam] = got
            continue
        where = ds.root / EPISODES_DIR
        vpath = ds.root / ds.info["video_path"].format(
            video_key=key,
            chunk_index=_field(row, f"videos/{key}/chunk_index", where),
            file_index=_field(row, f"videos/{key}/file_index", where),
        )
        if vpath not in videos:
            videos[vpath] = _VideoIn(vpath)
        t0 = _field(row, f"videos/{key}/from_timestamp", where, float)
        t1 = _field(row, f"videos/{key}/to_timestamp", where, float)
        decoded = videos[vpath].between(t0, t1, tol)
        if len(decoded) != n:
            raise LogError(
                vpath,
                f"episode {ep}: {len(decoded)} frames between {t0:g} s and {t1:g} s, "
                f"the data has {n} (or OpenCV's FFmpeg cannot decode this codec)",
            )
        frames[cam] = [cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes() for f in decoded]
    poses = _column(table, ds.pose_key, 3, data_path) if ds.pose_key else None
    actions = _actions(ds, table, side, data_path, options, result)
    _write_log(ds, row, staging / f"episode_{ep:06d}.mcap", n, frames, poses, actions, side, options)
    return n


def _read_sidecar(row: dict[str, Any], path: Path, n: int) -> dict[str, Any] | None:
    text = row.get(SIDECAR)
    if not text:
        return None
    try:
        side = json.loads(text)
    except ValueError as e:
        raise LogError(path, f"episode {row['episode_index']}: {SIDECAR} is not JSON: {e}") from None
    if not isinstance(side, dict) or side.get("format") != SIDECAR_FORMAT:
        return None
    for key in ("step", "stamp_ns"):
        if len(side.get(key) or []) != n:
            raise LogError(
                path,
                f"episode {row['episode_index']}: {SIDECAR} '{key}' has {len(side.get(key) or [])} "
                f"entries for {n} frames",
            )
    return side


def _actions(
    ds: _Dataset,
    table: Any,
    side: dict[str, Any] | None,
    path: Path,
    options: LeRobotImportOptions,
    result: LeRobotResult,
) -> dict[Source, StepActions]:
    n = table.num_rows
    out: dict[Source, StepActions] = {}
    if side is not None:
        return parse_actions_by_source(side.get("actions_by_source") or {}, n, path, f"{SIDECAR}: ")
    ft = ds.features.get(ACTION)
    if ft is None or ACTION not in table.column_names:
        return out
    if not str(ft["dtype"]).startswith("int") or list(ft.get("shape") or []) != [1]:
        note = (
            f"{ACTION} ({ft['dtype']} {list(ft.get('shape') or [])}) is not a discrete navigation action; not carried"
        )
        if note not in result.notes:
            result.notes.append(note)
        return out
    values = _column(table, ACTION, 1, path)[:, 0]
    source = options.labels[0] if options.labels else Source.TELEOP
    valid = {int(a) for a in Action}
    from_column: StepActions = []
    for v in values:
        if int(v) == NO_ACTION:
            from_column.append(None)
        elif int(v) in valid:
            from_column.append((Action(int(v)), 1.0, False))
        else:
            raise LogError(path, f"column {ACTION}: {int(v)} is no action (0..{max(valid)}, {NO_ACTION}: none)")
    out[source] = from_column
    return out


def _write_log(
    ds: _Dataset,
    row: dict[str, Any],
    path: Path,
    n: int,
    frames: dict[str, list[bytes]],
    poses: np.ndarray | None,
    actions: dict[Source, StepActions],
    side: dict[str, Any] | None,
    options: LeRobotImportOptions,
) -> None:
    from ..schemas.log.writer import LogWriter

    ep = int(row["episode_index"])
    meta = _import_metadata(ds, row, frames, side, options)
    period_ns = round(NS_PER_S / ds.fps)
    stamps = [int(t) for t in (side or {}).get("stamp_ns") or [T0_NS + i * period_ns for i in range(n)]]
    indices = [int(i) for i in (side or {}).get("step") or range(n)]
    has_pose = list((side or {}).get("pose") or [True] * n)
    episodes = list((side or {}).get("episodes") or [])
    if side is None:
        start = tuple(poses[0]) if poses is not None else (0.0, 0.0, 0.0)
        goal = tuple(poses[-1]) if poses is not None else (0.0, 0.0, 0.0)
        episodes = [
            {
                "log_time_ns": stamps[0],
                "stamp_ns": stamps[0],
                "index": ep,
                "start": list(start),
                "goal": list(goal),
                "outcome": "RUNNING",
            }
        ]
    labels: Labels = {}
    with LogWriter(path, meta) as log:
        pending = sorted(episodes, key=lambda e: e["log_time_ns"])
        for i, (t, idx) in enumerate(zip(stamps, indices)):
            while pending and pending[0]["log_time_ns"] <= t:
                write_episode_log(log, pending.pop(0))
            if i == 0:
                for spec in meta.rig:
                    if spec.width and spec.height and spec.fov_deg:
                        log.write(
                            topics.camera_info_topic(spec.name),
                            messages.camera_info(t, spec.name, spec.width, spec.height, spec.fov_deg),
                            log_time_ns=t,
                        )
            log.write(topics.STEP, messages.step(t, idx), log_time_ns=t)
            for cam, seq in frames.items():
                data = seq[i]
                log.write_image(
                    cam, t, data, frame_id=cam, fmt="png" if data.startswith(PNG_MAGIC) else "jpeg", log_time_ns=t
                )
            if poses is not None and has_pose[i] and np.isfinite(poses[i]).all():
                x, y, yaw = (float(v) for v in poses[i][:3])
                log.write(topics.POSE, messages.pose_stamped(t, x, y, yaw), log_time_ns=t)
            write_step_actions(log, t, idx, i, actions, labels)
        for e in pending:
            write_episode_log(log, e)
    write_label_sidecar(path, labels)


def _import_metadata(
    ds: _Dataset,
    row: dict[str, Any],
    frames: dict[str, list[bytes]],
    side: dict[str, Any] | None,
    options: LeRobotImportOptions,
) -> LogMetadata:
    recorded: LogMetadata | None = None
    if side and side.get("metadata"):
        try:
            recorded = LogMetadata.from_record({str(k): str(v) for k, v in dict(side["metadata"]).items()})
        except (ValueError, TypeError) as e:
            raise LogError(ds.root / EPISODES_DIR, f"episode {row['episode_index']}: its log metadata: {e}") from None
    kind = LogKind(options.kind) if options.kind else recorded.kind if recorded else LogKind.ROBOT
    rig = []
    for key, cam in ds.cameras.items():
        spec = recorded.camera(cam) if recorded else None
        role = ds.roles.get(key) or (spec.role if spec else Role.HUMAN if kind == LogKind.HUMAN else Role.ROBOT)
        if spec is not None and spec.role == role:
            rig.append(spec)
            continue
        shape = list(ds.features[key].get("shape") or [0, 0, 3])
        h, w = (int(shape[0]), int(shape[1])) if len(shape) == 3 and shape[-1] in (1, 3, 4) else (0, 0)
        rig.append(
            CameraSpec(
                cam,
                role,
                **(
                    {"width": w, "height": h}
                    if spec is None
                    else {
                        "height_m": spec.height_m,
                        "pitch_deg": spec.pitch_deg,
                        "width": spec.width,
                        "height": spec.height,
                        "fov_deg": spec.fov_deg,
                    }
                ),
            )
        )
    extra = dict(recorded.extra) if recorded else {}
    extra["converted_from"] = f"{ds.root} episode {row['episode_index']}"
    extra.setdefault("step_period_s", f"{1 / ds.fps:g}")
    tasks = [str(t) for t in row.get("tasks") or []]
    if tasks and tasks != [TASK]:
        extra.setdefault("task", "; ".join(tasks))
    return LogMetadata(
        kind=kind,
        rig=tuple(rig),
        world=recorded.world if recorded else "",
        seed=recorded.seed if recorded else None,
        extra=extra,
    )


__all__: Sequence[str] = [
    "LeRobotExportOptions",
    "LeRobotImportOptions",
    "LeRobotResult",
    "lerobot_to_logs",
    "logs_to_lerobot",
    "open_dataset",
    "parse_sources",
    "read_episodes",
    "read_info",
]
