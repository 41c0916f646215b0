"""Everything that crosses the link, recorded as a log of kind `robot`.

The payloads already are the log's CDR messages, so the tap writes the bytes
it received (frames, poses, status) or sent (commands) unchanged. Writing
happens on the tap's own thread behind an unbounded queue: zenoh's receive
threads never wait on disk or compression, and no frame is dropped on the way
to the file (`frames_received` == `frames_written` at close).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from pathlib import Path

from ..log import LogWriter
from ..schemas import LogMetadata, Outcome, messages, topics
from .codec import STATUS_TYPE

log = logging.getLogger(__name__)

STATUS_TOPIC = "/status"
_STOP = ("", b"", 0, "")


class LinkTap:
    """A LogWriter fed from any thread; `close()` drains it and finalises the log."""

    def __init__(self, path: str | Path, metadata: LogMetadata, *, overwrite: bool = False) -> None:
        self.writer = LogWriter(path, metadata, overwrite=overwrite)
        self.path = self.writer.path
        self._q: queue.SimpleQueue[tuple[str, bytes, int, str]] = queue.SimpleQueue()
        self.frames_received = 0
        self.frames_written = 0
        self.commands = 0
        self._episode_start_ns = 0
        self._thread = threading.Thread(target=self._run, name="legnav-link-tap", daemon=True)
        self._thread.start()

    # -- producers (any thread) ---------------------------------------------

    def frame(self, camera: str, data: bytes, rx_ns: int) -> None:
        self.frames_received += 1
        self._q.put((topics.image_topic(camera), data, rx_ns, topics.IMAGE_TYPE))

    def pose(self, data: bytes, rx_ns: int) -> None:
        self._q.put((topics.POSE, data, rx_ns, topics.POSE_TYPE))

    def status(self, data: bytes, rx_ns: int) -> None:
        self._q.put((STATUS_TOPIC, data, rx_ns, STATUS_TYPE))

    def command(self, data: bytes, *, sequence: int, observed_ns: int, sent_ns: int) -> None:
        """A sent command: `/step` at the observation it answered, then `/action`."""
        self.commands += 1
        from ..schemas import serialize

        step = serialize(messages.step(observed_ns, sequence), topics.STEP_TYPE)
        self._q.put((topics.STEP, step, sent_ns, topics.STEP_TYPE))
        self._q.put((topics.ACTION, data, sent_ns, topics.ACTION_TYPE))

    def image(self, camera: str, stamp_ns: int, jpeg: bytes) -> None:
        """A frame that did not cross the link (the goal image)."""
        from .codec import encode_frame

        self.frames_received += 1
        self._q.put((topics.image_topic(camera), encode_frame(camera, stamp_ns, jpeg), stamp_ns, topics.IMAGE_TYPE))

    def episode(
        self,
        *,
        start: tuple[float, float, float],
        goal: tuple[float, float, float] = (0.0, 0.0, 0.0),
        goal_camera: str = "",
        steps_taken: int = 0,
        outcome: Outcome = Outcome.RUNNING,
    ) -> None:
        t = time.time_ns()
        if outcome == Outcome.RUNNING:
            self._episode_start_ns = t
        msg = messages.episode(
            self._episode_start_ns or t,
            0,
            start=start,
            goal=goal,
            goal_camera=goal_camera,
            steps_taken=steps_taken,
            outcome=outcome,
        )
        from ..schemas import serialize

        self._q.put((topics.EPISODE, serialize(msg, topics.EPISODE_TYPE), t, topics.EPISODE_TYPE))

    # -- the writer thread ---------------------------------------------------

    def _run(self) -> None:
        while True:
            topic, data, t_ns, typename = self._q.get()
            if not topic:
                return
            try:
                self.writer.write_raw(topic, data, log_time_ns=t_ns, typename=typename)
                if typename == topics.IMAGE_TYPE:
                    self.frames_written += 1
            except Exception:
                log.exception("link tap could not write %s", topic)

    def close(self) -> None:
        """Write everything queued, then finalise the log. Idempotent."""
        if self.writer.closed:
            return
        self._q.put(_STOP)
        self._thread.join(timeout=30.0)
        self.writer.close()
