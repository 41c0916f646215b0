"""`<log>.labels.mcap`, the label sidecar: every labeller (the GUI, `label idm`,
`label flow`) reads and writes it here, never the log.

Rules that keep every acknowledged label:

* One writer at a time. Each holds `labelling(log)`, an exclusive lock on the
  log file, for as long as it writes: the GUI for its whole session (it appends
  one label per keypress), the batch labellers while they swap in a new sidecar.
  A batch labeller refuses a log whose GUI is open instead of renaming a new file
  over the one the GUI is appending to.
* A rewrite keeps every message of the other sources and replaces only the
  writer's own; it is written beside the sidecar and renamed over it, so a reader
  sees the old sidecar or the new one, never half of either.
* Labels sit on `/labels/action` (sidecars from before it used `/action`, and are
  still read), at the log time of the step they label: opened beside the log,
  they line up with it and stay apart from the log's own actions. The labels of
  one step and source are in the order they were given (file order), so the
  last one is the newest.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import LogError
from ..outputs import remove, temp_path, write_error
from . import LogWriter
from . import LogReader, labels_path
from .reader import LogMessage, check_log_file
from ..schemas import RECORD_NAME, Action, LogKind, LogMetadata, Source, messages, serialize, topics
from ..schemas.messages import stamp_ns
from .frame_cache import file_sha256

#: How long a labeller waits for another one's short rewrite before giving up.
LOCK_WAIT_S = 3.0


@dataclass(frozen=True)
class Label:
    """The action taken from one step, as a labeller sees it."""

    step_index: int
    stamp_ns: int
    action: Action
    confidence: float


def _try_lock(fd: int, wait_s: float) -> bool:
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except OSError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)


def lock_labels(log: str | Path, *, wait_s: float = LOCK_WAIT_S) -> int:
    """Take the log's labelling lock (an flock on the log); returns the fd that
    holds it (close it to let go). LogError when another labeller keeps it."""
    log = Path(log)
    fd = os.open(log, os.O_RDONLY)
    if not _try_lock(fd, wait_s):
        os.close(fd)
        raise LogError(
            log,
            "is open in another labeller (`legnav label gui`, `label idm` or `label flow`); "
            "close it, then run this again",
        )
    return fd


@contextlib.contextmanager
def labelling(log: str | Path, *, wait_s: float = LOCK_WAIT_S) -> Iterator[None]:
    """The block is the only writer of the log's sidecar."""
    fd = lock_labels(log, wait_s=wait_s)
    try:
        yield
    finally:
        os.close(fd)


def check_unlocked(logs: Iterable[Path]) -> None:
    """Fail before any work when one of `logs` is being labelled (its GUI is open)."""
    for log in logs:
        os.close(lock_labels(log, wait_s=0.2))


@dataclass(frozen=True)
class Event:
    """One label message of a sidecar, in the order it was given."""

    step: int
    source: Source | None
    action: int
    stamp_ns: int
    data: bytes
    """The raw NavAction CDR, copied unchanged on a rewrite."""


@dataclass
class Sidecar:
    """A sidecar as found: its metadata, its labels in order, its other messages."""

    metadata: LogMetadata | None = None
    events: list[Event] = field(default_factory=list)
    others: list[LogMessage] = field(default_factory=list)
    other_records: list[str] = field(default_factory=list)
    truncated: bool = False

    @property
    def count(self) -> int:
        return len(self.events) + len(self.others)


def read_sidecar(sidecar: Path) -> Sidecar:
    """Everything in `sidecar` (empty if there is none), read up to a break if it was cut short."""
    out = Sidecar()
    if not sidecar.exists():
        return out
    with LogReader(sidecar) as reader:
        rec = reader.metadata_records.get(RECORD_NAME)
        out.metadata = LogMetadata.from_record(rec) if rec is not None else None
        out.other_records = sorted(set(reader.metadata_records) - {RECORD_NAME})
        found = []
        for m in reader.messages():
            if m.topic in topics.LABEL_TOPICS and m.typename == topics.ACTION_TYPE:
                msg = reader.decode(m)
                try:
                    source: Source | None = Source(int(msg.source))
                except ValueError:
                    source = None
                # given order: older `/action` sidecars by wall-clock log time, then the label topic in file order
                key = (0, m.log_time_ns, m.sequence) if m.topic == topics.ACTION else (1, m.sequence, 0)
                found.append((key, Event(int(msg.step), source, int(msg.action), stamp_ns(msg), m.data)))
            else:
                out.others.append(m)
        out.truncated = reader.truncated
    out.events = [e for _, e in sorted(found, key=lambda x: x[0])]
    return out


def step_log_times(log: Path) -> dict[int, int]:
    """step index -> log time of its `/step` message."""
    with LogReader(log) as reader:
        return {
            int(msg.index): m.log_time_ns for m, msg in reader.decoded([topics.STEP]) if m.typename == topics.STEP_TYPE
        }


def open_rewrite(
    sidecar: Path, metadata: LogMetadata, old: Sidecar, events: Sequence[Event], step_times: dict[int, int]
) -> LogWriter:
    """Write `old`'s other messages and `events` (in order, each at its step's log
    time) to a new sidecar and swap it in; returns the writer, open for appends.
    Call only while holding `labelling(log)`."""
    tmp = temp_path(sidecar)
    writer = None
    try:
        writer = LogWriter(tmp, metadata, overwrite=True, flush_period_s=0.2)
        for m in old.others:
            writer.write_raw(m.topic, m.data, log_time_ns=m.log_time_ns, typename=m.typename)
        for e in events:
            t = step_times.get(e.step, e.stamp_ns)
            writer.write_raw(topics.LABEL, e.data, log_time_ns=t, typename=topics.ACTION_TYPE)
        writer.flush()
        os.replace(tmp, sidecar)
        writer.path = sidecar
    except BaseException as e:
        if writer is not None:
            writer.abandon()
        remove(tmp)
        if isinstance(e, LogError):
            raise LogError(sidecar, e.problem) from None
        if isinstance(e, OSError):
            raise write_error(sidecar, e) from None
        raise
    return writer


def label_metadata(log: Path, old: Sidecar, source: Source, log_sha256: str | None = None) -> LogMetadata:
    """The sidecar's `legnav` record: the old one's extras, and what it labels."""
    with LogReader(log) as reader:
        log_meta = reader.metadata
    extra = dict(old.metadata.extra) if old.metadata else {}
    extra.update(labels_for=log.name, log_sha256=log_sha256 or file_sha256(log))
    extra[f"labelled_by_{source.name.lower()}"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    return LogMetadata(
        kind=LogKind.LABELS,
        world=log_meta.world if log_meta else "",
        seed=log_meta.seed if log_meta else None,
        extra=extra,
    )


def write_labels(log: str | Path, labels: Sequence[Label], source: Source, *, log_sha256: str | None = None) -> Path:
    """Replace `source`'s labels in the log's sidecar by `labels`, keeping every
    other source's; returns the sidecar's path."""
    log = check_log_file(log)
    sidecar = labels_path(log)
    with labelling(log):
        old = read_sidecar(sidecar)
        kept = [e for e in old.events if e.source != source]
        new = [
            Event(
                lab.step_index,
                source,
                int(lab.action),
                lab.stamp_ns,
                serialize(
                    messages.nav_action(lab.stamp_ns, lab.step_index, lab.action, source, confidence=lab.confidence),
                    topics.ACTION_TYPE,
                ),
            )
            for lab in sorted(labels, key=lambda x: x.step_index)
        ]
        meta = label_metadata(log, old, source, log_sha256)
        open_rewrite(sidecar, meta, old, kept + new, step_log_times(log)).close()
    return sidecar
