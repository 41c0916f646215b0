"""LogReader: open one MCAP log (legnav's or any ros2 MCAP) and read it.

A complete log is read through its index, in log-time order. A log without a
summary (a recorder that was killed) is read linearly up to the break, with a
warning; `legnav recover` turns it back into a complete log.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ..errors import LogError, NotALogError, SchemaError
from ..schemas import RECORD_NAME, LogMetadata, schema_text, typestore

log = logging.getLogger("legnav")

MCAP_MAGIC = b"\x89MCAP0\r\n"


def check_log_file(path: str | Path) -> Path:
    """Raise NotALogError naming the problem unless `path` starts like an MCAP file."""
    path = Path(path)
    if not path.exists():
        raise NotALogError(path, "no such file or directory")
    if path.is_dir():
        raise NotALogError(path, "is a directory, not an MCAP file")
    try:
        with open(path, "rb") as f:
            head = f.read(16)
    except OSError as e:
        raise NotALogError(path, f"cannot read: {e.strerror}") from None
    if not head:
        raise NotALogError(path, "empty file (0 bytes)")
    if head.startswith(MCAP_MAGIC):
        return path
    raise NotALogError(path, f"not an MCAP file ({_sniff(head)})")


def _sniff(head: bytes) -> str:
    if head.startswith(b"\x89PNG"):
        return "looks like a PNG image"
    if head.startswith(b"\xff\xd8\xff"):
        return "looks like a JPEG image"
    if head.startswith(b"#ROSBAG"):
        return "looks like a ROS 1 bag; use `legnav convert`"
    if head.startswith(b"SQLite format 3"):
        return "looks like a ROS 2 sqlite3 bag; use `legnav convert`"
    if len(head) < len(MCAP_MAGIC) and MCAP_MAGIC.startswith(head):
        return "ends inside the MCAP magic"
    try:
        head.decode("utf-8")
        return "looks like text"
    except UnicodeDecodeError:
        return "invalid magic bytes"


@dataclass(frozen=True)
class LogMessage:
    """One message of a log, not yet decoded."""

    log: Path
    topic: str
    typename: str
    log_time_ns: int
    data: bytes
    sequence: int = 0


class _ForeignTypes:
    """Decodes types legnav does not know, from the ros2msg text in the log (with
    `with_legnav=False`: legnav types as an older log defines them)."""

    _SPLIT = re.compile(r"^={3,}\s*$", re.M)

    def __init__(self, with_legnav: bool = True) -> None:
        self._store: Any = None
        self._with_legnav = with_legnav
        self.failed: dict[str, str] = {}

    def register(self, typename: str, schema: Schema) -> bool:
        if typename in self.failed:
            return False
        if self._store is None:
            self._store = get_typestore(Stores.ROS2_HUMBLE)
            if self._with_legnav:
                self._store.register(dict(typestore().fielddefs))
        try:
            text = schema.data.decode()
            parts = self._SPLIT.split(text)
            types = dict(get_types_from_msg(parts[0], typename))
            for part in parts[1:]:
                part = part.strip("\n")
                first, _, body = part.partition("\n")
                if not first.startswith("MSG: "):
                    raise ValueError(f"dependency section starts with {first!r}")
                types.update(get_types_from_msg(body, first[5:].strip()))
            self._store.register(types)
            self._store.get_msgdef(typename)  # fails if a field type does not resolve
            return True
        except Exception as e:  # rosbags raises several types for bad definitions
            self.failed[typename] = f"cannot parse its ros2msg schema: {e}"
            return False

    def decode(self, data: bytes, typename: str) -> Any:
        return self._store.deserialize_cdr(data, typename)


class LogReader:
    """Read one log. Use as a context manager.

    >>> with LogReader("walk.mcap") as log:
    ...     for m, msg in log.decoded(["/step"]):
    ...         print(msg.index)
    """

    def __init__(self, path: str | Path) -> None:
        self.path = check_log_file(path)
        self._file: IO[bytes] = open(self.path, "rb")
        self.truncated = False
        self.truncated_reason = ""
        self.readable_messages: int | None = None
        """Messages before the break of a truncated log (counted while opening it); None for a whole log."""
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._metadata: dict[str, dict[str, str]] = {}
        self._foreign = _ForeignTypes()
        self._older = _ForeignTypes(with_legnav=False)
        self._is_older: dict[str, bool] = {}
        self._decodable: dict[str, bool] = {}
        self._summary: Any = None
        self._seeking: SeekingReader | None = None  # parses the summary once for all reads
        self._stats: dict[int, int] | None = None
        try:
            seeking = self._seeking = SeekingReader(self._file)
            self._summary = seeking.get_summary()
        except (McapError, EOFError, OSError, ValueError, AssertionError):
            self.truncated = True
            self.truncated_reason = "no valid footer: the writer did not finish"
        if self._summary is not None:
            self._schemas = dict(self._summary.schemas)
            self._channels = dict(self._summary.channels)
            if self._summary.statistics is not None:
                self._stats = dict(self._summary.statistics.channel_message_counts)
            try:
                for md in seeking.iter_metadata():  # the same reader: its summary is parsed once
                    self._metadata[md.name] = dict(md.metadata)
            except (McapError, EOFError, ValueError):
                pass
        else:
            # No summary: scan once for schemas, channels and metadata (and count the messages).
            self.readable_messages = 0
            for _ in self._scan(want_messages=False):
                pass
        if self.truncated and self.readable_messages != 0:  # (none readable: the command that needs one says so)
            log.warning(
                "%s: truncated (%s); reading up to the break. `legnav recover` rewrites it.",
                self.path,
                self.truncated_reason,
            )

    # -- what the log holds --------------------------------------------------

    @property
    def metadata(self) -> LogMetadata | None:
        """The `legnav` record, or None for logs from other tools."""
        rec = self._metadata.get(RECORD_NAME)
        if rec is None:
            return None
        try:
            return LogMetadata.from_record(rec)
        except ValueError as e:
            raise LogError(self.path, f"bad legnav metadata: {e}") from None

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        return dict(self._metadata)

    def topics(self) -> dict[str, str]:
        """topic -> message type name, for every channel in the log."""
        out = {}
        for ch in self._channels.values():
            schema = self._schemas.get(ch.schema_id)
            out[ch.topic] = schema.name if schema else ""
        return dict(sorted(out.items()))

    def message_counts(self) -> dict[str, int] | None:
        """topic -> count from the summary statistics (None if there are none)."""
        if self._stats is None:
            return None
        counts: dict[str, int] = {}
        for cid, n in self._stats.items():
            ch = self._channels.get(cid)
            if ch is not None:
                counts[ch.topic] = counts.get(ch.topic, 0) + n
        return counts

    def why_empty(self) -> str | None:
        """Why this log has no message to read ("breaks off before its first whole message
        (...)", "holds no messages"), or None when it has one. Commands that keep nothing
        from every input say it and fail; from one input of several, warn and go on."""
        if self.truncated:
            if self.readable_messages == 0:
                return f"breaks off before its first whole message ({self.truncated_reason})"
            return None
        counts = self.message_counts()
        return "holds no messages" if counts is not None and not any(counts.values()) else None

    def undecodable(self) -> dict[str, str]:
        """type name -> why it cannot be decoded, for the types in this log."""
        out = {}
        for name in set(self.topics().values()):
            if not self.can_decode(name):
                out[name or "(no schema)"] = self._foreign.failed.get(name, "no schema in the log")
        return out

    def foreign_typestore(self) -> Any:
        """The rosbags typestore holding the types decoded from this log's own
        schemas (with legnav's and ROS 2's), for writing them elsewhere; None if none."""
        return self._foreign._store

    def typestore_of(self, typename: str) -> Any:
        """The rosbags typestore that defines `typename` as this log does, for writing its
        messages elsewhere: legnav's, or the log's own older or foreign definition."""
        if typename in typestore().fielddefs:
            return self._older._store if self._older_definition(typename) else typestore()
        return self.foreign_typestore()

    def can_decode(self, typename: str) -> bool:
        if typename in self._decodable:
            return self._decodable[typename]
        ok = False
        if typename in typestore().fielddefs:
            ok = True
        else:
            schema = next((s for s in self._schemas.values() if s.name == typename), None)
            if schema is not None and schema.encoding == "ros2msg":
                ok = self._foreign.register(typename, schema)
            elif schema is not None:
                self._foreign.failed[typename] = f"schema encoding {schema.encoding!r} is not ros2msg"
        self._decodable[typename] = ok
        return ok

    # -- messages ------------------------------------------------------------

    def messages(
        self,
        topics: Iterable[str] | None = None,
        *,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogMessage]:
        """Messages on `topics` (all if None) with start_ns <= log time < end_ns,
        in log-time order (file order for a truncated log)."""
        wanted = None if topics is None else set(topics)
        if self._summary is not None and self._summary.chunk_indexes:
            self._file.seek(0)
            reader = self._seeking or SeekingReader(self._file)
            try:
                for schema, channel, msg in reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted),
                    starting_at=start_ns,
                    ending_before=end_ns,
                    log_time_order=True,
                ):
                    yield self._wrap(schema, channel, msg)
            except (McapError, EOFError, ValueError) as e:
                raise LogError(self.path, f"corrupt chunk: {e}") from None
            return
        for schema, channel, msg in self._scan(want_messages=True):
            if wanted is not None and channel.topic not in wanted:
                continue
            if start_ns is not None and msg.log_time < start_ns:
                continue
            if end_ns is not None and msg.log_time >= end_ns:
                continue
            yield self._wrap(schema, channel, msg)

    def decoded(self, topics: Iterable[str] | None = None, **window: int | None) -> Iterator[tuple[LogMessage, Any]]:
        """(message, decoded message) pairs; undecodable types are skipped."""
        for m in self.messages(topics, **window):
            if self.can_decode(m.typename):
                yield m, self.decode(m)

    def _older_definition(self, typename: str) -> bool:
        """Whether this log defines a legnav type otherwise than this legnav does (a log of an
        earlier link protocol: RobotStatus has one field more from protocol 2 on): such messages
        are decoded by the log's own definition."""
        older = self._is_older.get(typename)
        if older is None:
            schema = next((s for s in self._schemas.values() if s.name == typename), None)
            older = (
                schema is not None
                and schema.encoding == "ros2msg"
                and schema.data != schema_text(typename)
                and self._older.register(typename, schema)
            )
            self._is_older[typename] = older
        return older

    def decode(self, m: LogMessage) -> Any:
        try:
            if m.typename in typestore().fielddefs:
                if self._older_definition(m.typename):
                    return self._older.decode(m.data, m.typename)
                return typestore().deserialize_cdr(m.data, m.typename)
            if self.can_decode(m.typename):
                return self._foreign.decode(m.data, m.typename)
        except Exception as e:  # a malformed CDR payload
            raise SchemaError(self.path, f"cannot decode a {m.typename} on {m.topic}: {e}") from None
        raise SchemaError(self.path, f"unknown message type {m.typename!r} on {m.topic}")

    def _wrap(self, schema: Schema | None, channel: Channel, msg: Message) -> LogMessage:
        return LogMessage(
            log=self.path,
            topic=channel.topic,
            typename=schema.name if schema else "",
            log_time_ns=msg.log_time,
            data=msg.data,
            sequence=msg.sequence,
        )

    def _scan(self, *, want_messages: bool) -> Iterator[tuple[Schema | None, Channel, Message]]:
        """Linear read up to the first broken record (for logs without a summary)."""
        for record in iter_records_until_break(self._file, self.path, self):
            if isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Metadata):
                self._metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                if not want_messages:
                    if self.readable_messages is not None:
                        self.readable_messages += 1
                    continue
                channel = self._channels.get(record.channel_id)
                if channel is not None:
                    yield self._schemas.get(channel.schema_id), channel, record

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "LogReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iter_records_until_break(f: IO[bytes], path: Path, status: Any = None) -> Iterator[Any]:
    """Every record up to the first unreadable one. Sets `status.truncated`."""
    f.seek(0)
    try:
        for record in StreamReader(f, skip_magic=False, validate_crcs=True).records:
            yield record
    except (McapError, EOFError, ValueError, AssertionError, OSError) as e:
        if status is not None:
            status.truncated = True
            status.truncated_reason = status.truncated_reason or (str(e) or type(e).__name__)
    except Exception as e:  # zstd and struct errors from a cut chunk
        if status is not None:
            status.truncated = True
            status.truncated_reason = status.truncated_reason or f"{type(e).__name__}: {e}"


__all__ = ["LogMessage", "LogReader", "check_log_file", "iter_records_until_break"]
