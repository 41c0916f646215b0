"""`legnav recover`: rewrite the readable prefix of a broken log as a valid,
indexed log. The original is never modified. A log with no whole message to keep
(cut short before its first chunk) is an error, and no output is left."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from ..errors import LogError
from ..outputs import check_output, replacing
from .writer import INDEX_TYPES, finish
from .reader import check_log_file, iter_records_until_break


@dataclass(frozen=True)
class RecoverResult:
    kept: int
    """Messages copied to the output."""
    complete: bool
    """True when the input was already complete (nothing was lost)."""
    reason: str = ""


class NothingKept(LogError):
    """The log holds no whole message: `why` says how (cut short, or empty)."""

    def __init__(self, path: Path, why: str, doing: str = "recover") -> None:
        self.why = why
        super().__init__(path, f"nothing to {doing}: it {why}; nothing written")


class _Status:
    truncated = False
    truncated_reason = ""


def recover(src: str | Path, dst: str | Path, *, overwrite: bool = False) -> RecoverResult:
    """Copy every readable schema, channel, metadata record and message."""
    src = check_log_file(src)
    dst = check_output(dst, [src], force=overwrite)
    status = _Status()
    kept = 0
    with open(src, "rb") as f, replacing(dst) as tmp, open(tmp, "wb") as out:
        writer = Writer(out, chunk_size=256 * 1024, compression=CompressionType.ZSTD, index_types=INDEX_TYPES)
        profile = "ros2"
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        channels: dict[int, Channel] = {}
        started = False
        for record in iter_records_until_break(f, src, status):
            if not started:
                profile = getattr(record, "profile", profile)
                writer.start(profile=profile, library="legnav recover")
                started = True
                continue
            if isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.id not in channels:
                channels[record.id] = record
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Message):
                cid = channel_ids.get(record.channel_id)
                if cid is None:
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        continue  # a message before its channel: not decodable anyway
                    cid = writer.register_channel(
                        ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata)
                    )
                    channel_ids[record.channel_id] = cid
                writer.add_message(cid, record.log_time, record.data, record.publish_time, record.sequence)
                kept += 1
        if kept == 0:  # leaves `replacing`: the partial output goes with it
            why = (
                f"breaks off before its first whole message ({status.truncated_reason})"
                if status.truncated
                else "holds no messages"
            )
            raise NothingKept(src, why)
        finish(writer)
    return RecoverResult(kept=kept, complete=not status.truncated, reason=status.truncated_reason)
