"""`legnav convert`: ROS bags to legnav logs and back, with `rosbags` for all bag I/O.

A ROS 1 `.bag` or a ROS 2 bag (sqlite3 or mcap storage) becomes a legnav log:
CompressedImage and raw Image topics become cameras (`/camera/<name>/image/compressed`,
JPEG bytes copied unchanged, raw images encoded once), PoseStamped, Odometry or
PoseWithCovarianceStamped becomes `/pose`, CameraInfo beside a camera becomes its
`camera_info`, Imu and NavSatFix beside a camera its `imu` and `gps/fix`; legnav's own
topics in a ROS 2 bag pass through byte for byte.
Topics are detected by type; `--map TOPIC=camera:NAME[:ROLE]`, `TOPIC=pose` or
`TOPIC=skip` decide instead. A legnav log becomes a ROS 2 bag (mcap storage by
default): the CDR payloads are copied unchanged, so ROS 2 tools read them.
Topic detection and message conversion live in `bag_import`.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..progress import progress_bar
from ..errors import LogError, UsageError
from ..outputs import write_error
from ..log.writer import LogWriter
from ..schemas import RECORD_NAME, CameraSpec, LogKind, LogMetadata, Role, typestore
from .bag_import import ConvertOptions, Route, TopicMap, camera_name, parse_map, plan_routes, to_legnav
from ..log.reader import MCAP_MAGIC, LogReader


@dataclass
class ConvertResult:
    output: Path
    direction: str
    counts: dict[str, int] = field(default_factory=dict)
    """Output topic -> messages written."""
    skipped: dict[str, str] = field(default_factory=dict)
    """Input topic -> why it was not converted."""

    def summary(self) -> str:
        text = (
            f"{self.direction}: wrote {sum(self.counts.values())} messages to {self.output} ("
            + ", ".join(f"{t} {n}" for t, n in sorted(self.counts.items()))
            + ")"
        )
        if self.skipped:
            text += "; skipped " + "; ".join(f"{t}: {why}" for t, why in sorted(self.skipped.items()))
        return text


def convert(src: str | Path, dst: str | Path, options: ConvertOptions = ConvertOptions()) -> ConvertResult:
    """Bag -> log when `dst` ends in `.mcap`, log -> ROS 2 bag otherwise."""
    src, dst = Path(src), Path(dst)
    kind, bag = detect_input(src)
    to_log = dst.suffix == ".mcap"
    truncated = False
    if to_log and kind == "log":
        with LogReader(src) as reader:
            is_legnav = reader.metadata is not None
            truncated = reader.truncated
        if is_legnav:
            raise UsageError(
                f"{src} is already a legnav log; to write a ROS 2 bag give -o a folder name (no .mcap suffix)"
            )
        kind = "ros2"  # a bare ROS 2 MCAP file: rosbags reads it without metadata.yaml
    if not to_log and kind != "log":
        raise UsageError(f"-o {dst}: a bag converts to a legnav log, so -o must end in .mcap")
    if dst.exists() and not options.overwrite:
        raise LogError(dst, "already exists (pass --force to overwrite)")
    if not to_log:
        return log_to_bag(src, dst, options)
    if not truncated:
        return bag_to_log(bag, dst, options)
    # A bare MCAP cut short (rosbags needs its footer): read up to the break, as info,
    # replay and recover do, through a recovered copy that goes when the conversion ends.
    from ..log.recover import NothingKept, recover

    with tempfile.TemporaryDirectory(prefix=".legnav-convert-", dir=dst.parent) as tmp:
        whole = Path(tmp) / src.name
        try:
            recover(src, whole)
        except NothingKept as e:
            raise NothingKept(src, e.why, "convert") from None
        return bag_to_log(whole, dst, options)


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
                if route.how == "passthrough" or (reader.is2 and route.how in ("imu", "fix")):
                    log.write_raw(route.out_topic, bytes(raw), log_time_ns=t_ns, typename=conn.msgtype)
                else:
                    msg = reader.deserialize(raw, conn.msgtype)
                    log.write(
                        route.out_topic,
                        to_legnav(route, msg, conn.msgtype, bag, options.jpeg_quality),
                        log_time_ns=t_ns,
                    )
                result.counts[route.out_topic] = result.counts.get(route.out_topic, 0) + 1
                bar.update(1)
        if not result.counts:
            raise _nothing_converted(bag, result)
        if out.exists() and options.overwrite:
            out.unlink()
        tmp.replace(out)
    except AnyReaderError as e:
        raise LogError(bag, f"cannot decode: {e}") from None
    except LogError as e:
        if e.path == tmp:  # a full disk: named as the output, whose temporary file goes
            raise LogError(out, e.problem) from None
        raise
    except OSError as e:
        raise write_error(out, e) from None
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
        kind=kind,
        rig=tuple(rig),
        world=recorded.world if recorded else "",
        seed=recorded.seed if recorded else None,
        extra=extra,
    )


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
            if (why := reader.why_empty()) is not None:
                raise LogError(log, f"nothing to convert: it {why}; nothing written")
            types = reader.topics()
            for topic, typ in types.items():
                # types legnav does not know go too when the log embeds their ros2msg schema
                if typ not in store.fielddefs and not reader.can_decode(typ):
                    why = reader.undecodable().get(typ or "(no schema)", "no schema in the log")
                    result.skipped[topic] = f"{typ or 'no schema'}: not a type legnav knows, and {why}"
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
                            types_of = reader.typestore_of(m.typename)  # an older log's own definition, too
                            conn = conns[m.topic] = bag.add_connection(m.topic, m.typename, typestore=types_of)
                        bag.write(conn, m.log_time_ns, m.data)
                        result.counts[m.topic] = result.counts.get(m.topic, 0) + 1
                        bar.update(1)
            except WriterError as e:
                raise LogError(out, f"cannot write the bag: {e}") from None
            if not result.counts:
                raise _nothing_converted(log, result)
        _remove_bag(out)
        tmp.rename(out)
    except OSError as e:
        raise write_error(out, e) from None
    finally:
        _remove_bag(staging)
    return result


def _nothing_converted(src: Path, result: ConvertResult) -> LogError:
    """No message converted is an error (the output is not left behind)."""
    why = (
        "its topics were all skipped (" + "; ".join(f"{t}: {w}" for t, w in sorted(result.skipped.items())) + ")"
        if result.skipped
        else "it holds no messages"
    )
    return LogError(src, f"nothing to convert: {why}; nothing written")


def _remove_bag(path: Path) -> None:
    """Remove a bag folder we are about to replace; refuse anything else."""
    if not path.exists():
        return
    if path.is_dir() and (
        (path / "metadata.yaml").exists() or not any(path.iterdir()) or path.name.endswith(".partial")
    ):
        shutil.rmtree(path)
        return
    raise LogError(path, "exists and is not a ROS 2 bag folder; not removing it")


def _bar(total: int, desc: str, options: ConvertOptions) -> Any:
    return progress_bar(
        total=total or None,
        unit="msg",
        unit_scale=True,
        desc=desc,
        file=sys.stderr,
        disable=None if options.progress else True,
        dynamic_ncols=True,
    )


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
    "ConvertOptions",
    "ConvertResult",
    "Route",
    "TopicMap",
    "bag_message_counts",
    "camera_name",
    "convert",
    "detect_input",
    "parse_map",
    "plan_routes",
]
