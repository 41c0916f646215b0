"""The controller's live rerun view: robot camera, goal, planned actions, status.

Logged on the `capture_time` timeline (frame stamps) so a saved `.rrd` lines
up with the recorded MCAP. The stream goes to the native viewer (`--view spawn`:
the one open on 127.0.0.1:9876, else a new one), to a file (`--view-save`), or to
both; with neither, nothing is logged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..schemas import Action


class LiveView:
    def __init__(self, *, robot_id: str, spawn: bool = False, save: Path | None = None) -> None:
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(f"legnav_drive_{robot_id}")
        sinks: list[Any] = [rr.FileSink(str(save))] if save is not None else []
        if spawn:
            from ..replay.rerun_sinks import NativeViewer

            sinks.append(rr.GrpcSink(NativeViewer(instead="use --view-save VIEW.rrd instead").open().url))
        if sinks:
            self.rec.set_sinks(*sinks)

    def _at(self, stamp_ns: int) -> None:
        self.rec.set_time("capture_time", timestamp=stamp_ns * 1e-9)

    def frame(self, camera: str, stamp_ns: int, jpeg: bytes) -> None:
        self._at(stamp_ns)
        self.rec.log(f"robot/{camera}", self._rr.EncodedImage(contents=jpeg, media_type="image/jpeg"))

    def goal(self, rgb: np.ndarray, stamp_ns: int) -> None:
        self._at(stamp_ns)
        self.rec.log("goal", self._rr.Image(rgb), static=True)

    def plan(self, stamp_ns: int, plan: list[Action], source: str, confidence: float) -> None:
        self._at(stamp_ns)
        text = " ".join(a.name for a in plan)
        self.rec.log("plan", self._rr.TextLog(f"{source}: {text} (p={confidence:.2f})"))
        self.rec.log("plan/first_action", self._rr.Scalars(float(plan[0]) if plan else float(Action.STAY)))

    def status(self, stamp_ns: int, line: str) -> None:
        self._at(stamp_ns)
        self.rec.log("status", self._rr.TextLog(line))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
