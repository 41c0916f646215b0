"""LeRobotDataset v3.0 -> legnav logs (the layout: `lerobot_format`).

LeRobot -> log: one log per episode, `/step` per frame (at the original stamps when
the sidecar has them, else at the dataset's fps), every camera's frames as
CompressedImage (decoded video re-encoded as JPEG; image bytes as they are),
`/pose` from a 3-component `observation.state` named like x, y, yaw, and the
actions: the sidecar's (own on `/action`, labels into the sidecar), else
`action.discrete` (legnav's export), else a float velocity command `action` (vx, wz;
a dataset made elsewhere) rounded to the nearest move (`MoveScale.nearest`) with the
command itself kept on `/cmd_vel`, else an integer `action` of shape (1,), all as the
actions of `labels` (default teleop).
"""

from __future__ import annotations

import fnmatch
import json
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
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
    parse_actions_by_source,
    progress_bar,
    write_episode_log,
    write_label_sidecar,
    write_step_actions,
)
from .lerobot_format import (
    CODEBASE_VERSION,
    INFO,
    TASKS,
    EPISODES_DIR,
    IMAGE_PREFIX,
    STATE,
    ACTION,
    ACTION_DISCRETE,
    SIDECAR,
    SIDECAR_FORMAT,
    TASK,
    NO_ACTION,
    DEFAULT_MOVE,
    LeRobotResult,
    MoveScale,
    decode_image,
)

_POSE_NAMES = (("x",), ("y",), ("yaw", "theta", "heading", "psi"))
#: Names a velocity command's forward and yaw-rate components go by in datasets.
_VX_NAMES = ("vx", "v_x", "v", "linear_x", "linear.x", "lin_x", "linear_velocity", "forward", "x")
_WZ_NAMES = ("wz", "w_z", "w", "omega", "angular_z", "angular.z", "ang_z", "angular_velocity", "yaw_rate", "yaw")


@dataclass(frozen=True)
class LeRobotImportOptions:
    maps: tuple[TopicMap, ...] = ()
    """`KEY=camera:NAME[:ROLE]`, `KEY=skip` or `KEY=pose`; KEY is a glob on feature keys."""
    labels: tuple[Source, ...] = ()
    """Source of the actions of a dataset without legnav's sidecar; (): teleop."""
    step_m: float | None = None
    """Metres of one FORWARD move, to round a velocity `action` by; None: what the dataset's
    info.json says, else NavWorld's 0.2."""
    turn_deg: float | None = None
    """Degrees of one LEFT / RIGHT move, as `step_m`; None: the dataset's, else 30."""
    kind: LogKind | None = None
    overwrite: bool = False
    progress: bool = True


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
    scale: MoveScale | None = None
    """The move velocity commands are rounded by, once the first episode needed one."""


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
                    ok, buf = cv2.imencode(".jpg", decode_image(data, data_path, key), [cv2.IMWRITE_JPEG_QUALITY, 95])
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
    actions, commands = _actions(ds, table, side, data_path, options, result)
    _write_log(ds, row, staging / f"episode_{ep:06d}.mcap", n, frames, poses, actions, commands, side, options)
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


def _note(result: LeRobotResult, note: str) -> None:
    if note not in result.notes:
        result.notes.append(note)


def _velocity_dims(ft: dict[str, Any]) -> tuple[int, int] | None:
    """Where vx and wz lie in a float `action`: by its names, else (0, 1) for a [2] one."""
    shape = list(ft.get("shape") or [])
    if not str(ft.get("dtype")).startswith("float") or len(shape) != 1:
        return None
    names = ft.get("names")
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if isinstance(names, list) and len(names) == shape[0]:
        low = [str(x).strip().lower() for x in names]
        vx = next((low.index(a) for a in _VX_NAMES if a in low), None)
        wz = next((low.index(a) for a in _WZ_NAMES if a in low), None)
        if vx is not None and wz is not None and vx != wz:
            return vx, wz
    return (0, 1) if shape == [2] else None


def _recorded_scale(ds: _Dataset) -> MoveScale | None:
    """The one move legnav's export recorded in info.json (None: none, or several)."""
    legnav = ds.info.get("legnav")
    action = legnav.get("action") if isinstance(legnav, dict) else None
    moves = action.get("moves") if isinstance(action, dict) else None
    if isinstance(moves, list) and len(moves) == 1:
        try:
            return MoveScale.from_json(moves[0])
        except ValueError:
            return None
    return None


def _import_scale(ds: _Dataset, options: LeRobotImportOptions, result: LeRobotResult) -> MoveScale:
    """The move a velocity command is rounded by: --step-m / --turn-deg, else the one move
    legnav's export recorded in info.json, else NavWorld's (said in a note)."""
    recorded = _recorded_scale(ds)
    step = options.step_m or (recorded.step_m if recorded else None)
    turn = options.turn_deg or (recorded.turn_deg if recorded else None)
    given = [f for f, v in (("--step-m", options.step_m), ("--turn-deg", options.turn_deg)) if v]
    if step is None or turn is None:
        origin = "NavWorld's where not given: give --step-m / --turn-deg for another robot's"
    else:
        origin = " / ".join(given) if len(given) == 2 else " and ".join(given + ["the dataset's info.json"])
    return MoveScale(step or DEFAULT_MOVE[0], turn or DEFAULT_MOVE[1], recorded.period_s if recorded else 1.0, origin)


def _side_commands(side: dict[str, Any], n: int, path: Path) -> list[tuple[float, float] | None] | None:
    """The /cmd_vel commands the exported log had (the sidecar's `cmd_vel`), None where a step had none."""
    raw = side.get("cmd_vel")
    if raw is None:
        return None
    try:
        if not isinstance(raw, list) or len(raw) != n:
            raise ValueError(f"{n} entries expected")
        return [None if c is None else (float(c[0]), float(c[1])) for c in raw]
    except (TypeError, ValueError, IndexError) as e:
        raise LogError(path, f"{SIDECAR}: 'cmd_vel' is not a (vx, wz) or null per frame: {e}") from None


def _actions(
    ds: _Dataset,
    table: Any,
    side: dict[str, Any] | None,
    path: Path,
    options: LeRobotImportOptions,
    result: LeRobotResult,
) -> tuple[dict[Source, StepActions], Sequence[tuple[float, float] | None] | None]:
    """Each source's actions of the episode, and the raw (vx, wz) commands where the dataset's
    `action` is a velocity command rounded to moves (else None)."""
    n = table.num_rows
    out: dict[Source, StepActions] = {}
    if side is not None:
        own = parse_actions_by_source(side.get("actions_by_source") or {}, n, path, f"{SIDECAR}: ")
        return own, _side_commands(side, n, path)
    source = options.labels[0] if options.labels else Source.TELEOP
    valid = {int(a) for a in Action}
    ft = ds.features.get(ACTION_DISCRETE)
    if ft is not None and ACTION_DISCRETE in table.column_names:
        values = _column(table, ACTION_DISCRETE, 1, path)[:, 0]
        bad = [int(v) for v in values if int(v) not in valid]
        if bad:
            raise LogError(path, f"column {ACTION_DISCRETE}: {bad[0]} is no move (0..{max(valid)})")
        out[source] = [(Action(int(v)), 1.0, False) for v in values]
        ds.scale = ds.scale or _recorded_scale(ds)
        return out, None
    ft = ds.features.get(ACTION)
    if ft is None or ACTION not in table.column_names:
        return out, None
    dims = _velocity_dims(ft)
    if dims is not None:
        raw = _column(table, ACTION, int(ft["shape"][0]), path)[:, list(dims)]
        if not np.isfinite(raw).all():
            raise LogError(path, f"column {ACTION}: a velocity command that is not a finite number")
        scale = ds.scale = ds.scale or _import_scale(ds, options, result)
        out[source] = [(scale.nearest(float(vx), float(wz)), 1.0, False) for vx, wz in raw]
        _note(
            result,
            f"{ACTION} (vx, wz) rounded to the nearest moves of {scale.step_m:g} m / {scale.turn_deg:g} deg per "
            f"{scale.period_s:g} s ({scale.origin}), the commands kept on {topics.CMD_VEL}",
        )
        return out, [(float(vx), float(wz)) for vx, wz in raw]
    if not str(ft["dtype"]).startswith("int") or list(ft.get("shape") or []) != [1]:
        _note(
            result,
            f"{ACTION} ({ft['dtype']} {list(ft.get('shape') or [])}) is neither a discrete navigation action nor "
            "a velocity command (vx, wz); not carried",
        )
        return out, None
    values = _column(table, ACTION, 1, path)[:, 0]
    from_column: StepActions = []
    for v in values:
        if int(v) == NO_ACTION:
            from_column.append(None)
        elif int(v) in valid:
            from_column.append((Action(int(v)), 1.0, False))
        else:
            raise LogError(path, f"column {ACTION}: {int(v)} is no action (0..{max(valid)}, {NO_ACTION}: none)")
    out[source] = from_column
    return out, None


def _write_log(
    ds: _Dataset,
    row: dict[str, Any],
    path: Path,
    n: int,
    frames: dict[str, list[bytes]],
    poses: np.ndarray | None,
    actions: dict[Source, StepActions],
    commands: Sequence[tuple[float, float] | None] | None,
    side: dict[str, Any] | None,
    options: LeRobotImportOptions,
) -> None:
    from ..log.writer import LogWriter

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
            if commands is not None and (cmd := commands[i]) is not None:
                log.write(topics.CMD_VEL, messages.twist_stamped(t, cmd[0], cmd[1]), log_time_ns=t)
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
    if side is None and ds.scale is not None:  # what one move is, as sim logs record it
        extra.setdefault("step_m", f"{ds.scale.step_m:g}")
        extra.setdefault("turn_deg", f"{ds.scale.turn_deg:g}")
        extra.setdefault("action_period_s", f"{ds.scale.period_s:g}")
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


__all__: Sequence[str] = ["LeRobotImportOptions", "lerobot_to_logs", "open_dataset", "read_episodes", "read_info"]
