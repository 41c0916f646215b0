"""A rerun recording stream on rerun's native bindings, without its Python SDK.

`import rerun` costs ~0.5 s of CPU (its archetype, blueprint and encoding
modules): a quarter of replaying a 10 000-step log. The replay needs only what
`rerun_bindings`, the SDK's own Rust extension, offers directly: a recording
stream with a file or gRPC sink, chunks built from Arrow and sent in one call,
recording properties, and rerun's MCAP reader. `Recording` wraps those calls
the way `rerun.RecordingStream` does; what still needs the SDK (the Python
fallback path's `log`) goes through `Recording.sdk()`, which imports rerun only
then. (A native viewer is the wheel's `rerun` binary, started by
`rerun_sinks.NativeViewer` without the SDK.)
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import pyarrow as pa
import rerun_bindings as rb

ComponentDescriptor = rb.ComponentDescriptor
ChunkInternal = rb.ChunkInternal
McapReaderInternal = rb.McapReaderInternal

_STRINGS = pa.list_(pa.string())


class Recording:
    """One recording (`application_id`, a fresh `recording_id`), not the global one."""

    def __init__(self, application_id: str, recording_id: str | None = None) -> None:
        self.application_id = application_id
        self.native = rb.new_recording(
            application_id=application_id,
            recording_id=recording_id or uuid.uuid4().hex,
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
            send_properties=True,
        )
        self._sdk: Any = None

    def save(self, path: str | Path, blueprint: Any = None) -> None:
        """Stream everything to an `.rrd` file; `blueprint` is a `blueprint.Layout`."""
        rb.save(path=str(path), default_blueprint=self._storage(blueprint), recording=self.native, write_footer=True)

    def connect_grpc(self, url: str, blueprint: Any = None) -> None:
        """Stream to a viewer or proxy at `url` (`rerun+http://host:port/proxy`)."""
        rb.connect_grpc(url, default_blueprint=self._storage(blueprint), recording=self.native)

    def _storage(self, blueprint: Any) -> Any:
        return None if blueprint is None else blueprint_storage(self.application_id, blueprint.chunks())

    def send_chunks(self, chunks: list[Any]) -> None:
        """Native chunks (`ChunkInternal`) in one call: one release of the GIL for all."""
        if chunks:
            rb.send_chunks(chunks, recording=self.native)

    def set_log_time_enabled(self, enabled: bool) -> None:
        rb.set_log_time_enabled(enabled, recording=self.native)

    def send_recording_name(self, name: str) -> None:
        rb.send_recording_name(name, recording=self.native)

    def send_recording_start_time_nanos(self, nanos: int) -> None:
        rb.send_recording_start_time_nanos(nanos, recording=self.native)

    def send_property(self, name: str, values: dict[str, str]) -> None:
        """Text properties under `name` (what `rr.AnyValues` of strings makes; empty values left out as it does)."""
        components = {ComponentDescriptor(k): pa.array([[v]], _STRINGS) for k, v in values.items() if v}
        if components:
            self.send_chunks([ChunkInternal.from_columns(rb.new_property_entity_path([name]), {}, components)])

    def flush(self) -> None:
        rb.flush(recording=self.native)

    def disconnect(self) -> None:
        rb.disconnect(recording=self.native)

    def sdk(self) -> Any:
        """This recording as a `rerun.RecordingStream` (imports the SDK: the slow paths only)."""
        if self._sdk is None:
            import rerun as rr

            self._sdk = rr.RecordingStream._from_native(self.native)
        return self._sdk


def blueprint_storage(application_id: str, chunks: list[Any]) -> Any:
    """Blueprint chunks as the in-memory blueprint that a sink takes as its
    default (as `rerun.blueprint.create_in_memory_blueprint` makes it)."""
    stream = rb.new_blueprint(
        application_id=application_id, make_default=False, make_thread_default=False, default_enabled=True
    )
    rb.send_chunks(chunks, recording=stream)
    return rb.memory_recording(recording=stream)


def mcap_reader(
    path: str | Path,
    *,
    decoders: list[str],
    include_topic_regex: list[str],
    start_time_ns: int | None = None,
    end_time_ns: int | None = None,
    recover: bool = False,
) -> Any:
    """rerun's MCAP reader (`rerun.chunk.McapReader` is a thin wrapper of this)."""
    return McapReaderInternal(
        str(path),
        timeline_type="timestamp_ns",
        timestamp_offset_ns=None,
        decoders=decoders,
        include_topic_regex=include_topic_regex,
        exclude_topic_regex=None,
        start_time_ns=start_time_ns,
        end_time_ns=end_time_ns,
        recover=recover,
    )


def chunks_from_record_batch(batch: pa.RecordBatch, index: list[str], entity_path: str) -> list[Any]:
    """`rerun.chunk.Chunk.from_record_batch(batch, index=index, entity_path=...)`, natively."""
    return ChunkInternal.from_record_batch(batch, "columns", list(index), entity_path)
