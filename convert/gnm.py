"""The GNM / ViNT / NoMaD trajectory format, both ways.

A GNM dataset is a folder of trajectory folders, each holding `0.jpg … N-1.jpg`
and `traj_data.pkl`, a pickled dict with `position` (N×2, metres) and `yaw` (N,
radians), one entry per frame; split files `train/traj_names.txt` and
`test/traj_names.txt` list the trajectory names. Beside them legnav writes
`data_config.yaml` (frame rate, metric step, where positions came from) and, per
trajectory, `actions.pkl`: the actions of every step and who gave them, and what
a log needs back (stamps, episode messages, metadata, the start pose).

Log -> GNM: one trajectory per episode and camera, named `<log stem>_<camera>`
(`<log stem>_ep<k>_<camera>` for a log of several episodes). The JPEG bytes are
copied unchanged, one frame per `/step`. Positions and yaw are in the episode's
start frame (the first frame at the origin, heading +x), from `/pose`, or, in a
log without poses (a human walk), dead-reckoned from the step's action (the
log's own, else its labels) with the metric step and turn angle.

GNM -> log: one log per trajectory, `/step` per frame at the dataset's rate, the
frames as CompressedImage on the camera `--map` names, `/pose` from position and
yaw, and the actions of `actions.pkl` (labels into the log's sidecar).

Pickles are read with `safe_pickle`, which runs no code a dataset names.
"""

from __future__ import annotations

import fnmatch
import hashlib
import math
import os
import pickle
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import LogError, UsageError
from ..outputs import check_output, replacing_folder
from ..schemas import Action, CameraSpec, LogKind, LogMetadata, Role, Source, messages, topics
from ..schemas.messages import NS_PER_S
from . import safe_pickle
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
from ..log.logset import expand_logs
from ..log.steps import StepView

TRAJ_DATA = "traj_data.pkl"
ACTIONS = "actions.pkl"
CONFIG = "data_config.yaml"
SPLITS = ("train", "test")
SPLIT_FILE = "traj_names.txt"
ACTIONS_FORMAT = "legnav-gnm-actions/1"
#: Defaults of the metric step and turn where a log's metadata names none (the sim's).
DEFAULT_STEP_M = 0.2
DEFAULT_TURN_DEG = 30.0


@dataclass(frozen=True)
class GnmExportOptions:
    test_fraction: float = 0.2
    """Share of episodes in the test split (by a hash of the episode's name)."""
    step_m: float | None = None
    """Metric step of a forward move; None: each log's `step_m` metadata, else 0.2."""
    turn_deg: float | None = None
    """Turn of a left/right action (dead reckoning); None: the log's `turn_deg`, else 30."""
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.test_fraction <= 1:
            raise UsageError(f"--test-fraction must be in 0..1 (got {self.test_fraction})")


@dataclass(frozen=True)
class GnmImportOptions:
    maps: tuple[TopicMap, ...] = ()
    """`PATTERN=camera:NAME[:ROLE]` or `PATTERN=skip`; PATTERN is a glob on trajectory names."""
    rate_hz: float | None = None
    """Frame rate; None: the dataset's `data_config.yaml`."""
    kind: LogKind | None = None
    """Kind of the logs; None: what legnav's export recorded, else `robot`."""
    overwrite: bool = False
    progress: bool = True


@dataclass
class GnmResult:
    output: Path
    direction: str
    trajectories: int = 0
    frames: int = 0
    position_from: dict[str, int] = field(default_factory=dict)
    """`pose` / `actions` -> trajectories whose positions came from it (export)."""
    reencoded: int = 0
    """Frames that were not JPEG in the log and were encoded as JPEG (export)."""
    skipped: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        text = f"{self.direction}: wrote {self.trajectories} trajectories, {self.frames} frames to {self.output}"
        if self.position_from:
            text += " (positions from " + ", ".join(f"{k}: {v}" for k, v in sorted(self.position_from.items())) + ")"
        if self.reencoded:
            text += f"; {self.reencoded} non-JPEG frames encoded as JPEG"
        if self.skipped:
            text += "; skipped " + "; ".join(f"{k}: {v}" for k, v in sorted(self.skipped.items()))
        return text


# -- shared -------------------------------------------------------------------


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def to_start_frame(world: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    """(N, 3) world poses (x, y, yaw) -> the frame of `origin` (x right ahead, y to the left)."""
    x0, y0, h0 = origin
    c, s = math.cos(h0), math.sin(h0)
    dx, dy = world[:, 0] - x0, world[:, 1] - y0
    yaw = np.arctan2(np.sin(world[:, 2] - h0), np.cos(world[:, 2] - h0))
    return np.stack([c * dx + s * dy, -s * dx + c * dy, yaw], axis=1)


def from_start_frame(local: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    """The inverse of `to_start_frame`."""
    x0, y0, h0 = origin
    c, s = math.cos(h0), math.sin(h0)
    yaw = np.arctan2(np.sin(local[:, 2] + h0), np.cos(local[:, 2] + h0))
    return np.stack([x0 + c * local[:, 0] - s * local[:, 1], y0 + s * local[:, 0] + c * local[:, 1], yaw], axis=1)


def split_of(episode_name: str, test_fraction: float) -> str:
    """`train` or `test`, from a hash of the name: the same on every run and machine."""
    h = int.from_bytes(hashlib.sha256(episode_name.encode()).digest()[:8], "big") / 2**64
    return "test" if h < test_fraction else "train"


# -- log -> GNM ---------------------------------------------------------------


def logs_to_gnm(
    inputs: Sequence[str | Path], out: str | Path, options: GnmExportOptions = GnmExportOptions()
) -> GnmResult:
    """Every episode and camera of the logs in `inputs` as a GNM trajectory under `out`."""
    logs = expand_logs(inputs)
    out = check_output(out, inputs, force=options.overwrite, folder=True)
    prefixes = _log_prefixes(logs)
    result = GnmResult(output=out, direction="legnav logs -> GNM dataset")
    splits: dict[str, list[str]] = {s: [] for s in SPLITS}
    periods: list[float] = []
    steps_m: set[float] = set()
    with replacing_folder(out, CONFIG) as staging:
        with progress_bar(len(logs), "export", options.progress) as bar:
            for log in logs:
                for traj in _log_trajectories(log, prefixes[log], options, result):
                    traj.write(staging / traj.name)
                    splits[split_of(traj.episode_name, options.test_fraction)].append(traj.name)
                    result.trajectories += 1
                    result.frames += len(traj.frames)
                    result.position_from[traj.position_source] = result.position_from.get(traj.position_source, 0) + 1
                    if traj.period_s:
                        periods.append(traj.period_s)
                    steps_m.add(traj.step_m)
                bar.update(1)
        if not result.trajectories:
            raise UsageError(
                "no trajectory to write: "
                + ("; ".join(f"{k}: {v}" for k, v in result.skipped.items()) or "the logs hold no steps")
            )
        for split, names in splits.items():
            (staging / split).mkdir()
            (staging / split / SPLIT_FILE).write_text("".join(n + "\n" for n in sorted(names)))
        _write_config(staging / CONFIG, out.name, periods, steps_m, result, options)
    return result


def _log_prefixes(logs: Sequence[Path]) -> dict[Path, str]:
    """Log -> the start of its trajectories' names: its stem, or, where two logs share
    a stem, each log's path from the folder the logs share, `/` as `_`."""
    out = {p: p.stem for p in logs}
    if len(set(out.values())) != len(out):
        resolved = [p.resolve() for p in logs]
        common = Path(os.path.commonpath([str(p.parent) for p in resolved]))
        out = {p: "_".join(r.relative_to(common).with_suffix("").parts) for p, r in zip(logs, resolved)}
    if len(set(out.values())) != len(out):
        raise UsageError("two logs give the same trajectory names; convert them separately")
    return out


@dataclass
class _Trajectory:
    """One GNM trajectory before it is written."""

    name: str
    episode_name: str
    position_source: str
    frames: list[bytes]
    local: np.ndarray
    """(N, 3): x, y, yaw in the start frame."""
    sidecar: dict[str, Any]
    step_m: float
    period_s: float | None

    def write(self, folder: Path) -> None:
        folder.mkdir()
        for i, jpeg in enumerate(self.frames):
            (folder / f"{i}.jpg").write_bytes(jpeg)
        traj_data = {
            "position": np.ascontiguousarray(self.local[:, :2], dtype=np.float64),
            "yaw": np.ascontiguousarray(self.local[:, 2], dtype=np.float64),
        }
        with open(folder / TRAJ_DATA, "wb") as f:
            pickle.dump(traj_data, f, protocol=4)
        with open(folder / ACTIONS, "wb") as f:
            pickle.dump(self.sidecar, f, protocol=4)


def _log_trajectories(log: Path, prefix: str, options: GnmExportOptions, result: GnmResult) -> Iterable[_Trajectory]:
    src = read_export_log(log, result.skipped)
    if src is None:
        return
    meta, record, episodes, cameras = src.meta, src.record, src.episodes, src.cameras
    extra = meta.extra if meta else {}
    step_m = options.step_m or _float(extra.get("step_m"), DEFAULT_STEP_M)
    turn_deg = options.turn_deg or _float(extra.get("turn_deg"), DEFAULT_TURN_DEG)
    by_episode = src.by_episode()
    for ep, ep_steps in sorted(by_episode.items()):
        episode_name = prefix if len(by_episode) == 1 else f"{prefix}_ep{ep:06d}"
        for cam in cameras:
            name = f"{episode_name}_{cam}"
            kept = [s for s in ep_steps if cam in s.frames]
            if not kept:
                result.skipped[name] = f"camera {cam} has no frame in episode {ep}"
                continue
            if all(s.pose is not None for s in kept):
                source = "pose"
                world = np.array([s.pose for s in kept], dtype=np.float64)
            elif any(s.action() is not None for s in ep_steps):
                source = "actions"
                reckoned = _dead_reckon(ep_steps, step_m, math.radians(turn_deg))
                world = np.array([reckoned[s.index] for s in kept], dtype=np.float64)
            else:
                result.skipped[name] = "no /pose and no actions to dead-reckon from"
                continue
            origin = [float(v) for v in world[0]]
            frames = []
            for s in kept:
                data = s.frames[cam].data
                if not data.startswith(JPEG_MAGIC):
                    data = _to_jpeg(data, log, cam)
                    result.reencoded += 1
                frames.append(data)
            stamps = [s.stamp_ns for s in ep_steps]
            period = float(statistics.median(np.diff(stamps) / NS_PER_S)) if len(stamps) > 1 else None
            spec = meta.camera(cam) if meta else None
            yield _Trajectory(
                name=name,
                episode_name=episode_name,
                position_source=source,
                frames=frames,
                local=to_start_frame(world, origin),
                step_m=step_m,
                period_s=period,
                sidecar=_sidecar(log, cam, spec, kept, source, origin, episodes.get(ep, []), record, step_m, turn_deg),
            )


def _float(text: str | None, default: float) -> float:
    try:
        v = float(text) if text else default
    except ValueError:
        return default
    return v if math.isfinite(v) and v > 0 else default


def _dead_reckon(steps: Sequence[StepView], step_m: float, turn_rad: float) -> dict[int, tuple[float, float, float]]:
    """Step index -> (x, y, yaw) from (0, 0, 0), each step's action moving to the next
    step (a blocked or missing action moves nothing)."""
    x = y = yaw = 0.0
    out = {}
    for s in steps:
        out[s.index] = (x, y, yaw)
        rec = s.action()
        if rec is None or rec.blocked:
            continue
        if rec.action in (Action.FORWARD, Action.BACKWARD):
            d = step_m if rec.action == Action.FORWARD else -step_m
            x, y = x + d * math.cos(yaw), y + d * math.sin(yaw)
        elif rec.action == Action.LEFT:
            yaw = _wrap(yaw + turn_rad)
        elif rec.action == Action.RIGHT:
            yaw = _wrap(yaw - turn_rad)
    return out


def _to_jpeg(data: bytes, log: Path, cam: str) -> bytes:
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    ok, buf = (False, None) if img is None else cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    if not ok or buf is None:
        raise LogError(log, f"camera {cam}: a frame is neither JPEG nor an image OpenCV decodes")
    return buf.tobytes()


def _sidecar(
    log: Path,
    cam: str,
    spec: CameraSpec | None,
    kept: Sequence[StepView],
    source: str,
    origin: list[float],
    episodes: list[dict[str, Any]],
    record: dict[str, str],
    step_m: float,
    turn_deg: float,
) -> dict[str, Any]:
    """`actions.pkl`: plain builtins only, so `safe_pickle` (and any reader) loads it."""
    chosen = [s.action() for s in kept]
    return {
        "format": ACTIONS_FORMAT,
        "log": log.name,
        "camera": cam,
        "role": spec.role.value if spec else "",
        "position_source": source,
        "origin": origin,
        "step_m": step_m,
        "turn_deg": turn_deg,
        "step": [s.index for s in kept],
        "stamp_ns": [s.stamp_ns for s in kept],
        "action": [r.action.name.lower() if r else None for r in chosen],
        "source": [r.source.name if r else None for r in chosen],
        "actions_by_source": actions_by_source(kept),
        "episodes": episodes,
        "metadata": record,
    }


def _write_config(
    path: Path, dataset: str, periods: list[float], steps_m: set[float], result: GnmResult, options: GnmExportOptions
) -> None:
    rate = 1 / statistics.median(periods) if periods else None
    step_m = sorted(steps_m)[len(steps_m) // 2] if steps_m else DEFAULT_STEP_M
    entry: dict[str, Any] = {
        "metric_waypoint_spacing": float(step_m),
        "frame_rate_hz": None if rate is None else round(float(rate), 9),
        "position_source": dict(sorted(result.position_from.items())),
        "test_fraction": options.test_fraction,
        "trajectories": result.trajectories,
        "frames": result.frames,
        "written_by": "legnav convert --to gnm",
    }
    if len(steps_m) > 1:
        entry["metric_waypoint_spacing_range"] = [min(steps_m), max(steps_m)]
    if periods and max(periods) - min(periods) > 1e-9:
        entry["frame_rate_hz_range"] = [round(1 / max(periods), 9), round(1 / min(periods), 9)]
    text = (
        "# GNM data config: positions in metres in each trajectory's start frame; frames\n"
        "# are the logs' JPEG bytes, one per step. position_source: pose = the logged /pose,\n"
        "# actions = dead-reckoned from the step actions (metric_waypoint_spacing per forward move).\n"
    )
    path.write_text(text + yaml.safe_dump({dataset: entry}, sort_keys=False))


# -- GNM -> log ---------------------------------------------------------------


@dataclass
class _GnmTrajectory:
    """One trajectory read and checked."""

    folder: Path
    local: np.ndarray
    frames: list[Path]
    sidecar: dict[str, Any] | None


def find_trajectories(src: Path) -> list[Path]:
    """The trajectory folders of a GNM dataset (those holding traj_data.pkl), by name."""
    if not src.exists():
        raise LogError(src, "no such file or directory")
    if not src.is_dir():
        raise LogError(src, "not a GNM dataset (a GNM dataset is a folder of trajectory folders)")
    trajs = sorted((p for p in src.iterdir() if p.is_dir() and (p / TRAJ_DATA).is_file()), key=lambda p: p.name)
    if not trajs:
        raise LogError(src, f"not a GNM dataset: no trajectory folder holding {TRAJ_DATA} in it")
    return trajs


def read_trajectory(folder: Path) -> _GnmTrajectory:
    """Check and read one trajectory: traj_data.pkl's shapes, every frame present."""
    pkl = folder / TRAJ_DATA
    data = safe_pickle.load(pkl)
    if not isinstance(data, dict) or not {"position", "yaw"} <= set(data):
        what = f"a dict with keys {sorted(map(str, data))}" if isinstance(data, dict) else f"a {type(data).__name__}"
        raise LogError(pkl, f"expected a dict with 'position' (N×2) and 'yaw' (N), got {what}")
    try:
        pos = np.asarray(data["position"], dtype=np.float64)
        yaw = np.asarray(data["yaw"], dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise LogError(pkl, f"'position' and 'yaw' must be numbers: {e}") from None
    if yaw.ndim == 2 and yaw.shape[1] == 1:
        yaw = yaw[:, 0]
    if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] == 0 or yaw.shape != (pos.shape[0],):
        raise LogError(
            pkl, f"expected 'position' N×2 and 'yaw' N with N >= 1, got position {pos.shape} and yaw {yaw.shape}"
        )
    if not (np.isfinite(pos).all() and np.isfinite(yaw).all()):
        raise LogError(pkl, "'position' or 'yaw' holds NaN or infinity")
    frames = [folder / f"{i}.jpg" for i in range(len(pos))]
    missing = [f for f in frames if not f.is_file()]
    if missing:
        raise LogError(
            missing[0], f"missing frame ({len(missing)} of the {len(frames)} frames {TRAJ_DATA} lists are missing)"
        )
    sidecar = None
    if (folder / ACTIONS).is_file():
        sidecar = safe_pickle.load(folder / ACTIONS)
        if not isinstance(sidecar, dict) or sidecar.get("format") != ACTIONS_FORMAT:
            raise LogError(
                folder / ACTIONS, f"not an actions file legnav wrote (expected a dict with format {ACTIONS_FORMAT})"
            )
        for key in ("step", "stamp_ns"):
            if len(sidecar.get(key) or []) != len(pos):
                raise LogError(
                    folder / ACTIONS, f"'{key}' has {len(sidecar.get(key) or [])} entries for {len(pos)} frames"
                )
    return _GnmTrajectory(folder, np.column_stack([pos, yaw]), frames, sidecar)


def read_config(src: Path) -> dict[str, Any]:
    """The dataset's entry of `data_config.yaml` (legnav's, or one of GNM's own
    configs naming the dataset folder); {} if there is none."""
    path = src / CONFIG
    if not path.is_file():
        return {}
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        raise LogError(path, f"not readable YAML: {e}") from None
    if not isinstance(data, dict):
        raise LogError(path, "expected a mapping of dataset names to settings")
    entry = data.get(src.name)
    if entry is None and len(data) == 1:
        entry = next(iter(data.values()))
    return entry if isinstance(entry, dict) else {}


def gnm_to_logs(src: str | Path, out: str | Path, options: GnmImportOptions = GnmImportOptions()) -> GnmResult:
    """Every trajectory of the GNM dataset `src` as a log `<trajectory>.mcap` under `out`."""
    src = Path(src)
    trajs = find_trajectories(src)
    config = read_config(src)
    rate = options.rate_hz or config.get("frame_rate_hz")
    if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise UsageError(
            f"{src}: the dataset records no frame rate ({CONFIG} has no frame_rate_hz); give it with --rate HZ"
        )
    m: TopicMap | None
    for m in options.maps:
        if m.target == "pose":
            raise UsageError(
                f"--map {m.topic}=pose: a GNM dataset's poses are its traj_data.pkl; map trajectories to "
                "camera:NAME or skip"
            )
        if not any(fnmatch.fnmatchcase(t.name, m.topic) for t in trajs):
            raise UsageError(f"--map {m.topic}: matches no trajectory in {src}")
    out = check_output(out, [src], force=options.overwrite, folder=True)
    result = GnmResult(output=out, direction="GNM dataset -> legnav logs")
    with replacing_folder(out, "*.mcap") as staging:
        with progress_bar(len(trajs), "import", options.progress) as bar:
            for k, folder in enumerate(trajs):
                m = next((x for x in options.maps if fnmatch.fnmatchcase(folder.name, x.topic)), None)
                if m is not None and m.target == "skip":
                    result.skipped[folder.name] = "--map skip"
                else:
                    traj = read_trajectory(folder)
                    _write_log(traj, staging / f"{folder.name}.mcap", k, float(rate), m, config, options)
                    result.trajectories += 1
                    result.frames += len(traj.frames)
                bar.update(1)
    return result


def _write_log(
    traj: _GnmTrajectory,
    path: Path,
    k: int,
    rate_hz: float,
    m: TopicMap | None,
    config: dict[str, Any],
    options: GnmImportOptions,
) -> None:
    from ..log.writer import LogWriter

    side = traj.sidecar or {}
    n = len(traj.frames)
    cam = m.camera if m is not None else str(side.get("camera") or "camera")
    meta = _import_metadata(traj, cam, m, config, rate_hz, options)
    origin = side.get("origin") or [0.0, 0.0, 0.0]
    world = from_start_frame(traj.local, origin)
    period_ns = round(NS_PER_S / rate_hz)
    stamps = [int(t) for t in side.get("stamp_ns") or [T0_NS + i * period_ns for i in range(n)]]
    indices = [int(i) for i in side.get("step") or range(n)]
    with_pose = side.get("position_source", "pose") == "pose"
    by_source = _actions_of(traj)
    episodes = list(side.get("episodes") or [])
    if not traj.sidecar:
        start, goal = world[0], world[-1]
        episodes = [
            {
                "log_time_ns": stamps[0],
                "stamp_ns": stamps[0],
                "index": k,
                "start": list(start),
                "goal": list(goal),
                "goal_camera": "",
                "optimal_distance": 0,
                "step_limit": 0,
                "steps_taken": 0,
                "outcome": "RUNNING",
            }
        ]
    labels: Labels = {}
    spec = meta.rig[0]
    with LogWriter(path, meta) as log:
        pending = sorted(episodes, key=lambda e: e["log_time_ns"])
        for i, (t, idx) in enumerate(zip(stamps, indices)):
            while pending and pending[0]["log_time_ns"] <= t:
                write_episode_log(log, pending.pop(0))
            if i == 0 and spec.width and spec.height and spec.fov_deg:  # intrinsics the export's metadata kept
                log.write(
                    topics.camera_info_topic(cam),
                    messages.camera_info(t, cam, spec.width, spec.height, spec.fov_deg),
                    log_time_ns=t,
                )
            log.write(topics.STEP, messages.step(t, idx), log_time_ns=t)
            data = traj.frames[i].read_bytes()
            fmt = "png" if data.startswith(PNG_MAGIC) else "jpeg"
            log.write_image(cam, t, data, frame_id=cam, fmt=fmt, log_time_ns=t)
            if with_pose:
                log.write(topics.POSE, messages.pose_stamped(t, *world[i]), log_time_ns=t)
            write_step_actions(log, t, idx, i, by_source, labels)
        for e in pending:
            write_episode_log(log, e)
    write_label_sidecar(path, labels)


def _actions_of(traj: _GnmTrajectory) -> dict[Source, StepActions]:
    """Source -> per frame (action, confidence, blocked) or None, from actions.pkl."""
    side = traj.sidecar or {}
    n = len(traj.frames)
    out = parse_actions_by_source(side.get("actions_by_source") or {}, n, traj.folder / ACTIONS)
    # `action`/`source` lists alone (written by hand or another tool): the chosen action per step
    if not out and side.get("action"):
        acts, srcs = side.get("action") or [], side.get("source") or []
        if len(acts) != n or len(srcs) != n:
            raise LogError(traj.folder / ACTIONS, f"'action' and 'source' need {n} entries")
        for i, (a, s) in enumerate(zip(acts, srcs)):
            if a is not None:
                try:
                    out.setdefault(Source.parse(str(s)), [None] * n)[i] = (Action.parse(str(a)), 1.0, False)
                except ValueError as e:
                    raise LogError(traj.folder / ACTIONS, str(e)) from None
    return out


def _import_metadata(
    traj: _GnmTrajectory,
    cam: str,
    m: TopicMap | None,
    config: dict[str, Any],
    rate_hz: float,
    options: GnmImportOptions,
) -> LogMetadata:
    side = traj.sidecar or {}
    recorded: LogMetadata | None = None
    if side.get("metadata"):
        try:
            recorded = LogMetadata.from_record({str(k): str(v) for k, v in dict(side["metadata"]).items()})
        except (ValueError, TypeError) as e:
            raise LogError(traj.folder / ACTIONS, f"its log metadata: {e}") from None
    kind = LogKind(options.kind) if options.kind else recorded.kind if recorded else LogKind.ROBOT
    role = m.role if m is not None and m.role else None
    spec = recorded.camera(str(side.get("camera", ""))) if recorded else None
    if role is None:
        role = (
            spec.role
            if spec
            else Role(side["role"])
            if side.get("role") in ("human", "robot")
            else (Role.HUMAN if kind == LogKind.HUMAN else Role.ROBOT)
        )
    if spec is not None and spec.name == cam and spec.role == role:
        camera = spec
    else:
        camera = CameraSpec(
            cam,
            role,
            **(
                {}
                if spec is None
                else {  # type: ignore[arg-type]
                    "height_m": spec.height_m,
                    "pitch_deg": spec.pitch_deg,
                    "width": spec.width,
                    "height": spec.height,
                    "fov_deg": spec.fov_deg,
                }
            ),
        )
    extra = dict(recorded.extra) if recorded else {}
    extra["converted_from"] = str(traj.folder)
    extra.setdefault("step_period_s", f"{1 / rate_hz:g}")
    spacing = config.get("metric_waypoint_spacing")
    if isinstance(spacing, (int, float)) and "step_m" not in extra:
        extra["step_m"] = f"{spacing:g}"
    return LogMetadata(
        kind=kind,
        rig=(camera,),
        world=recorded.world if recorded else "",
        seed=recorded.seed if recorded else None,
        extra=extra,
    )


__all__: Sequence[str] = [
    "GnmExportOptions",
    "GnmImportOptions",
    "GnmResult",
    "find_trajectories",
    "from_start_frame",
    "gnm_to_logs",
    "logs_to_gnm",
    "read_config",
    "read_trajectory",
    "split_of",
    "to_start_frame",
]
