"""The labels behind the GUI: steps of one log, and its `<log>.labels.mcap`.

Every label is a NavAction (source GUI) appended to the sidecar and flushed
before the GUI is told it is saved, so a killed server loses nothing; undo
appends NO_ACTION for the step (readers treat it as a retraction). The log
itself is only read. On open, an existing sidecar (complete, or cut short by
a crash) is read whole, rewritten complete with every message of every source
(IDM and FLOW labels from other labellers included), and appended to from
there on; its GUI history gives back the labels and the undo order. While the
store is open it holds the log's labelling lock (label_writer.py), so no other
labeller can swap the sidecar from under it.
"""

from __future__ import annotations

import hashlib
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ....errors import LogError
from ....log import LogWriter
from ....log import LogReader, check_log_file, labels_path, read_steps
from ....log.logset import is_labels_file
from ....log.steps import StepView
from ....schemas import NO_ACTION, OWN_SOURCES, Action, LogKind, LogMetadata, Source, messages, topics
from ....log.labels import lock_labels, open_rewrite, read_sidecar

log = logging.getLogger("legnav")

#: Sources shown as pre-fill, in the order one is picked.
AUTO_SOURCES = (Source.IDM, Source.FLOW)


@dataclass(frozen=True)
class Resumed:
    """What was found in the sidecar on open."""

    messages: int
    gui_labels: int
    was_truncated: bool


class LabelStore:
    """Steps, current labels and the append-only sidecar of one log. Thread-safe."""

    def __init__(self, log_path: str | Path, *, tolerance_s: float = 0.1) -> None:
        self.log = check_log_file(log_path)
        self.sidecar = labels_path(self.log)
        if is_labels_file(self.log):
            raise LogError(self.log, "is a label sidecar; open the log it labels")
        # The only writer of the sidecar while open: other GUIs and `label idm/flow` wait or refuse.
        self._lock_fd = lock_labels(self.log)
        try:
            self._load(tolerance_s)
        except BaseException:
            os.close(self._lock_fd)
            raise

    def _load(self, tolerance_s: float) -> None:
        with LogReader(self.log) as reader:
            meta = reader.metadata
        self.steps: list[StepView] = read_steps(self.log, tolerance_s=tolerance_s)
        if not self.steps:
            raise LogError(self.log, "has no /step messages: nothing to label")
        seen = [s.index for s in self.steps]
        if len(set(seen)) != len(seen):
            raise LogError(self.log, "repeats /step indices; labels could not tell those steps apart")
        found = sorted({c for s in self.steps for c in s.frames})
        rig = meta.cameras() if meta else []
        self.cameras: list[str] = [c for c in rig if c in found] + [c for c in found if c not in rig]
        st = self.log.stat()
        #: Changes with the log, so a browser never shows another log's cached frames.
        self.token = hashlib.sha1(f"{self.log.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:12]
        self._pos = {s.index: i for i, s in enumerate(self.steps)}
        self._lock = threading.Lock()
        self._gui: dict[int, Action] = {}
        self._order: list[int] = []  # steps by their latest GUI label: the undo stack
        self.resumed = Resumed(0, 0, False)
        self._writer = self._open_sidecar()

    # -- the sidecar -----------------------------------------------------------

    def _open_sidecar(self) -> LogWriter:
        old = read_sidecar(self.sidecar)
        if old.other_records:
            log.warning("%s: metadata records %s are not carried over", self.sidecar, ", ".join(old.other_records))
        for e in old.events:
            if e.source == Source.GUI and e.step in self._pos:
                self._apply(e.step, e.action)
        meta = old.metadata or LogMetadata(kind=LogKind.LABELS, extra={"labels_for": self.log.name})
        # Rewritten complete beside it, then swapped in: a crash here leaves the old one.
        times = {s.index: s.log_time_ns for s in self.steps}
        writer = open_rewrite(self.sidecar, meta, old, old.events, times)
        self.resumed = Resumed(old.count, len(self._gui), old.truncated)
        if old.count:
            log.info(
                "%s: resumed %d GUI label(s) from %d message(s)%s",
                self.sidecar,
                len(self._gui),
                old.count,
                " (it was cut short; rewritten complete)" if old.truncated else "",
            )
        return writer

    def _apply(self, step: int, action: int) -> None:
        if step in self._order:
            self._order.remove(step)
        if action == NO_ACTION:
            self._gui.pop(step, None)
        else:
            self._gui[step] = Action(action)
            self._order.append(step)

    def _append(self, step: int, action: int) -> None:
        """Write one GUI event and hand it to the OS before returning."""
        view = self.steps[self._pos[step]]
        self._writer.write(
            topics.LABEL, messages.nav_action(view.stamp_ns, step, action, Source.GUI), log_time_ns=view.log_time_ns
        )
        self._writer.flush()
        self._apply(step, action)

    # -- what the GUI does --------------------------------------------------------

    def label(self, pos: int, action: Action) -> dict[str, Any]:
        """Label the step at position `pos` with `action` (saved on return)."""
        with self._lock:
            step = self._step_at(pos)
            self._append(step.index, int(action))
            return self._view(pos)

    def undo(self) -> int | None:
        """Retract the most recent GUI label still standing; its position, or None."""
        with self._lock:
            if not self._order:
                return None
            step = self._order[-1]
            self._append(step, NO_ACTION)
            return self._pos[step]

    def frame(self, pos: int, camera: str) -> bytes | None:
        step = self._step_at(pos)
        f = step.frames.get(camera)
        return f.data if f else None

    def state(self) -> dict[str, Any]:
        with self._lock:
            views = [self._view(i) for i in range(len(self.steps))]
        labelable = len(self.steps) - 1
        return {
            "log": self.log.name,
            "token": self.token,
            "sidecar": self.sidecar.name,
            "cameras": self.cameras,
            "actions": [a.name.lower() for a in Action],
            "steps": views,
            "progress": self._progress(views, labelable),
        }

    def progress(self) -> dict[str, Any]:
        with self._lock:
            views = [self._view(i) for i in range(len(self.steps))]
        return self._progress(views, len(self.steps) - 1)

    @staticmethod
    def _progress(views: list[dict[str, Any]], labelable: int) -> dict[str, Any]:
        todo = views[:labelable]
        return {
            "labelable": labelable,
            "labelled": sum(1 for v in todo if v["gui"]),
            "prefilled": sum(1 for v in todo if not v["gui"] and v["auto"]),
            "disagreements": sum(1 for v in todo if v["disagree"]),
        }

    def _step_at(self, pos: int) -> StepView:
        if not 0 <= pos < len(self.steps):
            raise IndexError(pos)
        return self.steps[pos]

    def _view(self, pos: int) -> dict[str, Any]:
        s = self.steps[pos]
        gui = self._gui.get(s.index)
        auto = {src.name.lower(): s.actions[src] for src in AUTO_SOURCES if src in s.actions}
        own = next((s.actions[src] for src in OWN_SOURCES if src in s.actions), None)
        first_auto = next(iter(auto.values()), None)
        prefill = gui if gui is not None else (first_auto.action if first_auto else None)
        auto_actions = {r.action for r in auto.values()}
        disagree = (gui is not None and any(a != gui for a in auto_actions)) or (gui is None and len(auto_actions) > 1)
        return {
            "pos": pos,
            "index": s.index,
            "stamp_ns": s.stamp_ns,
            "last": pos == len(self.steps) - 1,
            "cameras": sorted(s.frames),
            "gui": gui.name.lower() if gui is not None else None,
            "auto": {
                k: {"action": r.action.name.lower(), "confidence": round(r.confidence, 3)} for k, r in auto.items()
            },
            "own": None if own is None else {"action": own.action.name.lower(), "source": own.source.name.lower()},
            "prefill": prefill.name.lower() if prefill is not None else None,
            "disagree": disagree,
        }

    def close(self) -> None:
        """Finalise the sidecar (index and footer) and let the log go. Idempotent."""
        with self._lock:
            self._writer.close()
            if self._lock_fd >= 0:
                os.close(self._lock_fd)  # releases the flock
                self._lock_fd = -1

    def __enter__(self) -> "LabelStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
