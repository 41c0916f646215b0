"""Rows for rerun, sent in columns: the replay's fast path.

One `rec.log` call costs ~100 µs of Python and binding work; a chunk of a few
hundred rows costs about the same as one. The replayer adds rows here (entity,
kind, times, fields) and they leave as one chunk per entity and kind every
`max_rows` rows, or sooner when the buffered bytes pass `max_bytes` (so memory
stays bounded whatever the log length). The chunks are built in Arrow
(`rerun_arrow`, equal to what `send_columns` makes) and each call that sends
hands rerun all of its chunks at once.

`BUILDERS` are rerun's own archetype builders for the same rows: the Python
path's frames go through them, and the tests hold `rerun_arrow` to them. They
import the rerun SDK when first called, so the fast path never does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa

from . import blueprint as bp
from . import arrow as rerun_arrow
from .native import Recording


class Times(NamedTuple):
    """When a row happened: MCAP log time, and step and episode when known."""

    log_time_ns: int
    step: int | None = None
    episode: int | None = None


@dataclass
class _Rows:
    log_time_ns: list[int] = field(default_factory=list)
    step: list[int] = field(default_factory=list)
    episode: list[int] = field(default_factory=list)
    fields: dict[str, list[Any]] = field(default_factory=dict)


def _rr() -> Any:
    import rerun as rr

    return rr


def _image(f: dict[str, list[Any]]) -> Any:
    return _rr().EncodedImage.columns(blob=f["blob"], media_type=f["media_type"])


def _state(f: dict[str, list[Any]]) -> Any:
    return _rr().StateChange.columns(state=f["state"])


def _text(f: dict[str, list[Any]]) -> Any:
    return _rr().TextLog.columns(text=f["text"], level=f["level"])


def _marker(f: dict[str, list[Any]]) -> Any:
    """A dot with a label and a heading arrow per row (pose, goal, start)."""
    pos = np.asarray(f["position"], dtype=np.float32)
    colors = np.asarray(f["color"], dtype=np.uint8)
    radii = np.asarray(f["radius"], dtype=np.float32)
    rr = _rr()
    return [
        *rr.Points2D.columns(positions=pos, radii=radii, colors=colors, labels=f["label"]),
        *rr.Arrows2D.columns(
            origins=pos, vectors=np.asarray(f["vector"], dtype=np.float32), colors=colors, radii=radii / 5
        ),
    ]


def _strip(f: dict[str, list[Any]]) -> Any:
    """One strip per row, built as one Arrow array (rerun's converter takes
    ~1 ms per batch of strips given as a list of arrays)."""
    strips = f["strip"]
    offsets = np.zeros(len(strips) + 1, dtype=np.int32)
    np.cumsum([len(s) for s in strips], out=offsets[1:])
    rr = _rr()
    dtype = rr.components.LineStrip2DBatch._ARROW_DATATYPE
    flat = pa.array(np.concatenate(strips).astype(np.float32, copy=False).reshape(-1))
    points = pa.FixedSizeListArray.from_arrays(flat, type=dtype.value_type)
    batch = pa.ListArray.from_arrays(pa.array(offsets), points, type=dtype)
    return rr.LineStrips2D.columns(
        strips=batch, colors=np.asarray(f["color"], dtype=np.uint8), radii=np.asarray(f["radius"], dtype=np.float32)
    )


def _clear(f: dict[str, list[Any]]) -> Any:
    return _rr().Clear.columns(is_recursive=f["recursive"])


def _box(f: dict[str, list[Any]]) -> Any:
    return _rr().Boxes2D.columns(
        half_sizes=np.asarray(f["half_size"], dtype=np.float32),
        centers=np.asarray(f["center"], dtype=np.float32),
        colors=np.asarray(f["color"], dtype=np.uint8),
        radii=np.asarray(f["radius"], dtype=np.float32),
    )


def _scalar(f: dict[str, list[Any]]) -> Any:
    """One value per row: a telemetry axis over time (gyro, accelerometer)."""
    return _rr().Scalars.columns(scalars=np.asarray(f["value"], dtype=np.float64))


BUILDERS: dict[str, Callable[[dict[str, list[Any]]], Any]] = {
    "box": _box,
    "clear": _clear,
    "image": _image,
    "state": _state,
    "text": _text,
    "marker": _marker,
    "strip": _strip,
    "scalar": _scalar,
}


class ColumnBatcher:
    """Buffer rows per (entity, kind, which timelines) and send them as columns."""

    def __init__(self, rec: Recording, *, max_rows: int = 512, max_bytes: int = 4 << 20) -> None:
        self.rec = rec
        self.max_rows = max_rows
        self.max_bytes = max_bytes
        self._rows: dict[tuple[str, str, bool, bool], _Rows] = {}
        self._bytes = 0
        self.sent_rows = 0
        self._ready: list[Any] = []  # chunks built by `_send`, sent together by `_drain`

    def add(self, entity: str, kind: str, times: Times, *, nbytes: int = 0, **fields: Any) -> None:
        log_time_ns, step, episode = times
        key = (entity, kind, step is not None, episode is not None)
        rows = self._rows.get(key)
        if rows is None:
            rows = self._rows[key] = _Rows(fields={k: [] for k in fields})
        rows.log_time_ns.append(log_time_ns)
        if step is not None:
            rows.step.append(step)
        if episode is not None:
            rows.episode.append(episode)
        columns = rows.fields
        for k, v in fields.items():
            columns[k].append(v)
        if nbytes:
            self._bytes += nbytes
        if len(rows.log_time_ns) >= self.max_rows:
            self._send(key)
            self._drain()
        elif self._bytes >= self.max_bytes:
            self.flush()

    def rows_for(self, entity: str, kind: str, has_step: bool, has_episode: bool, names: tuple[str, ...]) -> _Rows:
        """The open rows of one key, for callers that append whole spans of rows
        at once (`rerun_spans`); `settle` then sends the keys that are full."""
        key = (entity, kind, has_step, has_episode)
        rows = self._rows.get(key)
        if rows is None:
            rows = self._rows[key] = _Rows(fields={k: [] for k in names})
        return rows

    def settle(self) -> None:
        """Send every key holding `max_rows` rows or more."""
        for key in [k for k, r in self._rows.items() if len(r.log_time_ns) >= self.max_rows]:
            self._send(key)
        self._drain()

    def flush(self) -> None:
        for key in list(self._rows):
            self._send(key)
        self._drain()
        self._bytes = 0

    def _drain(self) -> None:
        self.rec.send_chunks(self._ready)  # all of them in one call: one release of the GIL
        self._ready = []

    def _send(self, key: tuple[str, str, bool, bool]) -> None:
        rows = self._rows.pop(key, None)
        if rows is None or not rows.log_time_ns:
            return
        entity, kind, _, _ = key
        if kind in rerun_arrow.KINDS:  # the same columns, built in Arrow (see rerun_arrow)
            timelines = {bp.LOG_TIME: pa.array(rows.log_time_ns, pa.timestamp("ns"))}
            if rows.step:
                timelines[bp.STEP] = pa.array(rows.step, pa.int64())
            if rows.episode:
                timelines[bp.EPISODE] = pa.array(rows.episode, pa.int64())
            self._ready.append(rerun_arrow.chunk(entity, timelines, rerun_arrow.columns(kind, rows.fields)))
        else:
            rr = _rr()
            indexes = [
                rr.TimeColumn(
                    bp.LOG_TIME, timestamp=np.asarray(rows.log_time_ns, dtype=np.int64).astype("datetime64[ns]")
                )
            ]
            if rows.step:
                indexes.append(rr.TimeColumn(bp.STEP, sequence=np.asarray(rows.step, dtype=np.int64)))
            if rows.episode:
                indexes.append(rr.TimeColumn(bp.EPISODE, sequence=np.asarray(rows.episode, dtype=np.int64)))
            self.rec.sdk().send_columns(entity, indexes=indexes, columns=BUILDERS[kind](rows.fields))
        self.sent_rows += len(rows.log_time_ns)
        if kind == "image":
            self._bytes = max(0, self._bytes - sum(len(b) for b in rows.fields["blob"]))
