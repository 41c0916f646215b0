"""Camera frames straight from rerun's own MCAP reader: the replay's bulk path.

Frames are most of a log's bytes. Reading, peeking and re-sending each JPEG
from Python costs ~4x what `rerun mcap convert` spends on the whole log, so the
camera topics never reach Python as messages: rerun's Rust reader decodes them
into chunks of `EncodedImage` blobs, and per chunk (a dozen rows or more) we
only compute our timelines with numpy (`step` by nearest header stamp within
the tolerance, `episode` by log time), add the media type, move the chunk to
the camera's entity path and send it on. The JPEG bytes stay in Arrow buffers.
"""

from __future__ import annotations

import queue
import re
import threading
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ...schemas import topics
from ...schemas.messages import NS_PER_S
from . import blueprint as bp
from . import rows as rerun_rows
from .native import Recording, chunks_from_record_batch, mcap_reader

BLOB = "EncodedImage:blob"
MEDIA_TYPE = "EncodedImage:media_type"
#: rerun's ROS 2 image decoder needs its reflection layer to read the schema.
DECODERS = ("ros2_reflection", "ros2msg")
#: File bytes per scan of rerun's reader (see `FrameSource.slices`).
SLICE_BYTES = 4 << 20
#: Spans read ahead, each by its own thread (rerun's reader runs without the GIL).
PREFETCH = 1
#: Steps and episode records kept from earlier spans (the Python path keeps 256 steps).
KEEP_STEPS = 4096
KEEP_EPISODES = 16
#: Bounds for rerun's compaction of a span's chunks (a span is ~4 MiB: one chunk per entity).
COMPACT_BYTES = 64 << 20
COMPACT_ROWS = 1 << 20
#: Spans between waits for the file sink (bounds what waits to be written).
FLUSH_SPANS = 8


@dataclass
class StepClock:
    """The log's steps (header stamp -> index) and episode starts (log time ->
    index), as read by the Python pass, for placing frames on our timelines."""

    step_stamps: np.ndarray
    step_indexes: np.ndarray
    episode_times: np.ndarray
    episode_indexes: np.ndarray
    tol_ns: int

    @classmethod
    def from_arrays(
        cls, steps: list[tuple[np.ndarray, np.ndarray]], episodes: list[tuple[np.ndarray, np.ndarray]], tol_ns: int
    ) -> "StepClock":
        def cat(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
            if not parts:
                return np.zeros(0, np.int64), np.zeros(0, np.int64)
            a, b = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
            order = np.argsort(a, kind="stable")
            return a[order], b[order]

        (ss, si), (et, ei) = cat(steps), cat(episodes)
        return cls(ss, si, et, ei, tol_ns)

    @classmethod
    def build(cls, steps: Iterable[tuple[int, int]], episodes: Iterable[tuple[int, int]], tol_ns: int) -> "StepClock":
        s = np.asarray(list(steps), dtype=np.int64).reshape(-1, 2)
        e = np.asarray(list(episodes), dtype=np.int64).reshape(-1, 2)
        so = np.argsort(s[:, 0], kind="stable")
        eo = np.argsort(e[:, 0], kind="stable")
        return cls(s[so, 0], s[so, 1], e[eo, 0], e[eo, 1], tol_ns)

    def steps(self, stamps_ns: np.ndarray) -> np.ndarray:
        """Index of the step nearest each stamp within the tolerance, else -1
        (on a tie the later step, as the streaming path chooses)."""
        n = len(self.step_stamps)
        if n == 0:
            return np.full(len(stamps_ns), -1, dtype=np.int64)
        right = np.searchsorted(self.step_stamps, stamps_ns, side="left")
        hi = np.minimum(right, n - 1)
        lo = np.maximum(right - 1, 0)
        err_hi = np.abs(self.step_stamps[hi] - stamps_ns)
        err_lo = np.abs(stamps_ns - self.step_stamps[lo])
        # equal stamps: searchsorted(left) lands on the first; prefer the last of a run
        pick = np.where(err_hi <= err_lo, hi, lo)
        last = np.searchsorted(self.step_stamps, self.step_stamps[pick], side="right") - 1
        err = np.minimum(err_hi, err_lo)
        return np.where(err <= self.tol_ns, self.step_indexes[last], -1)

    def episodes(self, log_ns: np.ndarray) -> np.ndarray:
        """Index of the episode whose record came last at or before each log time, else -1."""
        if len(self.episode_times) == 0:
            return np.full(len(log_ns), -1, dtype=np.int64)
        at = np.searchsorted(self.episode_times, log_ns, side="right") - 1
        return np.where(at >= 0, self.episode_indexes[np.maximum(at, 0)], -1)


def _ns(col: pa.Array) -> np.ndarray:
    """A timestamp[ns] column as int64 nanoseconds (no copy, no pyarrow.compute)."""
    return np.asarray(col.to_numpy(zero_copy_only=False)).view(np.int64)


def _field(component: str, component_type: str) -> dict[bytes, bytes]:
    return {
        b"rerun:kind": b"data",
        b"rerun:archetype": b"rerun.archetypes.EncodedImage",
        b"rerun:component": component.encode(),
        b"rerun:component_type": component_type.encode(),
    }


_MEDIA_FIELD = pa.field(MEDIA_TYPE, pa.list_(pa.string()), metadata=_field(MEDIA_TYPE, "rerun.components.MediaType"))
_PNG = 0x89
_JPEG_ROWS: dict[int, pa.Array] = {}


def _media_types(blob: pa.ListArray) -> pa.Array:
    """`image/png` or `image/jpeg` per row, from each blob's first byte."""
    blobs = rerun_rows.flat(blob)  # one blob per row
    n = len(blobs)
    offsets = np.asarray(blobs.offsets)[:-1]
    values = np.asarray(blobs.values)
    png = values[offsets] == _PNG if len(values) else np.zeros(n, dtype=bool)
    if not png.any():
        if n not in _JPEG_ROWS:  # the common case: a cached column of n x ["image/jpeg"]
            _JPEG_ROWS[n] = pa.array([["image/jpeg"]] * n, type=pa.list_(pa.string()))
        return _JPEG_ROWS[n]
    return pa.array([["image/png" if p else "image/jpeg"] for p in png.tolist()], type=pa.list_(pa.string()))


def _rebuilt(
    log_ns: np.ndarray, stamps: np.ndarray, blob: pa.Array, blob_field: pa.Field, clock: StepClock, entity: str
) -> list[Any]:
    """Chunks on our entity path and timelines, split where a row has no step or episode."""
    steps = clock.steps(stamps)
    episodes = clock.episodes(log_ns)
    base = {bp.LOG_TIME: pa.array(log_ns.astype("datetime64[ns]")), BLOB: blob, MEDIA_TYPE: _media_types(blob)}
    fields = {bp.LOG_TIME: pa.field(bp.LOG_TIME, pa.timestamp("ns")), BLOB: blob_field, MEDIA_TYPE: _MEDIA_FIELD}
    has_step, has_episode = steps >= 0, episodes >= 0
    out: list[Any] = []
    for want_step in (True, False):
        for want_episode in (True, False):
            rows = (has_step == want_step) & (has_episode == want_episode)
            if not rows.any():
                continue
            cols, flds, index = dict(base), dict(fields), [bp.LOG_TIME]
            if want_step:
                cols[bp.STEP], flds[bp.STEP] = pa.array(steps), pa.field(bp.STEP, pa.int64())
                index.append(bp.STEP)
            if want_episode:
                cols[bp.EPISODE], flds[bp.EPISODE] = pa.array(episodes), pa.field(bp.EPISODE, pa.int64())
                index.append(bp.EPISODE)
            names = list(cols)
            rb = pa.RecordBatch.from_arrays([cols[n] for n in names], schema=pa.schema([flds[n] for n in names]))
            if not rows.all():
                rb = rb.filter(pa.array(rows))
            out.extend(chunks_from_record_batch(rb, index, entity))
    return out


@dataclass(frozen=True)
class FrameSource:
    """The image topics of one log that rerun's reader decodes, the log-time
    span they cover and whether episodes count (the `episode` timeline)."""

    log: Path
    topics: tuple[str, ...]
    first_ns: int
    last_ns: int
    with_episodes: bool = True
    recover: bool = False
    small: tuple[str, ...] = ()
    """Small topics whose chunks go to `FrameWorker.small` for the Python mapping."""

    def reader(self, start_ns: int, end_ns: int) -> Any:
        """Frames, `/step`, `/episode` and the small topics of [start_ns, end_ns) in one scan."""
        wanted = sorted({*self.topics, topics.STEP, *([topics.EPISODE] if self.with_episodes else []), *self.small})
        return mcap_reader(
            self.log,
            decoders=list(DECODERS),
            include_topic_regex=[f"^{re.escape(t)}$" for t in wanted],
            start_time_ns=start_ns,
            end_time_ns=end_ns,
            recover=self.recover,
        )

    def slices(self, window: dict[str, int]) -> list[tuple[int, int]]:
        """[start, end) log-time spans of about SLICE_BYTES of the file each.
        rerun's reader maps the file and decodes a scan ahead of its consumer;
        a fresh reader per span keeps memory flat in log length."""
        start = max(self.first_ns, window.get("start_ns", self.first_ns))
        end = min(self.last_ns + 1, window.get("end_ns", self.last_ns + 1))
        if end <= start:
            return []
        n = max(1, -(-self.log.stat().st_size // SLICE_BYTES))
        edges = [start + (end - start) * i // n for i in range(n)] + [end]
        return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def first_log_time(log: Path) -> int | None:
    """The log's first message log time by rerun's reader, None if it cannot tell."""
    try:
        first, _ = mcap_reader(log, decoders=list(DECODERS), include_topic_regex=["^$"]).time_bounds()
    except Exception:  # noqa: BLE001 - the caller reads the first message instead
        return None
    return int(first)


def open_frames(
    log: Path,
    image_topics: Iterable[str],
    *,
    small: Iterable[str] = (),
    with_episodes: bool = True,
    recover: bool = False,
) -> FrameSource | None:
    """These image (and small) topics for rerun's reader; None when there are
    none or it cannot open the log (the caller then reads them in Python)."""
    wanted = tuple(image_topics)
    small = tuple(small)
    if not wanted and not small:
        return None
    try:
        first, last = mcap_reader(
            log, decoders=list(DECODERS), include_topic_regex=["^$"], recover=recover
        ).time_bounds()
    except Exception:  # noqa: BLE001 - whatever rerun's reader refuses, the Python path reads
        return None
    return FrameSource(log, wanted, int(first), int(last), with_episodes, recover, small)


class _Clock:
    """The recent steps and episode records: what frames of this and later
    spans can still land on (the Python path keeps RECENT_STEPS steps)."""

    def __init__(self, tol_ns: int) -> None:
        self.tol_ns = tol_ns
        self.steps: list[tuple[np.ndarray, np.ndarray]] = []
        self.episodes: list[tuple[np.ndarray, np.ndarray]] = []
        self.added = 0  # steps since the last snapshot

    def add(self, topic: str, batch: pa.RecordBatch) -> None:
        if topic == topics.STEP and (msgs := rerun_rows.message_struct(batch, topics.STEP_TYPE)) is not None:
            stamp = msgs.field("header").field("stamp")
            ns = stamp.field("sec").to_numpy().astype(np.int64) * NS_PER_S + stamp.field("nanosec").to_numpy().astype(
                np.int64
            )
            self.steps.append((ns, msgs.field("index").to_numpy().astype(np.int64)))
            self.added += len(ns)
        elif topic == topics.EPISODE and (msgs := rerun_rows.message_struct(batch, topics.EPISODE_TYPE)) is not None:
            self.episodes.append(
                (_ns(batch.column("message_log_time")), msgs.field("index").to_numpy().astype(np.int64))
            )

    def snapshot(self) -> StepClock:
        """Everything read so far, as a clock; then forget all but the newest
        (so a span costs the same however long the log)."""
        clock = StepClock.from_arrays(self.steps, self.episodes, self.tol_ns)
        keep, self.added = max(KEEP_STEPS, self.added), 0
        self.steps = [(clock.step_stamps[-keep:], clock.step_indexes[-keep:])] if len(clock.step_stamps) else []
        self.episodes = (
            [(clock.episode_times[-KEEP_EPISODES:], clock.episode_indexes[-KEEP_EPISODES:])]
            if len(clock.episode_times)
            else []
        )
        return clock


def stream_frames(
    rec: Recording,
    source: FrameSource,
    entities: dict[str, tuple[str, str]],
    window: dict[str, int],
    tol_ns: int,
    stats: Any,
    bar: Any = None,
    small: Callable[[list[tuple[str, pa.RecordBatch]]], None] | None = None,
) -> None:
    """Send the frames of `source` in `window` to our entities (topic -> (camera, entity path)).

    A frame waits for the steps up to twice the tolerance after it in log
    time (the delay the Python path allows), so frames near the end of a span
    go out with the next one.
    """
    by_path = {"/" + t.strip("/"): ce for t, ce in entities.items()}
    clock = _Clock(tol_ns)
    small_topics = set(source.small) if small is not None else set()
    delay_ns = 2 * tol_ns
    carry: list[tuple[str, pa.RecordBatch]] = []
    spans = source.slices(window)
    # a reader per span, PREFETCH spans ahead: rerun decodes the MCAP chunks
    # without the GIL; the pool thread merges each topic's pieces (`_collect`)
    with ThreadPoolExecutor(max_workers=PREFETCH, thread_name_prefix="legnav-replay-read") as pool:
        ahead = [pool.submit(_collect, source, a, b) for a, b in spans[:PREFETCH]]
        for k, (start, end) in enumerate(spans):
            done = ahead.pop(0)
            if k + PREFETCH < len(spans):
                ahead.append(pool.submit(_collect, source, *spans[k + PREFETCH]))
            carry = _span(
                rec,
                done.result(),
                k + 1 == len(spans),
                end,
                carry,
                by_path,
                clock,
                small_topics,
                delay_ns,
                stats,
                bar,
                small,
            )
            del done
            if k % FLUSH_SPANS == FLUSH_SPANS - 1:
                rec.flush()  # the file sink's queue is unbounded: let it catch up now and then


def _collect(source: FrameSource, start: int, end: int) -> list[tuple[str, pa.RecordBatch]]:
    """The span's chunks as record batches, about one per entity.

    rerun's reader yields a chunk per topic per MCAP chunk (~12 frames: ~6 600
    on a 10 000-step log), and each `to_record_batch` costs ~40 µs of Python
    whatever its size. Collected into a store first (rerun's insert-time
    compaction, in Rust, no extra passes), a span comes out as a few large
    chunks: half the CPU of converting every small one and concatenating the
    batches here (0.57 vs 1.0-1.4 s on that log).
    """
    store = (
        source.reader(start, end)
        .stream(start_time_ns=None, end_time_ns=None)
        .collect(max_bytes=COMPACT_BYTES, max_rows=COMPACT_ROWS, max_rows_if_unsorted=COMPACT_ROWS)
    )
    return [(chunk.entity_path, chunk.to_record_batch()) for chunk in store.stream().to_chunks() if not chunk.is_static]


def _span(
    rec: Recording,
    store: list[tuple[str, pa.RecordBatch]],
    last: bool,
    end: int,
    carry: list[tuple[str, pa.RecordBatch]],
    by_path: dict[str, tuple[str, str]],
    clock: "_Clock",
    small_topics: set[str],
    delay_ns: int,
    stats: Any,
    bar: Any,
    small: Callable[[list[tuple[str, pa.RecordBatch]]], None] | None,
) -> list[tuple[str, pa.RecordBatch]]:
    """One span: hand over the small topics, send the frames whose steps are known;
    returns the frames that wait for the next span."""
    images: list[tuple[str, pa.RecordBatch]] = []
    smalls: list[tuple[str, pa.RecordBatch]] = []
    for path, batch in store:
        if path in small_topics:
            smalls.append((path, batch))
            if path in (topics.STEP, topics.EPISODE):
                clock.add(path, batch)
        elif path in (topics.STEP, topics.EPISODE):
            clock.add(path, batch)
        elif path in by_path:
            if BLOB in batch.schema.names and "message_log_time" in batch.schema.names:
                images.append((path, batch))
    del store  # the span's decoded data goes as soon as it is sent
    if small is not None:
        small(smalls)
    now = clock.snapshot()
    ready_before = None if last else end - delay_ns
    next_carry: list[tuple[str, pa.RecordBatch]] = []
    chunks: list[Any] = []
    for path, batch in carry + images:
        log_ns = _ns(batch.column("message_log_time"))
        order = np.argsort(log_ns, kind="stable")  # merged pieces of a topic may hold rows out of order
        if (np.diff(order) != 1).any():
            batch, log_ns = batch.take(pa.array(order)), log_ns[order]
        if ready_before is not None:
            cut = int(np.searchsorted(log_ns, ready_before, side="left"))
            if cut < len(log_ns):
                next_carry.append((path, batch.slice(cut)))
                batch, log_ns = batch.slice(0, cut), log_ns[:cut]
            if cut == 0:
                continue
        chunks.extend(_frames(batch, log_ns, by_path[path], now, stats, bar))
    if chunks:
        rec.send_chunks(chunks)  # the span's frames in one call (one GIL release)
    return next_carry


def _frames(
    batch: pa.RecordBatch, log_ns: np.ndarray, target: tuple[str, str], clock: StepClock, stats: Any, bar: Any
) -> list[Any]:
    """One camera's frames as chunks on its entity and our timelines (counted as sent)."""
    camera, entity = target
    stamp_col = "ros2_timestamp" if "ros2_timestamp" in batch.schema.names else "message_log_time"
    blob_i = batch.schema.get_field_index(BLOB)
    out = _rebuilt(
        log_ns, _ns(batch.column(stamp_col)), batch.column(blob_i), batch.schema.field(blob_i), clock, entity
    )
    n = batch.num_rows
    stats.frames[camera] = stats.frames.get(camera, 0) + n
    stats.messages += n
    if bar is not None:
        bar.update(n)
    return out


class FrameWorker(threading.Thread):
    """Sends the frames on its own thread: rerun's reader and encoder do the
    work in Rust with the GIL released, beside the Python mapping of the
    small topics, whose chunks (when the source has any) it hands over span by
    span through `spans()`. Counts its own stats; `finish` merges them."""

    def __init__(
        self,
        rec: Recording,
        source: FrameSource,
        entities: dict[str, tuple[str, str]],
        window: dict[str, int],
        *,
        tol_ns: int,
        bar: Any = None,
    ) -> None:
        super().__init__(name="legnav-replay-frames", daemon=True)
        self.args = (rec, source, entities, window, tol_ns)
        self.bar = bar
        self.frames: dict[str, int] = {}
        self.messages = 0
        self.error: BaseException | None = None
        self.fused = bool(source.small)
        self._queue: queue.Queue[list[tuple[str, pa.RecordBatch]] | None] = queue.Queue(maxsize=3)
        self._cancelled = threading.Event()

    def run(self) -> None:
        try:
            stream_frames(*self.args, self, self.bar, self._put if self.fused else None)
        except BaseException as e:  # noqa: BLE001 - re-raised on the caller's thread
            self.error = e
        finally:
            if self.fused:
                self._put(None)

    def _put(self, item: list[tuple[str, pa.RecordBatch]] | None) -> None:
        while not self._cancelled.is_set():
            try:
                self._queue.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def spans(self) -> Iterator[list[tuple[str, pa.RecordBatch]]]:
        """The small topics' chunks, one list per span, in log-time order of spans."""
        while (item := self._queue.get()) is not None:
            yield item

    def cancel(self) -> None:
        self._cancelled.set()

    def finish(self, stats: Any) -> None:
        self.join()
        if self.error is not None:
            raise self.error
        for camera, n in self.frames.items():
            stats.frames[camera] = stats.frames.get(camera, 0) + n
        stats.messages += self.messages
