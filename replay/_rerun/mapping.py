"""How one log's messages become rerun rows (the replay's semantic view).

Memory stays flat in log length: messages arrive streamed from the log's index
and wait only in a short delay window (twice the step tolerance, in log time),
so a frame that arrives just before its `/step` still lands on that step; rows
leave in columns through `ColumnBatcher`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np

from ...schemas import NO_ACTION, Action, Outcome, Source, cdr, topics
from ...schemas.messages import NS_PER_S, stamp_ns, yaw_of
from . import blueprint as bp
from . import arrow as rerun_arrow
from ...log.reader import LogMessage, LogReader
from .columns import ColumnBatcher, Times
from .native import Recording
from ...log.steps import ActionRecord

#: Points per trajectory line strip; a new strip starts when one is full, so a
#: pose costs O(1) however long the episode (the strips stay visible together).
#: Piece k of every episode is the entity `map/trajectory/<k>`: an episode
#: redraws the pieces of the one before (so a log of 1 000 short episodes has
#: one trajectory entity, batched into a few chunks, not 1 000 of one chunk each).
TRAJECTORY_PIECE = 50
#: The row that hides a piece when a new episode starts: a strip of no points.
#: (Not a Clear: a Clear of the entity at the new episode's index would tie
#: with that episode's own strips on the `episode` timeline.)
NO_STRIP = np.zeros((0, 2), dtype=np.float32)
#: Recent steps kept to place frames and poses on the step timeline.
RECENT_STEPS = 256

COLORS = {"robot": (255, 140, 0), "goal": (40, 200, 80), "start": (150, 150, 150), "path": (255, 200, 60)}


class LogStreamer:
    """Maps one log's messages to rerun rows, through a short delay buffer."""

    def __init__(
        self,
        rec: Recording,
        roles: dict[str, str],
        labels: dict[int, dict[Source, ActionRecord]],
        tolerance_s: float,
        stats: Any,
        shown: set[str],
    ) -> None:
        self.rec = rec
        self.out = ColumnBatcher(rec)
        self.roles = roles
        self.labels = labels
        self.stats = stats
        self.shown = shown
        self.tol_ns = int(tolerance_s * NS_PER_S)
        self.delay_ns = 2 * self.tol_ns
        self.pending: deque[tuple[int, str, str, Any]] = deque()
        self.recent_steps: deque[tuple[int, int]] = deque(maxlen=RECENT_STEPS)  # (stamp, index)
        self.step: tuple[int, int] | None = None  # (index, log time) of the open step
        self.episode: int | None = None
        self.own: dict[int, dict[Source, Action]] = {}
        self.trajectory: list[tuple[float, float]] = []
        self.piece = 0  # index of the piece being drawn, within the episode
        self.pieces: list[str] = []  # trajectory entities drawn in the current episode
        self.entities: dict[str, tuple[str, str] | None] = {}
        self._label_sources: list[Source] | None = None  # the sidecar's sources, found at the first step
        self._own_sources: set[Source] = set()  # the log's own sources seen so far
        self.types: dict[str, str] = {}
        """topic -> message type of the log: image topics by any name are cameras too."""
        self.extent: list[float] | None = None  # [min x, min y, max x, max y] drawn so far

    # -- pipeline ------------------------------------------------------------

    def run(self, reader: LogReader, messages: Iterator[LogMessage], bar: Any) -> None:
        """Map messages read by our reader (peeked in place where possible)."""
        unreported = 0
        for m in messages:
            unreported += 1
            if unreported == 256 and bar is not None:
                bar.update(unreported)
                unreported = 0
            payload = _peek(reader, m)
            if payload is None:
                self._skip(m.topic)
                continue
            self.feed(m.log_time_ns, m.topic, m.typename, payload)
        if bar is not None:
            bar.update(unreported)
        self.close()

    def feed(self, log_time_ns: int, topic: str, typename: str, payload: Any) -> None:
        """One message, already peeked, in log-time order."""
        if topic == topics.STEP and type(payload) is cdr.StepPeek:
            self.recent_steps.append((payload.stamp_ns, payload.index))
        self.pending.append((log_time_ns, topic, typename, payload))
        horizon = log_time_ns - self.delay_ns
        while self.pending and self.pending[0][0] < horizon:
            self._emit(*self.pending.popleft())

    def close(self) -> None:
        """The log is over: emit what waits, close the last step, frame the map."""
        while self.pending:
            self._emit(*self.pending.popleft())
        self._close_step()
        self.out.flush()
        if self.extent is not None:
            # a static frame around everything the map shows: frames the view at any time
            x0, y0, x1, y1 = self.extent
            pad = 0.3
            # min corner and size, in float32 as `rr.Boxes2D(mins=..., sizes=...)` turns them into a box
            mins = np.asarray([x0 - pad, -y1 - pad], dtype=np.float32)
            half = np.asarray([x1 - x0 + 2 * pad, y1 - y0 + 2 * pad], dtype=np.float32) / 2.0
            box: dict[str, list[Any]] = {
                "half_size": [half],
                "center": [mins + half],
                "color": [(90, 90, 90)],
                "radius": [0.01],
            }
            self.rec.send_chunks([rerun_arrow.chunk(bp.MAP_EXTENT, {}, rerun_arrow.columns("box", box))])

    def _emit(self, log_time_ns: int, topic: str, typename: str, msg: Any) -> None:
        self.stats.messages += 1
        kind = type(msg)
        if kind is cdr.StepPeek:
            if topic == topics.STEP:
                self._on_step(log_time_ns, msg)
            return
        if topic not in self.shown:
            return
        if kind is cdr.ImageView and (entity := self.camera_entity(topic)) is not None:
            self._on_frame(log_time_ns, entity, msg)
        elif kind is cdr.PosePeek and topic == topics.POSE:
            self._on_pose(log_time_ns, msg)
        elif kind is cdr.ActionPeek and topic == topics.ACTION:
            self._on_action(log_time_ns, msg)
        elif topic == topics.EPISODE and typename == topics.EPISODE_TYPE:
            self._on_episode(log_time_ns, msg)
        else:
            self._skip(topic)

    def _skip(self, topic: str) -> None:
        self.stats.skipped[topic] = self.stats.skipped.get(topic, 0) + 1

    # -- time ----------------------------------------------------------------

    def _times(self, log_time_ns: int, step: int | None) -> Times:
        return Times(log_time_ns, step, self.episode)

    def _log_now(self, entity: str, archetype: Any, times: Times) -> None:
        """The rare rows that do not go through the batcher (retractions), with the rerun SDK."""
        rec = self.rec.sdk()
        rec.set_time(bp.LOG_TIME, timestamp=np.datetime64(times.log_time_ns, "ns"))
        for name, value in ((bp.STEP, times.step), (bp.EPISODE, times.episode)):
            if value is None:
                rec.disable_timeline(name)
            else:
                rec.set_time(name, sequence=value)
        rec.log(entity, archetype)

    def _nearest_step(self, t_ns: int) -> int | None:
        best, best_err = None, self.tol_ns + 1
        for s_ns, index in reversed(self.recent_steps):
            err = abs(s_ns - t_ns)
            if err < best_err:
                best, best_err = index, err
            elif s_ns < t_ns - self.tol_ns:
                break  # older steps are further still
        return best

    # -- messages --------------------------------------------------------------

    def _on_step(self, log_time_ns: int, msg: Any) -> None:
        self._close_step()
        index = int(msg.index)
        self.step = (index, log_time_ns)
        self.stats.steps += 1
        times = self._times(log_time_ns, index)
        labels = self.labels.get(index) or {}
        for source, label in sorted(labels.items()):
            # lanes only: the event log names labels where sources disagree (_close_step)
            self.out.add(LANE[source], "state", times, state=_action_text(label.action, label.blocked))
        self.stats.labels += len(labels)
        if self._label_sources is None:
            self._label_sources = sorted({s for per_step in self.labels.values() for s in per_step})
        for source in self._label_sources:  # each step shows its own value, not the last step's label
            if source not in labels:
                self.out.add(LANE[source], "state", times, state=NO_VALUE)

    def _close_step(self) -> None:
        """Once a step is over: did the log's action and the labels agree?"""
        if self.step is None:
            return
        index, log_time_ns = self.step
        said: dict[Source, Action] = self.own.pop(index, {})
        for source in sorted(self._own_sources - set(said)):  # this step has no action of a lane shown before
            self.out.add(LANE[source], "state", self._times(log_time_ns, index), state=NO_VALUE)
        labels = self.labels.get(index)
        if labels:
            said.update({s: r.action for s, r in labels.items()})
        if self.own:
            for k in [k for k in self.own if k < index]:
                del self.own[k]
        self.step = None
        if len(said) < 2:
            return
        times = self._times(log_time_ns, index)
        if len(set(said.values())) == 1:
            self.out.add(bp.AGREEMENT, "state", times, state="agree")
            return
        detail = " ".join(f"{SOURCE_NAME[s]}={ACTION_NAME[a]}" for s, a in sorted(said.items()))
        self.out.add(bp.AGREEMENT, "state", times, state=f"disagree: {detail}")
        self._text(times, f"step {index}: sources disagree: {detail}", "WARN")
        self.stats.disagreements += 1

    def _text(self, times: Times, text: str, level: str) -> None:
        self.out.add(bp.EVENTS, "text", times, text=text, level=level)

    def camera_entity(self, topic: str) -> tuple[str, str] | None:
        """(camera, entity path) of an image topic, None for other topics; cached per topic."""
        if topic not in self.entities:
            camera = image_camera(topic, self.types.get(topic, ""))
            self.entities[topic] = (
                None if camera is None else (camera, bp.camera_entity(self.roles.get(camera, bp.OTHER), camera))
            )
        return self.entities[topic]

    def _on_frame(self, log_time_ns: int, camera_entity: tuple[str, str], msg: Any) -> None:
        camera, entity = camera_entity
        media = "image/png" if "png" in msg.format.lower() else "image/jpeg"
        blob = bytes(msg.data)
        self.out.add(
            entity,
            "image",
            self._times(log_time_ns, self._nearest_step(msg.stamp_ns)),
            nbytes=len(blob),
            blob=blob,
            media_type=media,
        )
        self.stats.frames[camera] = self.stats.frames.get(camera, 0) + 1

    def _on_pose(self, log_time_ns: int, msg: Any) -> None:
        x, y, yaw = msg.x, msg.y, msg.yaw
        times = self._times(log_time_ns, self._nearest_step(msg.stamp_ns))
        self._marker(bp.ROBOT, times, x, y, yaw, "robot", 0.05)
        if len(self.trajectory) >= TRAJECTORY_PIECE:
            self.trajectory = self.trajectory[-1:]
            self.piece += 1
        entity = f"{bp.TRAJECTORY}/{self.piece}"
        if entity not in self.pieces:
            self.pieces.append(entity)
        self.trajectory.append((x, -y))  # rerun's 2D views grow y downwards; the map shows +y up
        strip = np.asarray(self.trajectory, dtype=np.float32)
        self.out.add(entity, "strip", times, strip=strip, color=COLORS["path"], radius=0.02)
        self._grow_extent(x, y)
        self.stats.poses += 1

    def _marker(self, entity: str, times: Times, x: float, y: float, yaw: float, what: str, radius: float) -> None:
        """A dot and a heading arrow at (x, y, yaw), drawn with +y up."""
        length = 2.5 * radius
        self.out.add(
            entity,
            "marker",
            times,
            position=(x, -y),
            vector=(length * math.cos(yaw), -length * math.sin(yaw)),
            color=COLORS[what],
            radius=radius,
            label=what,
        )

    def _grow_extent(self, x: float, y: float) -> None:
        if self.extent is None:
            self.extent = [x, y, x, y]
        else:
            e = self.extent
            e[0], e[1], e[2], e[3] = min(e[0], x), min(e[1], y), max(e[2], x), max(e[3], y)

    def _on_action(self, log_time_ns: int, msg: Any) -> None:
        step = int(msg.step)
        source = SOURCES.get(msg.source)
        if source is None:
            self._skip(topics.ACTION)
            return
        times = self._times(log_time_ns, step)
        if msg.action == NO_ACTION:
            import rerun as rr  # a retraction: rare, so the SDK is imported only here

            self._log_now(bp.action_entity(source.name), rr.StateChange.cleared(), times)
            self._text(times, f"step {step}: {source.name} retracted", "DEBUG")
            self.own.get(step, {}).pop(source, None)
            return
        action = Action(msg.action)
        self.own.setdefault(step, {})[source] = action
        self._own_sources.add(source)
        self.out.add(LANE[source], "state", times, state=_action_text(action, bool(msg.blocked)))
        extra = (" (blocked)" if msg.blocked else "") + (f" p={msg.confidence:.2f}" if msg.confidence < 1.0 else "")
        self._text(times, f"step {step}: {SOURCE_NAME[source]} {ACTION_NAME[action]}{extra}", "INFO")
        self.stats.actions += 1

    def _on_episode(self, log_time_ns: int, msg: Any) -> None:
        index = int(msg.index)
        outcome = Outcome(msg.outcome) if msg.outcome in Outcome._value2member_map_ else Outcome.RUNNING
        self.episode = index
        step = self._nearest_step(_stamp(msg))
        if step is None and self.step is not None:
            step = self.step[0]
        times = self._times(log_time_ns, step)
        start = (msg.start.x, msg.start.y, msg.start.theta)
        goal = (msg.goal.x, msg.goal.y, msg.goal.theta)
        if outcome == Outcome.RUNNING:
            for entity in self.pieces:  # hide the last episode's path; this one's redraws the pieces
                self.out.add(entity, "strip", times, strip=NO_STRIP, color=COLORS["path"], radius=0.02)
            self.trajectory, self.piece, self.pieces = [], 0, []
        text, level = episode_text(index, outcome, msg, start, goal)
        self._grow_extent(goal[0], goal[1])
        self._grow_extent(start[0], start[1])
        self._marker(bp.GOAL, times, *goal, "goal", 0.06)
        self._marker(bp.START, times, *start, "start", 0.04)
        self.out.add(bp.OUTCOME, "state", times, state=outcome.name)
        self._text(times, text, level)
        self.stats.episodes += 1


# -- helpers ------------------------------------------------------------------

#: Image types replayed as cameras, whatever their topic is called.
IMAGE_TYPES = (topics.IMAGE_TYPE, topics.RAW_IMAGE_TYPE)


def image_camera(topic: str, typename: str) -> str | None:
    """The camera an image topic shows: legnav's `/camera/NAME/image/compressed`, or for
    another tool's CompressedImage or raw Image topic the name `legnav convert` gives it
    (`/front/image_raw/compressed` -> `front`); None for any other topic."""
    camera = topics.camera_of(topic)
    if camera is None and typename in IMAGE_TYPES:
        from ...convert.bag_import import camera_name

        camera = camera_name(topic)
    return camera


_PEEKS = {
    topics.IMAGE_TYPE: cdr.peek_compressed_image,
    topics.STEP_TYPE: cdr.peek_step,
    topics.ACTION_TYPE: cdr.peek_nav_action,
    topics.POSE_TYPE: cdr.peek_pose_stamped,
}


def _peek(reader: LogReader, m: LogMessage) -> Any:
    """The message as a cdr peek view (in place when possible), an Episode as
    decoded by the typestore, or None when it cannot be decoded."""
    peek = _PEEKS.get(m.typename)
    if peek is not None and (view := peek(m.data)) is not None:
        return view
    if not reader.can_decode(m.typename):
        return None
    msg = reader.decode(m)
    if m.typename == topics.IMAGE_TYPE:
        return cdr.ImageView(stamp_ns(msg), str(msg.format), memoryview(msg.data.tobytes()))
    if m.typename == topics.RAW_IMAGE_TYPE:  # raw pixels: shown as JPEG, as `legnav convert` stores them
        from ...errors import LogError
        from ...convert.bag_import import Route, raw_to_jpeg

        try:
            jpeg = raw_to_jpeg(msg, Route(m.topic, "raw"), m.log, 90)
        except LogError:  # an encoding it cannot show: counted as not shown
            return None
        return cdr.ImageView(stamp_ns(msg), "jpeg", memoryview(jpeg))
    if m.typename == topics.STEP_TYPE:
        return cdr.StepPeek(stamp_ns(msg), int(msg.index))
    if m.typename == topics.ACTION_TYPE:
        return cdr.ActionPeek(
            stamp_ns(msg), int(msg.step), int(msg.action), int(msg.source), float(msg.confidence), bool(msg.blocked)
        )
    if hasattr(msg, "pose") and hasattr(getattr(msg, "pose"), "position"):  # PoseStamped by another definition
        p = msg.pose
        return cdr.PosePeek(stamp_ns(msg), float(p.position.x), float(p.position.y), yaw_of(p))
    return msg


def episode_text(
    index: int, outcome: Outcome, msg: Any, start: tuple[float, float, float], goal: tuple[float, float, float]
) -> tuple[str, str]:
    """The event log's line (and level) for an episode record."""
    if outcome == Outcome.RUNNING:
        text = (
            f"episode {index} starts: start ({_xyyaw(start)}) -> goal ({_xyyaw(goal)})"
            + (f", goal image from '{msg.goal_camera}'" if msg.goal_camera else "")
            + (f", optimal {msg.optimal_distance} steps" if msg.optimal_distance else "")
            + (f", limit {msg.step_limit}" if msg.step_limit else "")
        )
        return text, "INFO"
    text = f"episode {index} {outcome.name} after {msg.steps_taken} steps" + (
        f" (optimal {msg.optimal_distance})" if msg.optimal_distance else ""
    )
    return text, "INFO" if outcome == Outcome.SUCCESS else "WARN"


def _stamp(msg: Any) -> int:
    return stamp_ns(msg)


SOURCES = {int(s): s for s in Source}
SOURCE_NAME = {s: s.name for s in Source}
ACTION_NAME = {a: a.name for a in Action}
LANE = {s: bp.action_entity(s.name) for s in Source}  # the lane entity of each source
#: A lane's state on a step without an action or label of its source.
NO_VALUE = "-"
ACTION_TEXT = {(a, b): a.name + (" (blocked)" if b else "") for a in Action for b in (False, True)}


def _action_text(action: Action, blocked: bool) -> str:
    return ACTION_TEXT[action, bool(blocked)]


def _xyyaw(p: tuple[float, float, float]) -> str:
    return f"{p[0]:.2f}, {p[1]:.2f}, {math.degrees(p[2]):.0f} deg"
