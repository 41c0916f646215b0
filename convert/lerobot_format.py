"""LeRobotDataset v3.0: the layout both directions share, their result and `--labels`.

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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from ..schemas import Source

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


def parse_sources(text: str | None) -> tuple[Source, ...]:
    """`--labels`: `auto` (None: the log's own action, then GUI over IDM over FLOW) or
    SOURCE[,SOURCE...] in the order they are preferred."""
    if not text or text.strip().lower() == "auto":
        return ()
    try:
        return tuple(Source.parse(t) for t in text.split(",") if t.strip())
    except ValueError as e:
        raise UsageError(f"--labels {text}: {e}") from None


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


def decode_image(data: bytes, where: Path, what: str) -> np.ndarray:
    """The image in `data` (JPEG, PNG), BGR; a LogError naming `where` and `what` if it is none."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise LogError(where, f"{what}: a frame is not an image OpenCV decodes")
    return img


__all__: Sequence[str] = [
    "CODEBASE_VERSION",
    "INFO",
    "STATS",
    "TASKS",
    "EPISODES_DIR",
    "CHUNK_FILE",
    "DATA_PATH",
    "VIDEO_PATH",
    "EPISODES_PATH",
    "CHUNKS_SIZE",
    "DATA_FILE_MB",
    "VIDEO_FILE_MB",
    "IMAGE_PREFIX",
    "STATE",
    "ACTION",
    "SIDECAR",
    "SIDECAR_FORMAT",
    "TASK",
    "NO_ACTION",
    "DEFAULT_FEATURES",
    "LeRobotResult",
    "decode_image",
    "parse_sources",
]
