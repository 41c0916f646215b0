"""Which bag topics become which legnav topics, and how their messages convert.

Detection by message type (cameras from image topics, the pose from a pose or
odometry topic, camera_info beside a camera), overridden by `--map`; then each
bag message (ROS 1 or ROS 2, any typestore) is rebuilt as the legnav message of
its route, JPEG bytes copied unchanged. `bags` does the reading and writing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LogError, UsageError
from ..schemas import LogKind, Role, messages, msg_class, topics

#: Storages of a ROS 2 bag written from a log.
_STORAGES = ("mcap", "sqlite3")

COMPRESSED = "sensor_msgs/msg/CompressedImage"
RAW = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
IMU = topics.IMU_TYPE
NAVSAT = topics.NAVSAT_TYPE
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")
#: Trailing topic segments that name an image stream, not a camera.
_IMAGE_SUFFIXES = {
    "compressed",
    "image",
    "image_raw",
    "image_color",
    "image_rect",
    "image_rect_color",
    "image_mono",
    "raw",
}


@dataclass(frozen=True)
class TopicMap:
    """One `--map TOPIC=...` choice."""

    topic: str
    target: str
    """`camera`, `pose` or `skip`."""
    camera: str = ""
    role: Role | None = None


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
class Route:
    """Where one bag topic goes in the log."""

    out_topic: str
    how: str
    """`compressed`, `raw`, `pose`, `camera_info`, `imu`, `fix` or `passthrough`."""
    camera: str = ""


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
    for given in options.maps:
        if given.topic not in topic_types:
            raise UsageError(
                f"--map {given.topic}: no such topic in the bag (topics: {', '.join(sorted(topic_types))})"
            )
        typ = topic_types[given.topic]
        if given.target == "camera" and typ not in (COMPRESSED, RAW):
            raise UsageError(f"--map {given.topic}=camera:{given.camera}: {given.topic} is a {typ}, not an image")
        if given.target == "pose" and typ not in POSE_TYPES:
            raise UsageError(f"--map {given.topic}=pose: {given.topic} is a {typ}, not one of {', '.join(POSE_TYPES)}")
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
        elif (
            passthrough
            and topics.FIXED_TOPIC_TYPES.get(topic) == typ
            and (typ.startswith("legnav_msgs/") or topic == topics.CMD_VEL)
        ):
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
        if typ in (IMU, NAVSAT) and topic not in mapped and options.auto:
            cam = _camera_beside(topic, routes)  # a camera's own IMU or GPS (a GoPro's telemetry)
            if cam:
                out = topics.imu_topic(cam) if typ == IMU else topics.fix_topic(cam)
                routes[topic] = Route(out, "imu" if typ == IMU else "fix", cam)
    for topic, typ in topic_types.items():
        if topic not in routes and topic not in skipped:
            skipped[topic] = f"{typ} has no legnav counterpart"
    return routes, skipped


def _camera_beside(topic: str, routes: dict[str, Route]) -> str:
    """The camera whose image topic is in `topic`'s namespace or one above it ("" for none)."""
    parts = topic.split("/")[:-1]
    while len(parts) > 1:
        ns = "/".join(parts) + "/"
        found = [r.camera for t, r in routes.items() if r.how in ("compressed", "raw") and t.startswith(ns)]
        if len(found) == 1:
            return found[0]
        if found:
            return ""
        parts.pop()
    return ""


def camera_name(topic: str) -> str:
    """`/camera/front/image_raw/compressed` -> `front`; `/head_cam/image` -> `head_cam`."""
    parts = [p for p in topic.split("/") if p]
    while len(parts) > 1 and parts[-1].lower() in _IMAGE_SUFFIXES:
        parts.pop()
    if len(parts) > 1 and parts[0].lower() in ("camera", "cameras", "cam"):
        parts.pop(0)
    return re.sub(r"[^A-Za-z0-9_]", "_", "_".join(parts)) or "camera"


def to_legnav(route: Route, msg: Any, msgtype: str, bag: Path, jpeg_quality: int) -> Any:
    """A bag message (ROS 1 or 2, any typestore) as the legnav message for `route`."""
    stamp = _stamp_ns(msg.header.stamp)
    frame = str(getattr(msg.header, "frame_id", ""))
    if route.how == "compressed":
        data = bytes(np.asarray(msg.data, dtype=np.uint8))
        fmt = "png" if data[:4] == b"\x89PNG" else "jpeg" if data[:3] == b"\xff\xd8\xff" else str(msg.format)
        return messages.compressed_image(stamp, data, frame, fmt)
    if route.how == "raw":
        return messages.compressed_image(stamp, raw_to_jpeg(msg, route, bag, jpeg_quality), frame)
    if route.how == "pose":
        pose = msg.pose if msgtype.endswith("PoseStamped") else msg.pose.pose
        return _pose_stamped(stamp, frame, pose)
    if route.how == "camera_info":
        return _camera_info(stamp, frame, msg)
    if route.how == "imu":  # a ROS 1 bag's: the rates and accelerations (ROS 2 bags copy the bytes)
        w, a = msg.angular_velocity, msg.linear_acceleration
        return messages.imu(stamp, frame, (w.x, w.y, w.z), (a.x, a.y, a.z))
    if route.how == "fix":
        fix = 3 if int(msg.status.status) >= 0 else 0
        return messages.navsat_fix(stamp, frame, msg.latitude, msg.longitude, msg.altitude, fix)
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
            x_offset=int(roi.x_offset),
            y_offset=int(roi.y_offset),
            height=int(roi.height),
            width=int(roi.width),
            do_rectify=bool(roi.do_rectify),
        ),
    )


def raw_to_jpeg(msg: Any, route: Route, bag: Path, quality: int) -> bytes:
    import cv2

    enc = str(msg.encoding).lower()
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}.get(enc)
    if channels is None:
        raise LogError(
            bag, f"{route.out_topic}: raw image encoding {enc!r} is not supported (rgb8, bgr8, rgba8, bgra8, mono8)"
        )
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    rows = np.asarray(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * channels]
    img: np.ndarray = rows.reshape(h, w, channels) if channels > 1 else rows.reshape(h, w)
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
