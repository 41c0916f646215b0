"""Write a labeller's actions to `<log>.labels.mcap`, never touching the log.

If the sidecar exists (GUI labels, an earlier IDM run), its messages from other
sources are kept and those of this labeller's source are replaced: a new file
with both is written beside it and renamed over the old one, so a reader sees
the old sidecar or the new one, never half of either.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import LogError
from ..recorder import LogWriter
from ..replay import LogReader, labels_path
from ..replay.reader import check_log_file
from ..schemas import Action, LogKind, LogMetadata, Source, messages, topics
from .frame_cache import file_sha256


@dataclass(frozen=True)
class Label:
    """The action taken from one step, as a labeller sees it."""

    step_index: int
    stamp_ns: int
    action: Action
    confidence: float


def write_labels(log: str | Path, labels: Sequence[Label], source: Source, *, log_sha256: str | None = None) -> Path:
    """Merge `labels` (all from `source`) into the log's sidecar; returns its path."""
    log = check_log_file(log)
    sidecar = labels_path(log)
    kept: list[tuple[int, bytes]] = []  # (log time, raw NavAction CDR) of other sources
    extra: dict[str, str] = {}
    newest = 0
    if sidecar.exists():
        with LogReader(sidecar) as old:
            meta = old.metadata
            if meta is not None:
                extra.update(meta.extra)
            for m, msg in old.decoded([topics.ACTION]):
                if m.typename != topics.ACTION_TYPE:
                    continue
                newest = max(newest, m.log_time_ns)
                if int(msg.source) != int(source):
                    kept.append((m.log_time_ns, m.data))
    with LogReader(log) as reader:
        log_meta = reader.metadata
    extra.update(labels_for=log.name, log_sha256=log_sha256 or file_sha256(log))
    extra[f"labelled_by_{source.name.lower()}"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    metadata = LogMetadata(
        kind=LogKind.LABELS,
        world=log_meta.world if log_meta else "",
        seed=log_meta.seed if log_meta else None,
        extra=extra,
    )
    tmp = sidecar.with_name(f".{sidecar.name}.tmp-{os.getpid()}")
    # Newer than every kept label, so "newest wins" stays true for re-labelling.
    t_ns = max(time.time_ns(), newest + 1)
    try:
        with LogWriter(tmp, metadata, overwrite=True) as out:
            for log_time_ns, data in sorted(kept, key=lambda x: x[0]):
                out.write_raw(topics.ACTION, data, log_time_ns=log_time_ns, typename=topics.ACTION_TYPE)
            for k, lab in enumerate(sorted(labels, key=lambda x: x.step_index)):
                msg = messages.nav_action(lab.stamp_ns, lab.step_index, lab.action, source, confidence=lab.confidence)
                out.write(topics.ACTION, msg, log_time_ns=t_ns + k)
        os.replace(tmp, sidecar)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise LogError(sidecar, f"cannot write labels: {e.strerror}") from None
    return sidecar
