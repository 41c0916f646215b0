"""LogWriter: the one way legnav writes a log.

ros2-profile MCAP (`ros2msg` schemas from `legnav.schemas`, `cdr` messages), zstd
chunks closed at `chunk_size_bytes` or after `flush_period_s`, whichever comes
first, and pushed to the OS at once: a killed process loses at most the open
chunk, and `legnav recover` rewrites the rest. Safe to call from several threads.

A write that fails (a full disk) stops the writer where it is: the file keeps
every chunk handed over before, as a log cut short that `legnav recover` reads,
and every later call raises the one LogError that names the file.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO, Callable

from mcap.writer import CompressionType, IndexType, Writer

from ..errors import LogError
from ..outputs import write_error
from ..schemas import RECORD_NAME, LogMetadata, schema_text, serialize, topics
from ..schemas.cdr import encode_compressed_image

PROFILE = "ros2"
LIBRARY = "legnav"
#: Summary groups legnav writes: no attachment index (legnav writes no attachments,
#: and an empty group of it is flagged by mcap doctors as an offset without a group).
INDEX_TYPES = IndexType.ALL & ~IndexType.ATTACHMENT


def finish(writer: Writer) -> None:
    """`writer.finish()` without an empty metadata-index group (a file that copied no
    metadata record, as `recover` of another tool's file does): mcap's Writer writes
    a group per index type, and doctors flag an empty one."""
    if not getattr(writer, "_Writer__metadata_indexes", True):
        writer._Writer__index_types &= ~IndexType.METADATA  # type: ignore[attr-defined]
    writer.finish()


class LogWriter:
    """Write one MCAP log. Use as a context manager, or call `close()`.

    >>> with LogWriter("walk.mcap", LogMetadata(kind="human")) as log:
    ...     log.write("/step", messages.step(t_ns, 0), log_time_ns=t_ns)
    """

    def __init__(
        self,
        path: str | Path,
        metadata: LogMetadata,
        *,
        chunk_size_bytes: int = 256 * 1024,
        flush_period_s: float = 1.0,
        overwrite: bool = False,
        on_flush: Callable[[int], None] | None = None,
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise LogError(self.path, "already exists (refusing to overwrite a recording)")
        if chunk_size_bytes <= 0 or flush_period_s <= 0:
            raise ValueError("chunk_size_bytes and flush_period_s must be positive")
        self.metadata = metadata
        self._chunk_size = chunk_size_bytes
        self._flush_period_s = flush_period_s
        self._on_flush = on_flush
        self._lock = threading.Lock()
        self._closed = False
        self._failed: LogError | None = None
        self._unreported = False
        self._stop = threading.Event()
        self._channels: dict[str, int] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._image_topics: dict[str, str] = {}
        self._open_bytes = 0
        self._open_since = 0.0
        self.messages_written = 0
        self.messages_flushed = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: BinaryIO = open(self.path, "wb")
        except OSError as e:
            raise write_error(self.path, e, "cannot create") from None
        # We close chunks ourselves (size or age), so the library never does.
        self._mcap = Writer(self._file, chunk_size=1 << 62, compression=CompressionType.ZSTD, index_types=INDEX_TYPES)
        try:
            self._mcap.start(profile=PROFILE, library=f"{LIBRARY} {metadata.software_version}")
            self._mcap.add_metadata(RECORD_NAME, metadata.to_record())
            self._file.flush()
        except OSError as e:
            raise self._fail(e, reported=True) from None
        self._flusher = threading.Thread(target=self._flush_loop, name="legnav-log-flush", daemon=True)
        self._flusher.start()

    # -- writing -------------------------------------------------------------

    def write(self, topic: str, msg: Any, *, log_time_ns: int | None = None, typename: str | None = None) -> None:
        """Serialise `msg` (a legnav.schemas message) and append it on `topic`."""
        typename = typename or topics.topic_type(topic)
        self.write_raw(topic, serialize(msg, typename), log_time_ns=log_time_ns, typename=typename)

    def write_image(
        self,
        camera: str,
        stamp_ns: int,
        jpeg: bytes,
        *,
        frame_id: str = "",
        fmt: str = "jpeg",
        log_time_ns: int | None = None,
    ) -> None:
        """Append one camera frame (CompressedImage) on the camera's topic; the fast
        path every camera source uses (no message object is built)."""
        topic = self._image_topics.get(camera) or self._image_topics.setdefault(camera, topics.image_topic(camera))
        data = encode_compressed_image(int(stamp_ns), jpeg, frame_id or camera, fmt)
        self.write_raw(
            topic, data, log_time_ns=stamp_ns if log_time_ns is None else log_time_ns, typename=topics.IMAGE_TYPE
        )

    def write_raw(
        self, topic: str, data: bytes, *, log_time_ns: int | None = None, typename: str | None = None
    ) -> None:
        """Append pre-serialised CDR bytes on `topic`."""
        t_ns = time.time_ns() if log_time_ns is None else int(log_time_ns)
        with self._lock:
            if self._failed is not None:
                raise self._failed
            if self._closed:
                raise LogError(self.path, "write after close")
            try:
                channel_id = self._channels.get(topic)
                if channel_id is None:
                    channel_id = self._register(topic, typename or topics.topic_type(topic))
                seq = self._sequence[channel_id]
                self._sequence[channel_id] = seq + 1
                self._mcap.add_message(channel_id, t_ns, data, t_ns, seq)
                if not self._open_bytes:
                    self._open_since = time.monotonic()
                self._open_bytes += len(data) + 31  # message record overhead
                self.messages_written += 1
                if self._open_bytes >= self._chunk_size:
                    self._flush_locked()
            except OSError as e:
                raise self._fail(e, reported=True) from None

    def _register(self, topic: str, typename: str) -> int:
        schema_id = self._schemas.get(typename)
        if schema_id is None:
            schema_id = self._mcap.register_schema(typename, "ros2msg", schema_text(typename))
            self._schemas[typename] = schema_id
        channel_id = self._mcap.register_channel(topic, "cdr", schema_id)
        self._channels[topic] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    # -- durability ----------------------------------------------------------

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS now."""
        with self._lock:
            if self._failed is not None:
                raise self._failed
            if not self._closed:
                try:
                    self._flush_locked()
                except OSError as e:
                    raise self._fail(e, reported=True) from None

    def _flush_locked(self) -> None:
        if self._open_bytes == 0:
            return
        self._mcap.flush()  # finalises the chunk and flushes the file
        self._open_bytes = 0
        self.messages_flushed = self.messages_written
        if self._on_flush is not None:
            self._on_flush(self.messages_flushed)

    def _flush_loop(self) -> None:
        tick = min(0.25, self._flush_period_s / 4)
        while not self._stop.wait(tick):
            with self._lock:
                if self._closed or self._failed is not None:
                    return
                if self._open_bytes and time.monotonic() - self._open_since >= self._flush_period_s:
                    try:
                        self._flush_locked()
                    except OSError as e:  # the next write or close() reports it
                        self._fail(e, reported=False)
                        return

    def _fail(self, e: OSError, *, reported: bool) -> LogError:
        """Stop writing for good after a failed write; the file keeps what reached it.
        Returns the error; close() raises it unless a write already did."""
        self._failed = write_error(self.path, e, f"cannot write after {self.messages_flushed} messages")
        self._unreported = not reported
        self._closed = True
        try:
            self._file.close()  # the buffer that did not fit is dropped with it
        except OSError:
            pass
        self._stop.set()
        return self._failed

    # -- closing -------------------------------------------------------------

    def close(self) -> None:
        """Write the summary and index; the log is then complete. Idempotent."""
        failed = None
        with self._lock:
            if self._failed is None and not self._closed:
                self._closed = True
                try:
                    self._mcap.finish()
                    self._file.flush()
                    os.fsync(self._file.fileno())
                    self._file.close()
                    self.messages_flushed = self.messages_written
                except OSError as e:
                    self._fail(e, reported=False)
            if self._unreported:
                failed, self._unreported = self._failed, False
        self._stop.set()
        if threading.current_thread() is not self._flusher:
            self._flusher.join(timeout=2.0)
        if failed is not None:
            raise failed

    def abandon(self) -> None:
        """Stop without finishing the file (its owner deletes it). Idempotent."""
        with self._lock:
            self._unreported = False
            if not self._closed:
                self._closed = True
                try:
                    self._file.close()
                except OSError:
                    pass
        self._stop.set()
        if threading.current_thread() is not self._flusher:
            self._flusher.join(timeout=2.0)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def failed(self) -> LogError | None:
        """The error that stopped the writer (a full disk), if one did."""
        return self._failed

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
