"""The small topics (`/step`, `/pose`, `/action`, `/episode`) from rerun's
reader, as the rows `LogStreamer` maps.

Python's MCAP reader parses every record of a chunk, frames included, to find
the few small messages (~1.4 s of a 10 000-step log); rerun's reflection
decoder hands them over as Arrow columns from the same scan that decodes the
frames. Here each column becomes the `cdr` peek tuples the Python path makes,
in log-time order.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa

from ...schemas import Action, Outcome, Source, cdr, topics
from ...schemas.messages import NS_PER_S
from ...log import steps
from ...log.steps import ActionRecord

#: The small topics this path reads, and the type each must have.
TYPES = {
    topics.STEP: topics.STEP_TYPE,
    topics.POSE: topics.POSE_TYPE,
    topics.ACTION: topics.ACTION_TYPE,
    topics.EPISODE: topics.EPISODE_TYPE,
}
#: Order of messages that share a log time, as the writers put them in the
#: file (and Python's reader returns them): an episode's start, the step, its
#: pose, its action, then an episode's end.
_RANK = {topics.STEP: 1, topics.POSE: 2, topics.ACTION: 3}
_EPISODE_START, _EPISODE_END = 0, 4

Row = tuple[int, int, str, str, Any]  # (log time, rank, topic, type, payload)


class Fields:
    """A decoded message as attributes (`msg.header.stamp.sec`, `msg.goal.x`),
    for the rare messages `LogStreamer` reads whole (episode records)."""

    def __init__(self, values: dict[str, Any]) -> None:
        for k, v in values.items():
            setattr(self, k, Fields(v) if isinstance(v, dict) else v)


def flat(arr: pa.Array) -> pa.Array:
    """`arr.flatten()` of a list column, without pyarrow.compute (which
    `flatten` imports: ~40 ms, a few % of a replay): the values its rows span."""
    if arr.null_count:
        return arr.flatten()
    if isinstance(arr, pa.FixedSizeListArray):
        size = arr.type.list_size
        return arr.values.slice(arr.offset * size, len(arr) * size)
    offsets = np.asarray(arr.offsets)  # of this (maybe sliced) array, into the whole `values`
    return arr.values.slice(int(offsets[0]), int(offsets[-1] - offsets[0]))


def message_struct(batch: pa.RecordBatch, typename: str) -> pa.StructArray | None:
    """The reflection decoder's `<pkg>.msg.<Type>:message` column, one struct per row."""
    name = typename.replace("/", ".") + ":message"
    if name not in batch.schema.names:
        return None
    return flat(batch.column(name))


def _stamps(msgs: pa.StructArray) -> np.ndarray:
    stamp = msgs.field("header").field("stamp")
    return stamp.field("sec").to_numpy().astype(np.int64) * NS_PER_S + stamp.field("nanosec").to_numpy().astype(
        np.int64
    )


def _log_ns(batch: pa.RecordBatch) -> np.ndarray:
    return np.asarray(batch.column("message_log_time").to_numpy(zero_copy_only=False)).view(np.int64)


#: Kind codes of `SpanTable` rows.
STEP, POSE, ACTION, EPISODE = 0, 1, 2, 3
COLUMNS = ("t", "rank", "kind", "stamp", "a", "b", "c", "x", "y", "yaw", "conf", "blocked", "obj")
_DTYPES = {
    "t": np.int64,
    "rank": np.int8,
    "kind": np.int8,
    "stamp": np.int64,
    "a": np.int64,
    "b": np.int64,
    "c": np.int64,
    "x": np.float64,
    "y": np.float64,
    "yaw": np.float64,
    "conf": np.float64,
    "blocked": np.bool_,
    "obj": object,
}


def table(topic: str, batch: pa.RecordBatch) -> dict[str, np.ndarray] | None:
    """One chunk of a small topic as columns (`COLUMNS`): log time, tie rank,
    kind, header stamp, then per kind: step `a`=index; pose `x`, `y`, `yaw`;
    action `a`=step, `b`=action, `c`=source, `conf`, `blocked`; episode `obj`
    (the record as `Fields`). None when the reflection decoder could not read
    the chunk's messages (the caller counts them as skipped)."""
    typename = TYPES[topic]
    log_ns = _log_ns(batch)
    n = len(log_ns)
    cols: dict[str, Any] = {"t": log_ns}
    if topic == topics.POSE and _POSES in batch.schema.names:
        got = _poses(batch)
        if got is None:
            return None
        cols["stamp"], cols["x"], cols["y"], cols["yaw"] = got
    else:
        msgs = message_struct(batch, typename)
        if msgs is None or msgs.null_count:
            return None
        if topic == topics.EPISODE:
            obj = np.empty(n, dtype=object)
            obj[:] = [Fields(v) for v in msgs.to_pylist()]
            cols["obj"] = obj
            cols["rank"] = np.array(
                [_EPISODE_START if m.outcome == Outcome.RUNNING.value else _EPISODE_END for m in obj], dtype=np.int8
            )
        cols["stamp"] = _stamps(msgs)
        if topic == topics.STEP:
            cols["a"] = msgs.field("index").to_numpy()
        elif topic == topics.POSE:
            pose = msgs.field("pose")
            pos, q = pose.field("position"), pose.field("orientation")
            qx, qy, qz, qw = (q.field(c).to_numpy() for c in "xyzw")
            cols["yaw"] = cdr.quaternion_yaw(qx, qy, qz, qw, np.arctan2)
            cols["x"], cols["y"] = pos.field("x").to_numpy(), pos.field("y").to_numpy()
        elif topic == topics.ACTION:
            for name, f in (
                ("a", "step"),
                ("b", "action"),
                ("c", "source"),
                ("conf", "confidence"),
                ("blocked", "blocked"),
            ):
                cols[name] = msgs.field(f).to_numpy(zero_copy_only=False)
    kind = {topics.STEP: STEP, topics.POSE: POSE, topics.ACTION: ACTION, topics.EPISODE: EPISODE}[topic]
    cols["kind"] = np.full(n, kind, dtype=np.int8)
    if "rank" not in cols:
        cols["rank"] = np.full(n, _RANK[topic], dtype=np.int8)
    return {c: np.asarray(cols[c], dtype=_DTYPES[c]) if c in cols else np.zeros(n, dtype=_DTYPES[c]) for c in COLUMNS}


def concat(tables: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Tables one after the other, then in log-time order, ties in the writers'
    order (a stable sort: a topic's own order stays)."""
    if not tables:
        return {c: np.zeros(0, dtype=_DTYPES[c]) for c in COLUMNS}
    cat = {c: np.concatenate([t[c] for t in tables]) if len(tables) > 1 else tables[0][c] for c in COLUMNS}
    order = np.lexsort((cat["rank"], cat["t"]))
    if len(order) and (np.diff(order) != 1).any():
        cat = {c: v[order] for c, v in cat.items()}
    return cat


def peeks(tab: dict[str, np.ndarray]) -> list[Row]:
    """A table's rows as the `cdr` peek rows `LogStreamer.feed` takes."""
    out: list[Row] = []
    names = {STEP: topics.STEP, POSE: topics.POSE, ACTION: topics.ACTION, EPISODE: topics.EPISODE}
    cols = [tab[c].tolist() for c in COLUMNS]
    for t, rank, kind, stamp, a, b, c, x, y, yaw, conf, blocked, obj in zip(*cols):
        if kind == STEP:
            p: Any = cdr.StepPeek(stamp, a)
        elif kind == POSE:
            p = cdr.PosePeek(stamp, x, y, yaw)
        elif kind == ACTION:
            p = cdr.ActionPeek(stamp, a, b, c, conf, blocked)
        else:
            p = obj
        topic = names[kind]
        out.append((t, rank, topic, TYPES[topic], p))
    return out


def rows(topic: str, batch: pa.RecordBatch) -> list[Row] | None:
    """The rows of one chunk of a small topic (`peeks` of its `table`)."""
    tab = table(topic, batch)
    return None if tab is None else peeks(tab)


_POSES = "InstancePoses3D:translations"


def _poses(batch: pa.RecordBatch) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """PoseStamped as rerun's ROS 2 decoder gives it: a pose per row (float32,
    which is what the map is drawn in anyway), the header stamp as a timeline."""
    if "ros2_timestamp" not in batch.schema.names or "InstancePoses3D:quaternions" not in batch.schema.names:
        return None
    xyz, quat = batch.column(_POSES), batch.column("InstancePoses3D:quaternions")
    if xyz.null_count or quat.null_count or len(flat(xyz)) != len(xyz) or len(flat(quat)) != len(quat):
        return None
    p = np.asarray(flat(flat(xyz)).to_numpy(), dtype=np.float64).reshape(-1, 3)
    q = np.asarray(flat(flat(quat)).to_numpy(), dtype=np.float64).reshape(-1, 4)
    qx, qy, qz, qw = q.T
    yaw = cdr.quaternion_yaw(qx, qy, qz, qw, np.arctan2)
    stamps = np.asarray(batch.column("ros2_timestamp").to_numpy(zero_copy_only=False)).view(np.int64)
    return stamps, p[:, 0].copy(), p[:, 1].copy(), yaw


def read_labels(sidecar: Path) -> dict[int, dict[Source, ActionRecord]]:
    """`steps.read_labels` of a labels sidecar, read by rerun's reflection
    decoder (rosbags' decoder costs ~50 µs a label); the same rules apply
    (`steps._add_action`: newest label per step and source, NO_ACTION retracts).
    Falls back to `steps.read_labels` when rerun's reader cannot read the file."""
    from .native import mcap_reader

    try:
        regex = [f"^{re.escape(t)}$" for t in topics.LABEL_TOPICS]
        reader = mcap_reader(sidecar, decoders=["ros2_reflection"], include_topic_regex=regex)
        chunks = reader.stream(start_time_ns=None, end_time_ns=None).to_chunks()
    except Exception:  # noqa: BLE001 - a sidecar rerun cannot read: ours can
        return steps.read_labels(sidecar)
    tables = []
    found_topics = {c.entity_path for c in chunks if not c.is_static and c.entity_path in topics.LABEL_TOPICS}
    if len(found_topics) > 1:  # both: their orders interleave by log time only in our reader
        return steps.read_labels(sidecar)
    for chunk in chunks:
        if chunk.is_static or chunk.entity_path not in topics.LABEL_TOPICS:
            continue
        tab = table(topics.ACTION, chunk.to_record_batch())
        if tab is None:
            return steps.read_labels(sidecar)
        tables.append(tab)
    found = concat(tables)  # in log-time order
    labels: dict[int, dict[Source, ActionRecord]] = {}
    if _plain_labels(found):
        # no retraction, every source and action known: the newest label per step and
        # source is the last in log-time order (ties: the later), as `_add_action` keeps
        cols = [found[c].tolist() for c in ("t", "a", "b", "c", "conf", "blocked", "stamp")]
        for log_time_ns, step, action, source, conf, blocked, stamp in zip(*cols):
            per_step = labels.get(step)
            if per_step is None:
                per_step = labels[step] = {}
            src = _SOURCE_OF[source]
            per_step[src] = ActionRecord(_ACTION_OF[action], src, conf, blocked, stamp, log_time_ns)
        return labels
    sec, nsec = np.divmod(found["stamp"], NS_PER_S)
    cols = [found[c].tolist() for c in ("t", "a", "b", "c", "conf", "blocked")]
    for log_time_ns, step, action, source, conf, blocked, s, ns in zip(*cols, sec.tolist(), nsec.tolist()):
        steps._add_action(labels, log_time_ns, _Label(step, action, source, conf, blocked, _Header(_Stamp(s, ns))))
    return labels


_SOURCE_OF = {int(s): s for s in Source}
_ACTION_OF = {int(a): a for a in Action}


def _plain_labels(found: dict[str, np.ndarray]) -> bool:
    """Labels `read_labels` can take as they come: known sources and actions, no NO_ACTION."""
    return bool(np.isin(found["c"], list(_SOURCE_OF)).all() and np.isin(found["b"], list(_ACTION_OF)).all())


class _Stamp(NamedTuple):
    sec: int
    nanosec: int


class _Header(NamedTuple):
    stamp: _Stamp


class _Label(NamedTuple):
    """A NavAction's fields as `steps._add_action` reads them."""

    step: int
    action: int
    source: int
    confidence: float
    blocked: bool
    header: _Header
