"""Log sets: any mix of files and folders, expanded to the logs they hold."""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from ..errors import LegnavError, NotALogError
from .reader import LogMessage, LogReader, check_log_file

LABELS_SUFFIX = ".labels.mcap"


def is_labels_file(path: Path) -> bool:
    return path.name.endswith(LABELS_SUFFIX)


def labels_path(log: str | Path) -> Path:
    """The label sidecar of a log: `walk.mcap` -> `walk.labels.mcap`."""
    log = Path(log)
    stem = log.name[: -len(".mcap")] if log.name.endswith(".mcap") else log.name
    return log.with_name(stem + LABELS_SUFFIX)


def expand_logs(paths: Iterable[str | Path], *, check: bool = True) -> list[Path]:
    """Files as given, folders searched recursively for `*.mcap` (label sidecars
    excluded: readers merge them). Every file, given or found, is checked to start
    like an MCAP log here, so a command fails on a bad one before it starts any
    work (`check=False` leaves that to the caller: `legnav info` reports each).
    Raises LegnavError if nothing is found."""
    out: list[Path] = []
    given = [Path(p) for p in paths]
    for p in given:
        if p.is_dir():
            found = sorted(q for q in p.rglob("*.mcap") if not is_labels_file(q) and q.is_file())
            if not found:
                raise NotALogError(p, "folder holds no .mcap logs")
            out.extend(check_log_file(q) if check else q for q in found)
        else:
            out.append(check_log_file(p) if check else p)
    if not given:
        raise LegnavError("no logs given")
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique


class LogSet:
    """Several logs read as one time-ordered stream.

    >>> with LogSet(["logs/navworld"]) as logs:
    ...     for m in logs.messages(["/action"]):
    ...         ...
    """

    def __init__(self, paths: Iterable[str | Path]) -> None:
        self.paths: Sequence[Path] = expand_logs(paths)
        self.readers: list[LogReader] = []
        try:
            for p in self.paths:
                self.readers.append(LogReader(p))
        except BaseException:
            self.close()
            raise

    def messages(self, topics: Iterable[str] | None = None, **window: int | None) -> Iterator[LogMessage]:
        topics = None if topics is None else list(topics)
        streams = [r.messages(topics, **window) for r in self.readers]
        return heapq.merge(*streams, key=lambda m: m.log_time_ns)

    def close(self) -> None:
        for r in self.readers:
            r.close()

    def __enter__(self) -> "LogSet":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
