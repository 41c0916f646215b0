"""Every file a command writes goes through here, so three rules hold everywhere:
no output is ever one of the inputs (`--force` or not), a half-written file never
outlives the process (it is written beside its target under a temporary name and
renamed into place only when complete; Ctrl-C, SIGTERM and errors remove it), and
a full disk is one line naming the file."""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import LogError, UsageError

#: errno values that mean "the disk (or the quota, or the file-size limit) is full".
FULL = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def write_error(path: str | Path, e: OSError, doing: str = "cannot write") -> LogError:
    """The one-line error for an OSError while writing `path`."""
    if e.errno in FULL:
        return LogError(path, f"{doing}: disk full ({e.strerror})")
    return LogError(path, f"{doing}: {e.strerror or e}")


def same_file(a: str | Path, b: str | Path) -> bool:
    """True when `a` and `b` name one file (or folder), links and `..` resolved."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def inside(path: str | Path, folder: str | Path) -> bool:
    """True when `path` is `folder` or lies under it."""
    p, f = Path(path).resolve(), Path(folder).resolve()
    return p == f or f in p.parents


def check_output(
    output: str | Path,
    inputs: Iterable[str | Path] = (),
    *,
    force: bool = False,
    flag: str = "-o",
    folder: bool = False,
) -> Path:
    """Refuse an output that is (or, for a folder, holds) one of `inputs`, whatever
    `force` says; an existing one without `force`; a file where a folder is
    expected or the other way round; and a parent that is missing or not a folder.
    Returns the output as a Path."""
    out = Path(output)
    for given in inputs:
        src = Path(given)
        if same_file(out, src) or (src.is_dir() and inside(out, src)) or (folder and inside(src, out)):
            raise UsageError(f"{flag} {out}: is the input {src}; an output never replaces an input")
    if out.exists() or out.is_symlink():
        if folder and not out.is_dir():
            raise UsageError(f"{flag} {out}: exists and is not a folder")
        if not folder and out.is_dir():
            raise UsageError(f"{flag} {out}: is a folder; give a file name")
        if not force and not (folder and out.is_dir() and not any(out.iterdir())):
            raise UsageError(f"{flag} {out}: already exists (pass --force to overwrite)")
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{flag} {out}: {parent} is not a folder")
    return out


def temp_path(path: str | Path) -> Path:
    """Where `replacing(path)` writes: hidden, beside `path`, one per process."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Write `path` whole or not at all: yields a temporary path beside it, renamed
    over `path` when the block ends normally and removed on every other exit
    (an error, Ctrl-C, SIGTERM: `cli.main` turns it into SystemExit). An OSError
    in the block or the rename becomes one LogError naming `path`.

    >>> with replacing("out.pt") as tmp:
    ...     tmp.write_bytes(data)
    """
    path = Path(path)
    tmp = temp_path(path)
    try:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            yield tmp
            os.replace(tmp, path)
        except OSError as e:
            raise write_error(path, e) from None
    finally:
        remove(tmp)


@contextlib.contextmanager
def replacing_folder(path: str | Path, looks_ours: str) -> Iterator[Path]:
    """`replacing` for a folder: the block fills a fresh hidden folder beside `path`, which
    replaces `path` when the block ends normally and is removed on every other exit. An
    existing `path` (the caller allowed it: --force) goes first only if it holds
    `looks_ours` (a glob) or nothing, so a folder that is not an earlier output is never
    deleted. An OSError becomes one LogError naming `path`."""
    path = Path(path)
    tmp = temp_path(path)
    remove(tmp)
    try:
        try:
            tmp.mkdir(parents=True)
            yield tmp
            if path.exists():
                if not path.is_dir() or (any(path.iterdir()) and not list(path.glob(looks_ours))):
                    raise LogError(
                        path, f"exists and does not look like an earlier output (no {looks_ours}); not replacing it"
                    )
                remove(path)
            os.replace(tmp, path)
        except OSError as e:
            raise write_error(path, e) from None
    finally:
        remove(tmp)


def remove(path: str | Path) -> None:
    """Delete a file or folder if it is there (a temporary output on the way out)."""
    path = Path(path)
    try:
        if path.is_dir() and not path.is_symlink():
            import shutil

            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    except OSError:
        pass
