"""The small topics (`/step`, `/pose`, `/action`, `/episode`) from rerun's
reader, as the rows `LogStreamer` maps.

Python's MCAP reader parses every record of a chunk, frames included, to find
the few small messages (~1.4 s of a 10 000-step log); rerun's reflection
decoder hands them over as Arrow columns from the same scan that decodes the
frames. Here each column becomes the `cdr_peek` tuples the Python path makes,
in log-time order.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..schemas import Outcome, Source, topics
from ..schemas.messages import NS_PER_S
from . import cdr_peek, steps
from .steps import ActionRecord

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


def message_struct(batch: pa.RecordBatch, typename: str) -> pa.StructArray | None:
    """The reflection decoder's `<pkg>.msg.<Type>:message` column, one struct per row."""
    name = typename.replace("/", ".") + ":message"
    if name not in batch.schema.names:
        return None
    return batch.column(name).flatten()


def _stamps(msgs: pa.StructArray) -> np.ndarray:
    stamp = msgs.field("header").field("stamp")
    return stamp.field("sec").to_numpy().astype(np.int64) * NS_PER_S + stamp.field("nanosec").to_numpy().astype(np.int64)


def _log_ns(batch: pa.RecordBatch) -> np.ndarray:
    return np.asarray(batch.column("message_log_time").to_numpy(zero_copy_only=False)).view(np.int64)


def rows(topic: str, batch: pa.RecordBatch) -> list[Row] | None:
    """The rows of one chunk of a small topic; None when the reflection
    decoder could not read its messages (the caller counts them as skipped)."""
    typename = TYPES[topic]
    log_ns = _log_ns(batch).tolist()
    if topic == topics.POSE and _POSES in batch.schema.names:
        return _poses(batch, log_ns, typename)
    msgs = message_struct(batch, typename)
    if msgs is None or msgs.null_count:
        return None
    if topic == topics.STEP:
        rank = _RANK[topic]
        payloads: list[Any] = list(map(cdr_peek.StepPeek, _stamps(msgs).tolist(), msgs.field("index").to_numpy().tolist()))
        return [(t, rank, topic, typename, p) for t, p in zip(log_ns, payloads)]
    if topic == topics.POSE:
        pose = msgs.field("pose")
        pos, q = pose.field("position"), pose.field("orientation")
        qx, qy, qz, qw = (q.field(c).to_numpy() for c in "xyzw")
        yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        payloads = list(map(cdr_peek.PosePeek, _stamps(msgs).tolist(), pos.field("x").to_numpy().tolist(), pos.field("y").to_numpy().tolist(), yaw.tolist()))
        rank = _RANK[topic]
        return [(t, rank, topic, typename, p) for t, p in zip(log_ns, payloads)]
    if topic == topics.ACTION:
        cols = [msgs.field(f).to_numpy(zero_copy_only=False).tolist() for f in ("step", "action", "source", "confidence", "blocked")]
        payloads = list(map(cdr_peek.ActionPeek, _stamps(msgs).tolist(), *cols))
        rank = _RANK[topic]
        return [(t, rank, topic, typename, p) for t, p in zip(log_ns, payloads)]
    out: list[Row] = []
    for t, values in zip(log_ns, msgs.to_pylist()):
        msg = Fields(values)
        out.append((t, _EPISODE_START if msg.outcome == Outcome.RUNNING.value else _EPISODE_END, topic, typename, msg))
    return out


_POSES = "InstancePoses3D:translations"


def _poses(batch: pa.RecordBatch, log_ns: list[int], typename: str) -> list[Row] | None:
    """PoseStamped as rerun's ROS 2 decoder gives it: a pose per row (float32,
    which is what the map is drawn in anyway), the header stamp as a timeline."""
    if "ros2_timestamp" not in batch.schema.names or "InstancePoses3D:quaternions" not in batch.schema.names:
        return None
    xyz, quat = batch.column(_POSES), batch.column("InstancePoses3D:quaternions")
    if xyz.null_count or quat.null_count or len(xyz.flatten()) != len(xyz) or len(quat.flatten()) != len(quat):
        return None
    p = np.asarray(xyz.flatten().flatten().to_numpy(), dtype=np.float64).reshape(-1, 3)
    q = np.asarray(quat.flatten().flatten().to_numpy(), dtype=np.float64).reshape(-1, 4)
    qx, qy, qz, qw = q.T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    stamps = np.asarray(batch.column("ros2_timestamp").to_numpy(zero_copy_only=False)).view(np.int64)
    payloads = map(cdr_peek.PosePeek, stamps.tolist(), p[:, 0].tolist(), p[:, 1].tolist(), yaw.tolist())
    rank = _RANK[topics.POSE]
    return [(t, rank, topics.POSE, typename, v) for t, v in zip(log_ns, payloads)]


def in_log_order(chunks: list[list[Row]]) -> list[Row]:
    """One span's rows in log-time order, ties in the writers' order."""
    merged = [r for rows_ in chunks for r in rows_]
    merged.sort(key=lambda r: (r[0], r[1]))  # stable: a topic's own order stays
    return merged


def read_labels(sidecar: Path) -> dict[int, dict[Source, ActionRecord]]:
    """`steps.read_labels` of a labels sidecar, read by rerun's reflection
    decoder (rosbags' decoder costs ~50 µs a label); the same rules apply
    (`steps._add_action`: newest label per step and source, NO_ACTION retracts).
    Falls back to `steps.read_labels` when rerun's reader cannot read the file."""
    from rerun.chunk import McapReader

    try:
        chunks = list(McapReader(sidecar, decoders=["ros2_reflection"], include_topic_regex=[f"^{re.escape(topics.ACTION)}$"]).stream())
    except Exception:  # noqa: BLE001 - a sidecar rerun cannot read: ours can
        return steps.read_labels(sidecar)
    found: list[tuple[int, dict[str, Any]]] = []
    for chunk in chunks:
        if chunk.is_static or chunk.entity_path != topics.ACTION:
            continue
        batch = chunk.to_record_batch()
        msgs = message_struct(batch, topics.ACTION_TYPE)
        if msgs is None or msgs.null_count:
            return steps.read_labels(sidecar)
        found.extend(zip(_log_ns(batch).tolist(), msgs.to_pylist()))
    found.sort(key=lambda r: r[0])
    labels: dict[int, dict[Source, ActionRecord]] = {}
    for log_time_ns, values in found:
        steps._add_action(labels, log_time_ns, Fields(values))
    return labels
