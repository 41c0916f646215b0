"""The render cache: each lattice view is rendered once, ever.

In memory, a dict (camera, state) -> JPEG bytes. On disk (optional), one
SQLite file per world fingerprint under `$LEGNAV_CACHE_DIR` (default
`~/.cache/legnav`)/sim, shared by every process that builds the same world:
the fingerprint hashes the layout, the rig, the image size, the renderer and
the source of the modules that draw, so a change to any of them starts a new
file instead of serving stale pictures. A view is deterministic, so a cached
view and a fresh render are the same bytes.
"""

from __future__ import annotations

import logging
import sqlite3
import weakref
from pathlib import Path

from .lattice import State

log = logging.getLogger("legnav")

_FLUSH_EVERY = 256


def _flush(conn: sqlite3.Connection | None, pending: list[tuple[str, int, int, int, bytes]]) -> None:
    if conn is None or not pending:
        return
    try:
        with conn:
            conn.executemany("INSERT OR IGNORE INTO frames VALUES (?, ?, ?, ?, ?)", pending)
    except sqlite3.Error as e:
        log.warning("render cache: could not write %d frames: %s", len(pending), e)
    pending.clear()


def _close(conn: sqlite3.Connection | None, pending: list[tuple[str, int, int, int, bytes]]) -> None:
    _flush(conn, pending)
    if conn is not None:
        conn.close()


class FrameCache:
    """JPEG bytes per (camera, state), in memory and optionally in a SQLite file."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._memory: dict[tuple[str, State], bytes] = {}
        self._pending: list[tuple[str, int, int, int, bytes]] = []
        self._conn: sqlite3.Connection | None = None
        self.memory_hits = self.disk_hits = self.misses = 0
        if path is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                conn = sqlite3.connect(str(path), timeout=30.0, check_same_thread=False)
                conn.execute("PRAGMA journal_mode=WAL")
                conn.execute("PRAGMA synchronous=NORMAL")
                conn.execute(
                    "CREATE TABLE IF NOT EXISTS frames (camera TEXT, ix INTEGER, iy INTEGER, ih INTEGER, "
                    "jpeg BLOB NOT NULL, PRIMARY KEY (camera, ix, iy, ih)) WITHOUT ROWID"
                )
                conn.commit()
                self._conn = conn
            except (OSError, sqlite3.Error) as e:
                log.warning("render cache: %s unusable (%s); caching in memory only", path, e)
                self.path = None
        self._finalizer = weakref.finalize(self, _close, self._conn, self._pending)

    def get(self, camera: str, state: State) -> bytes | None:
        key = (camera, state)
        data = self._memory.get(key)
        if data is not None:
            self.memory_hits += 1
            return data
        if self._conn is not None:
            try:
                row = self._conn.execute(
                    "SELECT jpeg FROM frames WHERE camera=? AND ix=? AND iy=? AND ih=?",
                    (camera, state.ix, state.iy, state.ih),
                ).fetchone()
            except sqlite3.Error as e:
                log.warning("render cache: read failed (%s); rendering instead", e)
                row = None
            if row is not None:
                self.disk_hits += 1
                data = bytes(row[0])
                self._memory[key] = data
                return data
        self.misses += 1
        return None

    def put(self, camera: str, state: State, data: bytes) -> None:
        self._memory[(camera, state)] = data
        if self._conn is not None:
            self._pending.append((camera, state.ix, state.iy, state.ih, data))
            if len(self._pending) >= _FLUSH_EVERY:
                self.flush()

    def flush(self) -> None:
        _flush(self._conn, self._pending)

    def close(self) -> None:
        self._finalizer()
        self._conn = None

    def __len__(self) -> int:
        return len(self._memory)

    def stats(self) -> dict[str, int]:
        return {
            "memory_hits": self.memory_hits,
            "disk_hits": self.disk_hits,
            "renders": self.misses,
            "frames_in_memory": len(self._memory),
        }
