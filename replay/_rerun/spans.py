"""The small topics mapped a span at a time: the replay's fast path for them.

`LogStreamer` maps one message per call (~40 µs of Python each: a row tuple,
the delay buffer, one `ColumnBatcher.add` per row out). A 10 000-step log has
~41 000 such messages and labels, as much CPU as rerun spends on the whole
log. Here a span of rerun's reader (a few hundred steps) arrives as numpy
columns (`rerun_rows.table`); the step each pose and episode lands on (the
nearest step stamp among the steps the delay window has seen), the heading
arrows and the trajectory points are computed for the whole span in numpy,
and one tight loop keeps the per-step state the rows depend on (open step,
episode, action lanes and agreement, trajectory pieces), appending straight
into the batcher's columns.

The recording is the one `LogStreamer` makes (tests compare them entity by
entity). Whatever this path does not reproduce exactly (steps out of order,
retractions, unknown sources or actions) switches the rest of the log to
`LogStreamer.feed`, with the state handed over.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np
import pyarrow as pa

from ...schemas import NO_ACTION, Action, Outcome
from . import blueprint as bp
from . import rows as rerun_rows
from .mapping import (
    ACTION_NAME,
    ACTION_TEXT,
    COLORS,
    LANE,
    SOURCE_NAME,
    SOURCES,
    NO_STRIP,
    NO_VALUE,
    RECENT_STEPS,
    TRAJECTORY_PIECE,
    LogStreamer,
    episode_text,
)
from .rows import ACTION, POSE, STEP

_STATE = ("state",)
_TEXT = ("text", "level")
_MARKER = ("position", "vector", "color", "radius", "label")
_STRIP = ("strip", "color", "radius")
_ACTIONS = {int(a): a for a in Action}
_ROBOT_RADIUS = 0.05


def nearest_known(
    stamps: np.ndarray, indexes: np.ndarray, known: np.ndarray, query: np.ndarray, tol_ns: int, keep: int = RECENT_STEPS
) -> np.ndarray:
    """For each query stamp, the index of the nearest step stamp within `tol_ns`
    among steps `[known - keep, known)` (stamps non-decreasing), -1 if none;
    on a tie the later step wins (`LogStreamer._nearest_step` over its recent steps)."""
    out = np.full(len(query), -1, dtype=np.int64)
    if len(query) == 0 or len(stamps) == 0:
        return out
    low = np.maximum(known - keep, 0)
    right = np.minimum(np.searchsorted(stamps, query, side="left"), known)
    hi = np.maximum(right, low)
    lo = right - 1
    hi_ok = hi < known
    lo_ok = lo >= low
    hi_c, lo_c = np.minimum(hi, len(stamps) - 1), np.maximum(lo, 0)
    # equal stamps: the last of the run (within what is known) is the later step
    hi_c = np.where(hi_ok, np.minimum(np.searchsorted(stamps, stamps[hi_c], side="right"), known) - 1, hi_c)
    err_hi = np.where(hi_ok, np.abs(stamps[hi_c] - query), np.iinfo(np.int64).max)
    err_lo = np.where(lo_ok, np.abs(query - stamps[lo_c]), np.iinfo(np.int64).max)
    pick = np.where(err_hi <= err_lo, hi_c, lo_c)
    err = np.minimum(err_hi, err_lo)
    ok = (hi_ok | lo_ok) & (err <= tol_ns)
    out[ok] = indexes[pick[ok]]
    return out


class SpanMapper:
    """Feeds a `LogStreamer`'s state and batcher a span of small topics at a time."""

    def __init__(self, streamer: LogStreamer) -> None:
        self.s = streamer
        self.held = rerun_rows.concat([])  # rows still inside the delay window
        self.known_stamps = np.zeros(0, dtype=np.int64)  # the newest steps fed before `held`
        self.known_indexes = np.zeros(0, dtype=np.int64)
        self.fallback = False
        self._agreement: dict[tuple[Any, ...], tuple[str, str | None]] = {}

    def feed(self, span: list[tuple[str, pa.RecordBatch]]) -> int:
        """One span's chunks (in the order rerun's reader gave them); returns the rows read."""
        stats = self.s.stats
        tables = []
        for topic, batch in span:
            tab = rerun_rows.table(topic, batch)
            if tab is None:
                stats.skipped[topic] = stats.skipped.get(topic, 0) + batch.num_rows
            else:
                tables.append(tab)
        new = rerun_rows.concat(tables)
        if self.fallback:
            self._feed_rows(new)
            return len(new["t"])
        win = {c: np.concatenate([self.held[c], new[c]]) for c in rerun_rows.COLUMNS}
        if not self._regular(win):
            self._hand_over()
            self._feed_rows(new)
        else:
            self._map(win, final=False)
        return len(new["t"])

    def close(self) -> None:
        """The log is over: the rows that waited, then the streamer's close."""
        if not self.fallback:
            self._map(self.held, final=True)
        self.s.close()

    # -- the exact path, for what this one does not reproduce -------------------

    def _feed_rows(self, tab: dict[str, np.ndarray]) -> None:
        for log_time_ns, _, topic, typename, payload in rerun_rows.peeks(tab):
            self.s.feed(log_time_ns, topic, typename, payload)

    def _hand_over(self) -> None:
        """From now on `LogStreamer.feed`: its recent steps, then the rows that wait."""
        self.fallback = True
        self.s.recent_steps = deque(zip(self.known_stamps.tolist(), self.known_indexes.tolist()), maxlen=RECENT_STEPS)
        self._feed_rows(self.held)
        self.held = rerun_rows.concat([])

    def _regular(self, win: dict[str, np.ndarray]) -> bool:
        """Steps in order (stamps and indexes), actions all of known sources and actions."""
        kind = win["kind"]
        steps = kind == STEP
        stamps = np.concatenate([self.known_stamps[-1:], win["stamp"][steps]])
        indexes = np.concatenate([self.known_indexes[-1:], win["a"][steps]])
        if (np.diff(stamps) < 0).any() or (np.diff(indexes) <= 0).any():
            return False
        acts = kind == ACTION
        if acts.any():
            b, c = win["b"][acts], win["c"][acts]
            if (b == NO_ACTION).any() or not np.isin(b, list(_ACTIONS)).all() or not np.isin(c, list(SOURCES)).all():
                return False
        return True

    # -- the span at once ---------------------------------------------------------

    def _map(self, win: dict[str, np.ndarray], *, final: bool) -> None:
        s = self.s
        t = win["t"]
        n = len(t)
        if n == 0:
            return
        is_step = win["kind"] == STEP
        csum = np.cumsum(is_step)
        if final:
            ready, known_at = n, np.full(n, csum[-1])
        else:
            # a row leaves the delay window once a row more than 2x the tolerance later
            # arrives; the steps read by then (that row's included) are what it can land on
            first_after = np.searchsorted(t, t + s.delay_ns, side="right")
            ready = int(np.searchsorted(first_after, n, side="left"))
            known_at = csum[np.minimum(first_after[:ready], n - 1)]
        stamps_all = np.concatenate([self.known_stamps, win["stamp"][is_step]])
        indexes_all = np.concatenate([self.known_indexes, win["a"][is_step]])
        near = nearest_known(stamps_all, indexes_all, len(self.known_stamps) + known_at, win["stamp"][:ready], s.tol_ns)
        fed = len(self.known_stamps) + (int(csum[ready - 1]) if ready else 0)
        self.known_stamps, self.known_indexes = stamps_all[:fed][-RECENT_STEPS:], indexes_all[:fed][-RECENT_STEPS:]
        self.held = {c: v[ready:] for c, v in win.items()}
        if ready:
            self._rows({c: v[:ready] for c, v in win.items()}, near)

    def _rows(self, w: dict[str, np.ndarray], near: np.ndarray) -> None:
        """The emitted rows, in log order, straight into the batcher's columns."""
        s, stats, labels, own = self.s, self.s.stats, self.s.labels, self.s.own
        poses = w["kind"] == POSE
        length = 2.5 * _ROBOT_RADIUS
        vx, vy = length * np.cos(w["yaw"]), -length * np.sin(w["yaw"])
        carried = np.asarray(s.trajectory, dtype=np.float32).reshape(-1, 2)
        seq = np.concatenate([carried, np.stack([w["x"][poses], -w["y"][poses]], axis=1).astype(np.float32)])
        if poses.any():
            xs, ys = w["x"][poses], w["y"][poses]
            s._grow_extent(float(xs.min()), float(ys.min()))
            s._grow_extent(float(xs.max()), float(ys.max()))
        cache: dict[tuple[str, str, bool, bool], Any] = {}
        out = s.out

        def put(
            entity: str,
            kind: str,
            names: tuple[str, ...],
            tt: int,
            st: int | None,
            ep: int | None,
            values: tuple[Any, ...],
        ) -> None:
            key = (entity, kind, st is not None, ep is not None)
            r = cache.get(key)
            if r is None:
                r = cache[key] = out.rows_for(entity, kind, key[2], key[3], names)
            r.log_time_ns.append(tt)
            if st is not None:
                r.step.append(st)
            if ep is not None:
                r.episode.append(ep)
            f = r.fields
            for name, v in zip(names, values):
                f[name].append(v)

        def extend(entity: str, kind: str, names: tuple[str, ...], rows: list[tuple[Any, ...]]) -> None:
            """Rows of one entity that only poses write (so nothing else comes between)."""
            if not rows:
                return
            if any(r[1] is None or r[2] is None for r in rows):
                for tt, st, ep, *values in rows:
                    put(entity, kind, names, tt, st, ep, tuple(values))
                return
            cols = list(zip(*rows))
            r = cache.get((entity, kind, True, True)) or out.rows_for(entity, kind, True, True, names)
            r.log_time_ns.extend(cols[0])
            r.step.extend(cols[1])
            r.episode.extend(cols[2])
            for name, column in zip(names, cols[3:]):
                r.fields[name].extend(column)

        robot: list[tuple[Any, ...]] = []  # the robot's markers, sent after the loop
        strips: list[tuple[str, list[tuple[Any, ...]]]] = []  # (piece, its rows), in order
        episode, open_step, piece, pieces = s.episode, s.step, s.piece, s.pieces
        piece_entity = f"{bp.TRAJECTORY}/{piece}"
        start, end = 0, len(carried)  # the trajectory so far: seq[start:end]
        robot_color, path_color = COLORS["robot"], COLORS["path"]
        n_steps = n_labels = n_poses = n_actions = n_episodes = n_disagree = 0

        if s._label_sources is None:
            s._label_sources = sorted({src for per_step in labels.values() for src in per_step})
        label_sources, own_sources = s._label_sources, s._own_sources

        def close(index: int, log_time_ns: int) -> None:
            nonlocal n_disagree
            said = own.pop(index, {})
            for src in sorted(own_sources - set(said)):  # as LogStreamer._close_step: each step its own value
                put(LANE[src], "state", _STATE, log_time_ns, index, episode, (NO_VALUE,))
            lab = labels.get(index)
            if lab:
                said.update({src: r.action for src, r in lab.items()})
            if own:
                for k in [k for k in own if k < index]:
                    del own[k]
            if len(said) < 2:
                return
            key = tuple(sorted(said.items()))
            verdict = self._agreement.get(key)
            if verdict is None:
                if len(set(said.values())) == 1:
                    verdict = ("agree", None)
                else:
                    detail = " ".join(f"{SOURCE_NAME[src]}={ACTION_NAME[a]}" for src, a in key)
                    verdict = (f"disagree: {detail}", detail)
                self._agreement[key] = verdict
            put(bp.AGREEMENT, "state", _STATE, log_time_ns, index, episode, (verdict[0],))
            if verdict[1] is not None:
                put(
                    bp.EVENTS,
                    "text",
                    _TEXT,
                    log_time_ns,
                    index,
                    episode,
                    (f"step {index}: sources disagree: {verdict[1]}", "WARN"),
                )
                n_disagree += 1

        cols = [w[c].tolist() for c in ("t", "kind", "a", "b", "c", "x", "y", "conf", "blocked", "obj")]
        for tt, kind, a, b, c, x, y, conf, blocked, obj, st, ux, uy in zip(
            *cols, near.tolist(), vx.tolist(), vy.tolist()
        ):
            if kind == STEP:
                if open_step is not None:
                    close(*open_step)
                open_step = (a, tt)
                n_steps += 1
                lab = labels.get(a) or {}
                for src, label in sorted(lab.items()):
                    put(LANE[src], "state", _STATE, tt, a, episode, (ACTION_TEXT[label.action, bool(label.blocked)],))
                n_labels += len(lab)
                for src in label_sources:  # as LogStreamer._on_step
                    if src not in lab:
                        put(LANE[src], "state", _STATE, tt, a, episode, (NO_VALUE,))
            elif kind == POSE:
                step = None if st < 0 else st
                robot.append((tt, step, episode, (x, -y), (ux, uy), robot_color, _ROBOT_RADIUS, "robot"))
                if end - start >= TRAJECTORY_PIECE:
                    start = end - 1
                    piece += 1
                    piece_entity = f"{bp.TRAJECTORY}/{piece}"
                if piece_entity not in pieces:
                    pieces.append(piece_entity)
                end += 1
                if not strips or strips[-1][0] != piece_entity:
                    strips.append((piece_entity, []))
                strips[-1][1].append((tt, step, episode, seq[start:end], path_color, 0.02))
                n_poses += 1
            elif kind == ACTION:
                source, action = SOURCES[c], _ACTIONS[b]
                own.setdefault(a, {})[source] = action
                own_sources.add(source)
                put(LANE[source], "state", _STATE, tt, a, episode, (ACTION_TEXT[action, bool(blocked)],))
                extra = (" (blocked)" if blocked else "") + (f" p={conf:.2f}" if conf < 1.0 else "")
                put(
                    bp.EVENTS,
                    "text",
                    _TEXT,
                    tt,
                    a,
                    episode,
                    (f"step {a}: {SOURCE_NAME[source]} {ACTION_NAME[action]}{extra}", "INFO"),
                )
                n_actions += 1
            else:
                msg = obj
                index = int(msg.index)
                outcome = Outcome(msg.outcome) if msg.outcome in Outcome._value2member_map_ else Outcome.RUNNING
                episode = index
                step = None if st < 0 else st
                if step is None and open_step is not None:
                    step = open_step[0]
                begin = (msg.start.x, msg.start.y, msg.start.theta)
                goal = (msg.goal.x, msg.goal.y, msg.goal.theta)
                if outcome == Outcome.RUNNING:
                    for entity in pieces:  # hide the last episode's path; this one's redraws the pieces
                        strips.append((entity, [(tt, step, episode, NO_STRIP, path_color, 0.02)]))
                    start, piece, pieces = end, 0, []
                    piece_entity = f"{bp.TRAJECTORY}/0"
                text, level = episode_text(index, outcome, msg, begin, goal)
                s._grow_extent(goal[0], goal[1])
                s._grow_extent(begin[0], begin[1])
                for entity, (px, py, yaw), what, radius in (
                    (bp.GOAL, goal, "goal", 0.06),
                    (bp.START, begin, "start", 0.04),
                ):
                    ln = 2.5 * radius
                    put(
                        entity,
                        "marker",
                        _MARKER,
                        tt,
                        step,
                        episode,
                        ((px, -py), (ln * math.cos(yaw), -ln * math.sin(yaw)), COLORS[what], radius, what),
                    )
                put(bp.OUTCOME, "state", _STATE, tt, step, episode, (outcome.name,))
                put(bp.EVENTS, "text", _TEXT, tt, step, episode, (text, level))
                n_episodes += 1
        extend(bp.ROBOT, "marker", _MARKER, robot)
        for entity, rows in strips:
            extend(entity, "strip", _STRIP, rows)
        s.episode, s.step, s.piece, s.pieces = episode, open_step, piece, pieces
        s.trajectory = [tuple(p) for p in seq[start:end].tolist()]
        stats.messages += len(cols[0])
        stats.steps += n_steps
        stats.labels += n_labels
        stats.poses += n_poses
        stats.actions += n_actions
        stats.episodes += n_episodes
        stats.disagreements += n_disagree
        out.settle()
