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

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from ..schemas import Action, LogMetadata, Source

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
#: The discrete move of each frame (`legnav.schemas.Action`), beside the float command in `action`.
ACTION_DISCRETE = "action.discrete"
#: The dimensions of `action`: forward velocity (m/s, + ahead) and yaw rate (rad/s, + to the left).
ACTION_NAMES = ("vx", "wz")
ACTION_UNITS = ("m/s", "rad/s")
SIDECAR = "legnav/sidecar"
SIDECAR_FORMAT = "legnav-lerobot/1"
TASK = "navigate to the goal"
#: The "no action" of the integer `action` of datasets written before `action` became a command
#: (still read on import; an export writes none).
NO_ACTION = -1
#: The move of each sim world (its layout's step_m and turn_deg), for the logs whose metadata
#: names the world but not the move (eval logs); a test holds it to sim's layouts.
WORLD_MOVES: dict[str, tuple[float, float]] = {"navworld": (0.2, 30.0), "officeworld": (0.2, 90.0)}
#: The move a foreign dataset's velocity commands are rounded by when nothing gives one (NavWorld's).
DEFAULT_MOVE = (0.2, 30.0)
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


@dataclass(frozen=True)
class MoveScale:
    """What one discrete move commands. The paper's moves are a walking controller holding a
    constant linear and angular velocity for one period (1 s): FORWARD / BACKWARD are
    (+-step_m / period_s, 0), LEFT / RIGHT (0, +-turn / period_s) (LEFT turns counter-clockwise,
    +yaw), STAY (0, 0). `origin` says where the numbers came from."""

    step_m: float
    turn_deg: float
    period_s: float = 1.0
    origin: str = ""

    def __post_init__(self) -> None:
        for name, v in (("step_m", self.step_m), ("turn_deg", self.turn_deg), ("period_s", self.period_s)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number (got {v!r})")

    def command(self, action: Action | None) -> tuple[float, float]:
        """(vx m/s, wz rad/s) of `action`; None (no move taken) is STAY."""
        v, w = self.step_m / self.period_s, math.radians(self.turn_deg) / self.period_s
        return {
            Action.FORWARD: (v, 0.0),
            Action.BACKWARD: (-v, 0.0),
            Action.LEFT: (0.0, w),
            Action.RIGHT: (0.0, -w),
        }.get(Action(action) if action is not None else Action.STAY, (0.0, 0.0))

    def nearest(self, vx: float, wz: float) -> Action:
        """The move whose command is nearest to (vx, wz), each axis in units of one move's
        (so 0.1 m/s with 0.2 m steps is as far as 15 deg/s with 30 deg turns); ties keep
        the earlier of STAY, FORWARD, BACKWARD, LEFT, RIGHT."""
        v, w = self.step_m / self.period_s, math.radians(self.turn_deg) / self.period_s
        x, z = vx / v, wz / w
        order = (Action.STAY, Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)
        unit = {a: (c[0] / v, c[1] / w) for a in order for c in [self.command(a)]}
        return min(order, key=lambda a: (x - unit[a][0]) ** 2 + (z - unit[a][1]) ** 2)

    def to_json(self) -> dict[str, Any]:
        return {
            "step_m": self.step_m,
            "turn_deg": self.turn_deg,
            "period_s": self.period_s,
            "origin": self.origin,
            "commands": {a.name.lower(): list(self.command(a)) for a in Action},
        }

    @classmethod
    def from_json(cls, raw: Any) -> MoveScale:
        """The scale `to_json` wrote; ValueError when `raw` is not one."""
        if not isinstance(raw, dict):
            raise ValueError("not an object")
        try:
            step, turn = float(raw["step_m"]), float(raw["turn_deg"])
            return cls(step, turn, float(raw.get("period_s", 1.0)), str(raw.get("origin", "")))
        except (KeyError, TypeError) as e:
            raise ValueError(f"no {e}") from None


def _number(text: Any) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def log_move_scale(
    log: Path, meta: LogMetadata | None, step_m: float | None = None, turn_deg: float | None = None
) -> MoveScale:
    """The move of the log's steps: `step_m` / `turn_deg` where given (--step-m, --turn-deg),
    else its metadata's `step_m` / `turn_deg` (sim logs), else those of the robot it was
    recorded from (`robot_info`, link logs), else its world's (`WORLD_MOVES`); the period is
    the robot's `action_period_s`, else the paper's 1 s. A LogError naming the log when none
    says what a move is (a human walk: give --step-m and --turn-deg)."""
    extra = dict(meta.extra) if meta else {}
    try:
        robot = json.loads(extra.get("robot_info") or "{}")
    except ValueError:
        robot = {}
    robot = robot if isinstance(robot, dict) else {}
    world = meta.world if meta else ""
    known = WORLD_MOVES.get(world)
    found: dict[str, tuple[float, str]] = {}
    for key, given, k in (("step_m", step_m, 0), ("turn_deg", turn_deg, 1)):
        for value, origin in (
            (given, f"--{key.replace('_', '-')}"),
            (_number(extra.get(key)), "metadata"),
            (_number(robot.get(key)), "robot_info"),
            (known[k] if known else None, f"world {world}"),
        ):
            if value is not None:
                found[key] = (float(value), origin)
                break
    missing = [k for k in ("step_m", "turn_deg") if k not in found]
    if missing:
        raise LogError(
            log,
            f"no {' or '.join(missing)} in its metadata and its world {world or '(none)'!r} is not one of "
            f"{', '.join(WORLD_MOVES)}: an action is the velocity of one move, so give "
            + " and ".join(f"--{k.replace('_', '-')}" for k in missing),
        )
    period = _number(robot.get("action_period_s")) or _number(extra.get("action_period_s")) or 1.0
    origins = sorted({o for _, o in found.values()})
    return MoveScale(found["step_m"][0], found["turn_deg"][0], period, ", ".join(origins))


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
    warnings: list[str] = field(default_factory=list)
    """What LeRobot cannot train or load in the export, one line each (also logged)."""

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
    "ACTION_DISCRETE",
    "ACTION_NAMES",
    "ACTION_UNITS",
    "SIDECAR",
    "SIDECAR_FORMAT",
    "TASK",
    "NO_ACTION",
    "WORLD_MOVES",
    "DEFAULT_MOVE",
    "MoveScale",
    "log_move_scale",
    "DEFAULT_FEATURES",
    "LeRobotResult",
    "decode_image",
    "parse_sources",
]
