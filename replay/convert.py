"""`legnav convert`: ROS bags to legnav logs and back, with `rosbags` for all bag I/O.

A ROS 1 `.bag` or a ROS 2 bag (sqlite3 or mcap storage) becomes a legnav log:
CompressedImage and raw Image topics become cameras (`/camera/<name>/image/compressed`,
JPEG bytes copied unchanged, raw images encoded once), PoseStamped, Odometry or
PoseWithCovarianceStamped becomes `/pose`, CameraInfo beside a camera becomes its
`camera_info`; legnav's own topics in a ROS 2 bag pass through byte for byte.
Topics are detected by type; `--map TOPIC=camera:NAME[:ROLE]`, `TOPIC=pose` or
`TOPIC=skip` decide instead. A legnav log becomes a ROS 2 bag (mcap storage by
default): the CDR payloads are copied unchanged, so ROS 2 tools read them.
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..errors import LogError, UsageError
from ..recorder.writer import LogWriter
from ..schemas import RECORD_NAME, CameraSpec, LogKind, LogMetadata, Role, messages, msg_class, topics, typestore
from .reader import MCAP_MAGIC, LogReader

COMPRESSED = "sensor_msgs/msg/CompressedImage"
RAW = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")
#: Trailing topic segments that name an image stream, not a camera.
_IMAGE_SUFFIXES = {"compressed", "image", "image_raw", "image_color", "image_rect", "image_rect_color", "image_mono", "raw"}
_STORAGES = ("mcap", "sqlite3")


@dataclass(frozen=True)
class TopicMap:
    """One `--map TOPIC=...` choice."""

    topic: str
    target: str
    """`camera`, `pose` or `skip`."""
    camera: str = ""
    role: Role | None = None


def parse_map(text: str) -> TopicMap:
    """`TOPIC=camera:NAME[:ROLE]`, `TOPIC=pose` or `TOPIC=skip`."""
    topic, sep, target = text.rpartition("=")
    if not sep or not topic or not target:
        raise UsageError(f"--map {text!r}: expected TOPIC=camera:NAME, TOPIC=pose or TOPIC=skip")
    kind, _, rest = target.partition(":")
    if kind in ("pose", "skip") and not rest:
        return TopicMap(topic, kind)
    if kind == "camera" and rest:
        name, _, role = rest.partition(":")
        try:
            topics.check_camera_name(name)
            return TopicMap(topic, "camera", name, Role(role) if role else None)
        except ValueError as e:
            raise UsageError(f"--map {text!r}: {e} (roles: human, robot)") from None
    raise UsageError(f"--map {text!r}: target must be camera:NAME[:ROLE], pose or skip")


@dataclass(frozen=True)
class ConvertOptions:
    maps: tuple[TopicMap, ...] = ()
    auto: bool = True
    """Detect cameras and the pose by message type for topics not in `maps`."""
    kind: LogKind | None = None
    """Kind of the log written from a bag (sets the default camera role); None: the
    kind a legnav-written bag recorded, else `robot`."""
    jpeg_quality: int = 90
    """For raw Image topics only; compressed frames are never re-encoded."""
    storage: str = "mcap"
    """Storage of the ROS 2 bag written from a log: `mcap` or `sqlite3`."""
    overwrite: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise UsageError(f"--jpeg-quality must be 1..100 (got {self.jpeg_quality})")
        if self.storage not in _STORAGES:
            raise UsageError(f"--storage must be one of {', '.join(_STORAGES)} (got {self.storage!r})")
        if self.kind is not None:
            object.__setattr__(self, "kind", LogKind(self.kind))


@dataclass
class ConvertResult:
    output: Path
    direction: str
    counts: dict[str, int] = field(default_factory=dict)
    """Output topic -> messages written."""
    skipped: dict[str, str] = field(default_factory=dict)
    """Input topic -> why it was not converted."""

    def summary(self) -> str:
        text = f"{self.direction}: wrote {sum(self.counts.values())} messages to {self.output} (" + ", ".join(
            f"{t} {n}" for t, n in sorted(self.counts.items())
        ) + ")"
        if self.skipped:
            text += "; skipped " + "; ".join(f"{t}: {why}" for t, why in sorted(self.skipped.items()))
        return text


@dataclass(frozen=True)
class Route:
    """Where one bag topic goes in the log."""

    out_topic: str
    how: str
    """`compressed`, `raw`, `pose`, `camera_info` or `passthrough`."""
    camera: str = ""


def convert(src: str | Path, dst: str | Path, options: ConvertOptions = ConvertOptions()) -> ConvertResult:
    """Bag -> log when `dst` ends in `.mcap`, log -> ROS 2 bag otherwise."""
    src, dst = Path(src), Path(dst)
    kind, bag = detect_input(src)
    to_log = dst.suffix == ".mcap"
    if to_log and kind == "log":
        with LogReader(src) as reader:
            is_legnav = reader.metadata is not None
        if is_legnav:
            raise UsageError(f"{src} is already a legnav log; to write a ROS 2 bag give -o a folder name (no .mcap suffix)")
        kind = "ros2"  # a bare ROS 2 MCAP file: rosbags reads it without metadata.yaml
    if not to_log and kind != "log":
        raise UsageError(f"-o {dst}: a bag converts to a legnav log, so -o must end in .mcap")
    if dst.exists() and not options.overwrite:
        raise LogError(dst, "already exists (pass --force to overwrite)")
    return bag_to_log(bag, dst, options) if to_log else log_to_bag(src, dst, options)


def detect_input(path: Path) -> tuple[str, Path]:
    """(`ros1` | `ros2` | `log`, the path rosbags or LogReader should open)."""
    if not path.exists():
        raise LogError(path, "no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2", path
        raise LogError(path, "is a folder but not a ROS 2 bag (no metadata.yaml in it)")
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"#ROSBAG V2.0"):
        if path.suffix != ".bag":
            raise LogError(path, "is a ROS 1 bag but its name does not end in .bag (rosbags needs the suffix)")
        return "ros1", path
    in_bag_dir = (path.parent / "metadata.yaml").is_file()
    if head.startswith(b"SQLite format 3"):
        return "ros2", path.parent if in_bag_dir else path
    if head.startswith(MCAP_MAGIC):
        if in_bag_dir:
            return "ros2", path.parent
        return "log", path
    what = "empty" if not head else "text" if _is_text(head) else f"starts with bytes {head[:8].hex()}"
    raise LogError(path, f"not a ROS 1 bag, ROS 2 bag or MCAP log ({what})")


# -- bag -> log ---------------------------------------------------------------


def plan_routes(
    topic_types: dict[str, str], options: ConvertOptions, *, passthrough: bool = True
) -> tuple[dict[str, Route], dict[str, str]]:
    """Decide each bag topic's fate from its type and the `--map`s: (routes, skipped).
    `passthrough`: copy legnav's own topics byte for byte (ROS 2 bags, CDR already).

    Raises UsageError for a map naming a topic the bag lacks or a type it cannot take.
    """
    routes: dict[str, Route] = {}
    skipped: dict[str, str] = {}
    mapped = {m.topic: m for m in options.maps}
    for m in options.maps:
        if m.topic not in topic_types:
            raise UsageError(f"--map {m.topic}: no such topic in the bag (topics: {', '.join(sorted(topic_types))})")
        typ = topic_types[m.topic]
        if m.target == "camera" and typ not in (COMPRESSED, RAW):
            raise UsageError(f"--map {m.topic}=camera:{m.camera}: {m.topic} is a {typ}, not an image")
        if m.target == "pose" and typ not in POSE_TYPES:
            raise UsageError(f"--map {m.topic}=pose: {m.topic} is a {typ}, not one of {', '.join(POSE_TYPES)}")
    poses = [m.topic for m in options.maps if m.target == "pose"]
    if len(poses) > 1:
        raise UsageError(f"--map: only one topic can be the pose (got {', '.join(poses)})")
    cameras: dict[str, str] = {}  # camera name -> bag topic
    for topic, typ in sorted(topic_types.items(), key=lambda kv: (kv[1] != COMPRESSED, kv[0])):
        m = mapped.get(topic)
        if m is not None and m.target == "skip":
            skipped[topic] = "--map skip"
        elif m is not None and m.target == "camera":
            if m.camera in cameras:
                raise UsageError(f"--map {topic}=camera:{m.camera}: camera {m.camera!r} is also {cameras[m.camera]}")
            cameras[m.camera] = topic
            routes[topic] = Route(topics.image_topic(m.camera), "compressed" if typ == COMPRESSED else "raw", m.camera)
        elif m is not None and m.target == "pose":
            routes[topic] = Route(topics.POSE, "pose")
        elif passthrough and topics.FIXED_TOPIC_TYPES.get(topic) == typ and typ.startswith("legnav_msgs/"):
            routes[topic] = Route(topic, "passthrough")
        elif not options.auto:
            skipped[topic] = "not mapped (--no-auto)"
        elif typ in (COMPRESSED, RAW):
            name = camera_name(topic)
            if name in cameras:
                other = cameras[name]
                if typ == RAW and topic_types[other] == COMPRESSED:
                    skipped[topic] = f"raw twin of {other} (camera {name!r})"
                    continue
                k = 2
                while f"{name}_{k}" in cameras:
                    k += 1
                name = f"{name}_{k}"
            cameras[name] = topic
            routes[topic] = Route(topics.image_topic(name), "compressed" if typ == COMPRESSED else "raw", name)
    auto_poses = [t for t, typ in topic_types.items() if typ in POSE_TYPES and t not in mapped]
    if not poses and options.auto and auto_poses:
        if len(auto_poses) > 1:
            listed = ", ".join(f"{t} ({topic_types[t]})" for t in sorted(auto_poses))
            raise UsageError(f"several pose topics: {listed}; choose one with --map TOPIC=pose")
        routes[auto_poses[0]] = Route(topics.POSE, "pose")
    elif auto_poses:
        for t in auto_poses:
            skipped.setdefault(t, "another topic is the pose")
    for topic, typ in topic_types.items():
        if typ == CAMERA_INFO and topic not in mapped:
            cam = _camera_of_info(topic, routes)
            if cam:
                routes[topic] = Route(topics.camera_info_topic(cam), "camera_info", cam)
    for topic, typ in topic_types.items():
        if topic not in routes and topic not in skipped:
            skipped[topic] = f"{typ} has no legnav counterpart"
    return routes, skipped


def camera_name(topic: str) -> str:
    """`/camera/front/image_raw/compressed` -> `front`; `/head_cam/image` -> `head_cam`."""
    parts = [p for p in topic.split("/") if p]
    while len(parts) > 1 and parts[-1].lower() in _IMAGE_SUFFIXES:
        parts.pop()
    if len(parts) > 1 and parts[0].lower() in ("camera", "cameras", "cam"):
        parts.pop(0)
    return re.sub(r"[^A-Za-z0-9_]", "_", "_".join(parts)) or "camera"


def bag_to_log(bag: Path, out: Path, options: ConvertOptions) -> ConvertResult:
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, ValueError) as e:
        raise LogError(bag, f"cannot read as a ROS bag: {e}") from None
    tmp = out.with_name(out.name + ".partial")
    result = ConvertResult(output=out, direction=f"{'ROS 2' if reader.is2 else 'ROS 1'} bag -> legnav log")
    try:
        topic_types = {c.topic: c.msgtype for c in reader.connections}
        routes, result.skipped = plan_routes(topic_types, options, passthrough=reader.is2)
        meta = _log_metadata(reader, routes, bag, options)
        connections = [c for c in reader.connections if c.topic in routes]
        total = sum(c.msgcount for c in connections)
        tmp.unlink(missing_ok=True)
        with LogWriter(tmp, meta, overwrite=True) as log, _bar(total, "convert", options) as bar:
            for conn, t_ns, raw in reader.messages(connections=connections):
                route = routes[conn.topic]
                if route.how == "passthrough":
                    log.write_raw(route.out_topic, bytes(raw), log_time_ns=t_ns, typename=conn.msgtype)
                else:
                    msg = reader.deserialize(raw, conn.msgtype)
                    log.write(route.out_topic, _to_legnav(route, msg, conn.msgtype, bag, options), log_time_ns=t_ns)
                result.counts[route.out_topic] = result.counts.get(route.out_topic, 0) + 1
                bar.update(1)
        if out.exists() and options.overwrite:
            out.unlink()
        tmp.replace(out)
    except AnyReaderError as e:
        raise LogError(bag, f"cannot decode: {e}") from None
    finally:
        reader.close()
        tmp.unlink(missing_ok=True)
    return result


def _log_metadata(reader: Any, routes: dict[str, Route], bag: Path, options: ConvertOptions) -> LogMetadata:
    """Kind and rig: from `--kind`/`--map`, else from the `legnav` record a log -> bag
    conversion left in the bag's custom_data, else robot cameras of a robot log."""
    recorded: LogMetadata | None = None
    storage = getattr(reader.readers[0], "storage", reader.readers[0]) if reader.is2 else None
    custom = getattr(getattr(storage, "metadata", None), "custom", None)
    if isinstance(custom, dict) and RECORD_NAME in custom:
        try:
            recorded = LogMetadata.from_record(json.loads(custom[RECORD_NAME]))
        except (ValueError, TypeError):
            recorded = None
    kind = options.kind or (recorded.kind if recorded else LogKind.ROBOT)
    default_role = Role.HUMAN if kind == LogKind.HUMAN else Role.ROBOT
    roles = {m.camera: m.role for m in options.maps if m.target == "camera" and m.role}
    rig = []
    names = {r.camera for r in routes.values() if r.how in ("compressed", "raw")}
    order = [c.name for c in recorded.rig if c.name in names] if recorded else []
    for name in order + sorted(names - set(order)):
        spec = recorded.camera(name) if recorded else None
        if spec is None or name in roles:
            spec = CameraSpec(name, roles.get(name, spec.role if spec else default_role))
        rig.append(spec)
    extra = dict(recorded.extra) if recorded else {}
    extra["converted_from"] = str(bag)
    return LogMetadata(
        kind=kind, rig=tuple(rig), world=recorded.world if recorded else "",
        seed=recorded.seed if recorded else None, extra=extra,
    )


def _to_legnav(route: Route, msg: Any, msgtype: str, bag: Path, options: ConvertOptions) -> Any:
    """A bag message (ROS 1 or 2, any typestore) as the legnav message for `route`."""
    stamp = _stamp_ns(msg.header.stamp)
    frame = str(getattr(msg.header, "frame_id", ""))
    if route.how == "compressed":
        data = bytes(np.asarray(msg.data, dtype=np.uint8))
        fmt = "png" if data[:4] == b"\x89PNG" else "jpeg" if data[:3] == b"\xff\xd8\xff" else str(msg.format)
        return messages.compressed_image(stamp, data, frame, fmt)
    if route.how == "raw":
        return messages.compressed_image(stamp, _raw_to_jpeg(msg, route, bag, options.jpeg_quality), frame)
    if route.how == "pose":
        pose = msg.pose if msgtype.endswith("PoseStamped") else msg.pose.pose
        return _pose_stamped(stamp, frame, pose)
    if route.how == "camera_info":
        return _camera_info(stamp, frame, msg)
    raise LogError(bag, f"{route.out_topic}: no conversion for a {msgtype}")


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _pose_stamped(stamp: int, frame: str, pose: Any) -> Any:
    geo = "geometry_msgs/msg/"
    p, q = pose.position, pose.orientation
    return msg_class(topics.POSE_TYPE)(
        header=messages.header(stamp, frame),
        pose=msg_class(geo + "Pose")(
            position=msg_class(geo + "Point")(x=float(p.x), y=float(p.y), z=float(p.z)),
            orientation=msg_class(geo + "Quaternion")(x=float(q.x), y=float(q.y), z=float(q.z), w=float(q.w)),
        ),
    )


def _camera_info(stamp: int, frame: str, msg: Any) -> Any:
    """ROS 1 spells D, K, R, P in capitals; ROS 2 in lower case."""

    def arr(name: str, n: int | None = None) -> np.ndarray:
        v = getattr(msg, name, None)
        v = getattr(msg, name.upper()) if v is None else v
        return np.asarray(v, dtype=np.float64).reshape(-1) if n is None else np.asarray(v, dtype=np.float64).reshape(n)

    roi = msg.roi
    return msg_class(topics.CAMERA_INFO_TYPE)(
        header=messages.header(stamp, frame),
        height=int(msg.height),
        width=int(msg.width),
        distortion_model=str(msg.distortion_model),
        d=arr("d"),
        k=arr("k", 9),
        r=arr("r", 9),
        p=arr("p", 12),
        binning_x=int(msg.binning_x),
        binning_y=int(msg.binning_y),
        roi=msg_class("sensor_msgs/msg/RegionOfInterest")(
            x_offset=int(roi.x_offset), y_offset=int(roi.y_offset), height=int(roi.height),
            width=int(roi.width), do_rectify=bool(roi.do_rectify),
        ),
    )


def _raw_to_jpeg(msg: Any, route: Route, bag: Path, quality: int) -> bytes:
    import cv2

    enc = str(msg.encoding).lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}.get(enc)
    if channels is None:
        raise LogError(bag, f"{route.out_topic}: raw image encoding {enc!r} is not supported (rgb8, bgr8, rgba8, bgra8, mono8)")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * channels]
    img = rows.reshape(h, w, channels) if channels > 1 else rows.reshape(h, w)
    convert = {"rgb8": cv2.COLOR_RGB2BGR, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR}.get(enc)
    if convert is not None:
        img = cv2.cvtColor(img, convert)
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise LogError(bag, f"{route.out_topic}: JPEG encoding failed")
    return buf.tobytes()


def _camera_of_info(info_topic: str, routes: dict[str, Route]) -> str:
    """The camera whose image topic shares the CameraInfo topic's namespace."""
    ns = info_topic.rsplit("/", 1)[0] + "/"
    best = ""
    for topic, route in routes.items():
        if route.how in ("compressed", "raw") and topic.startswith(ns) and len(ns) > len(best):
            best = route.camera
    return best


# -- log -> bag ---------------------------------------------------------------


def log_to_bag(log: Path, out: Path, options: ConvertOptions) -> ConvertResult:
    """Copy every message's CDR bytes into a ROS 2 bag; types from legnav's typestore."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    plugin = StoragePlugin.MCAP if options.storage == "mcap" else StoragePlugin.SQLITE3
    result = ConvertResult(output=out, direction=f"legnav log -> ROS 2 bag ({options.storage})")
    store = typestore()
    # rosbags names the storage file after the bag folder: write it under its final name
    # inside a staging folder, then move it into place.
    staging = out.with_name(out.name + ".partial")
    _remove_bag(staging)
    staging.mkdir(parents=True)
    tmp = staging / out.name
    try:
        with LogReader(log) as reader:
            types = reader.topics()
            for topic, typ in types.items():
                if typ not in store.fielddefs:
                    result.skipped[topic] = f"{typ or 'no schema'}: not a type legnav knows"
            counts = reader.message_counts() or {}
            total = sum(n for t, n in counts.items() if t not in result.skipped)
            try:
                with Writer(tmp, version=9, storage_plugin=plugin) as bag, _bar(total, "convert", options) as bar:
                    record = reader.metadata_records.get(RECORD_NAME)
                    if record is not None:  # lets bag -> log restore kind, rig, world and seed
                        bag.set_custom_data(RECORD_NAME, json.dumps(record, sort_keys=True))
                    conns: dict[str, Any] = {}
                    for m in reader.messages([t for t in types if t not in result.skipped]):
                        conn = conns.get(m.topic)
                        if conn is None:
                            conn = conns[m.topic] = bag.add_connection(m.topic, m.typename, typestore=store)
                        bag.write(conn, m.log_time_ns, m.data)
                        result.counts[m.topic] = result.counts.get(m.topic, 0) + 1
                        bar.update(1)
            except WriterError as e:
                raise LogError(out, f"cannot write the bag: {e}") from None
        _remove_bag(out)
        tmp.rename(out)
    finally:
        _remove_bag(staging)
    return result


def _remove_bag(path: Path) -> None:
    """Remove a bag folder we are about to replace; refuse anything else."""
    if not path.exists():
        return
    if path.is_dir() and ((path / "metadata.yaml").exists() or not any(path.iterdir()) or path.name.endswith(".partial")):
        shutil.rmtree(path)
        return
    raise LogError(path, "exists and is not a ROS 2 bag folder; not removing it")


def _bar(total: int, desc: str, options: ConvertOptions) -> Any:
    return tqdm(total=total or None, unit="msg", unit_scale=True, desc=desc, file=sys.stderr,
                disable=None if options.progress else True, dynamic_ncols=True)


def _is_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
        return True
    except UnicodeDecodeError:
        return False


def bag_message_counts(bag: str | Path) -> dict[str, int]:
    """topic -> message count of a ROS 1 or ROS 2 bag (for checks and tests)."""
    from rosbags.highlevel import AnyReader

    kind, path = detect_input(Path(bag))
    if kind == "log":
        raise LogError(bag, "is a legnav log, not a bag")
    with AnyReader([path]) as reader:
        return {t: info.msgcount for t, info in reader.topics.items()}


__all__: Sequence[str] = [
    "ConvertOptions", "ConvertResult", "Route", "TopicMap", "bag_message_counts", "camera_name",
    "convert", "detect_input", "parse_map", "plan_routes",
]
