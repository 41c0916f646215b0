"""The robot side: an agent around a RobotAdapter.

It publishes frames at a set rate, pose and status, holds the robot's
liveliness token, answers the `info` query, and executes commands that pass
the safety gate. Zenoh callbacks only enqueue (no zenoh calls inside them);
a command thread (blocked on the command FIFO) and a control thread (watchdog,
liveliness, queries, status) decide under one lock, so the adapter sees one
command at a time, and a slow camera never delays a command.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import queue
import threading
import time
from typing import Any, Callable

import zenoh

from ..schemas import Action
from . import keys, qos
from .adapter import RobotAdapter
from .codec import (
    Command,
    MalformedPayload,
    Status,
    StopReason,
    decode_command,
    encode_frame,
    encode_pose,
    encode_status,
)
from .safety import CommandGate, SafetyConfig, Verdict, Watchdog
from .session import DEFAULT_LISTEN, SessionConfig, open_session

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    robot_id: str = "laikago"
    session: SessionConfig = SessionConfig(listen=(DEFAULT_LISTEN,))
    safety: SafetyConfig = SafetyConfig()
    frame_rate_hz: float = 10.0
    """Frames per second per camera; 0: only when `publish_frames()` is called."""
    status_rate_hz: float = 2.0
    tick_s: float = 0.05
    """Control-loop tick when still (queries, status); a moving robot's stop is timed exactly."""

    def __post_init__(self) -> None:
        from ..errors import UsageError

        keys.check_id("robot", self.robot_id)
        if self.frame_rate_hz < 0 or self.frame_rate_hz > 240:
            raise UsageError(f"--frame-rate must be in [0, 240], got {self.frame_rate_hz}")


class Agent:
    """Serve one robot on the link. `start()`, then `close()` (or use `with`)."""

    def __init__(
        self,
        adapter: RobotAdapter,
        config: AgentConfig = AgentConfig(),
        *,
        on_command: Callable[[Command, int], None] | None = None,
    ) -> None:
        self.adapter = adapter
        self.config = config
        self.on_command = on_command
        """Called in the command thread after each executed command (cmd, receive ns)."""
        self.gate = CommandGate(config.safety)
        self.watchdog = Watchdog(
            action_period_s=adapter.action_period_s, command_timeout_s=config.safety.command_timeout_s
        )
        self.status = Status()
        self.frames_published = 0
        self._moves = 0
        """Commands executed, counted after the adapter moved and before the pose after it is stamped."""
        self._events: queue.SimpleQueue[tuple[str, Any, int]] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._status_lock = threading.Lock()
        self._control = threading.Lock()
        """Held while deciding: commands, liveliness, the watchdog and the adapter."""
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._protocol1: set[str] = set()
        """Controller ids holding a protocol-1 token (`controller/<id>`), to say why they are not obeyed."""
        self._told: set[tuple[str, str, bool]] = set()
        """(controller, session, protocol 1) already warned about (bounded: cleared past 256)."""

    # -- lifecycle -----------------------------------------------------------

    def start(self) -> "Agent":
        self._session = open_session(self.config.session)
        try:
            self._declare(self._session)
        except BaseException:
            self.close()
            raise
        return self

    def _declare(self, s: zenoh.Session) -> None:
        rid = self.config.robot_id
        self._frame_pubs = {
            c.name: s.declare_publisher(keys.camera(rid, c.name), **qos.frame_publisher()) for c in self.adapter.rig()
        }
        self._pose_pub = s.declare_publisher(keys.pose(rid), **qos.telemetry_publisher())
        self._status_pub = s.declare_publisher(keys.status(rid), **qos.telemetry_publisher())
        self._declared += [*self._frame_pubs.values(), self._pose_pub, self._status_pub]
        q = self._events
        # Commands: a ring (never blocks zenoh) drained by their own thread: one wake-up,
        # no queue hop. Not in _declared: close() undeclares it first, ending that recv().
        self._cmd_sub: Any = s.declare_subscriber(keys.cmd(rid), zenoh.handlers.RingChannel(256))
        for key in (keys.controllers(rid), keys.protocol1_controllers(rid)):
            self._declared.append(
                s.liveliness().declare_subscriber(
                    key,
                    lambda smp: q.put(("live", (str(smp.key_expr), smp.kind == zenoh.SampleKind.PUT), 0)),
                    history=True,
                )
            )
        self._queryable = s.declare_queryable(keys.info(rid), zenoh.handlers.FifoChannel(16))
        self._declared.append(self._queryable)
        self._token = s.liveliness().declare_token(keys.alive(rid))
        self._declared.append(self._token)
        self._spawn(self._control_loop, "legnav-agent-control")
        self._spawn(self._command_loop, "legnav-agent-commands")
        if self.config.frame_rate_hz > 0:
            self._spawn(self._frame_loop, "legnav-agent-frames")
        log.info("robot %s serving on %s", rid, ", ".join(self.config.session.listen) or "config endpoints")

    def _spawn(self, target: Callable[[], None], name: str) -> None:
        t = threading.Thread(target=target, name=name, daemon=True)
        t.start()
        self._threads.append(t)

    def close(self) -> None:
        """Stop the robot, say so, and leave the link. Idempotent."""
        if self._session is None:
            return
        self._stop.set()
        if getattr(self, "_cmd_sub", None) is not None:
            self._cmd_sub.undeclare()  # ends the command thread's recv()
            self._cmd_sub = None
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        self._halt(StopReason.SHUTDOWN)
        if getattr(self, "_status_pub", None) is not None:
            self._publish_status()
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared.clear()
        self._session.close()
        self._session = None
        self.adapter.close()

    def __enter__(self) -> "Agent":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- info ----------------------------------------------------------------

    def info(self) -> dict[str, Any]:
        """What a controller needs to record a proper log (the `info` reply)."""
        return {
            "protocol": keys.PROTOCOL_VERSION,
            "robot": self.config.robot_id,
            "rig": [c.to_json() for c in self.adapter.rig()],
            "action_period_s": self.adapter.action_period_s,
            "frame_rate_hz": self.config.frame_rate_hz,
            "max_command_age_s": self.config.safety.max_age_s,
            "command_timeout_s": self.config.safety.command_timeout_s,
            **self.adapter.describe(),
        }

    # -- frames --------------------------------------------------------------

    def publish_frames(self) -> int:
        """Capture, publish the pose, then one frame per camera; returns frames sent.
        The pose goes first so a controller has it when the frame it belongs to arrives.

        A capture during which a command ran is taken again (at most 3 times, else
        nothing is sent this round): its frames may show the robot before the move and
        yet be stamped after the pose the robot publishes once the move is made, and a
        recording would then show the robot stepping back."""
        for _ in range(3):
            moves = self._moves
            obs = self.adapter.capture()
            if self._moves == moves:
                break
        else:
            return 0
        self._pose_pub.put(encode_pose(obs.stamp_ns, obs.pose))
        for f in obs.frames:
            self._frame_pubs[f.camera].put(encode_frame(f.camera, f.stamp_ns, f.jpeg))
        self.frames_published += len(obs.frames)
        return len(obs.frames)

    def _frame_loop(self) -> None:
        period = 1.0 / self.config.frame_rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.publish_frames()
            except Exception:  # a camera hiccup must not take the link down
                log.exception("frame capture failed")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind: do not burst to catch up
                next_t, delay = time.monotonic(), 0.0
            self._stop.wait(max(0.0, delay))

    # -- control -------------------------------------------------------------

    def _control_loop(self) -> None:
        status_period = 1.0 / self.config.status_rate_hz if self.config.status_rate_hz > 0 else float("inf")
        next_status = time.monotonic()
        while not self._stop.is_set():
            timeout = self.config.tick_s
            deadline = self.watchdog.next_deadline()
            if deadline is not None:  # wake exactly when the running action must end
                timeout = max(0.0, min(timeout, deadline - time.monotonic()))
            try:
                kind, payload, rx_ns = self._events.get(timeout=timeout)
            except queue.Empty:
                kind = ""
            try:
                with self._control:
                    if kind == "live":
                        self._on_liveliness(*payload)
                    reason = self.watchdog.due(time.monotonic())
                    if reason is not None:
                        self._halt(reason)
                        self._publish_status()
                self._serve_queries()
                if time.monotonic() >= next_status:
                    next_status = time.monotonic() + status_period
                    self._publish_status()
            except Exception:  # never let one bad event end the agent
                log.exception("agent control loop error; stopping the robot")
                self._halt(StopReason.SHUTDOWN)

    def _command_loop(self) -> None:
        handler = self._cmd_sub.handler
        while not self._stop.is_set():
            try:
                sample = handler.recv()
            except zenoh.ZError:  # undeclared: the agent is closing
                return
            rx_ns = time.time_ns()
            try:
                with self._control:
                    self._on_command(sample.payload.to_bytes(), rx_ns)
            except Exception:  # never let one bad command end the agent
                log.exception("agent command error; stopping the robot")
                with self._control:
                    self._halt(StopReason.SHUTDOWN)

    def _on_command(self, payload: bytes, rx_ns: int) -> None:
        st = self.status
        try:
            cmd = decode_command(payload)
        except MalformedPayload as e:
            # Stop first, then count: whoever sees the count (status, tests) sees the stop.
            if self.watchdog.moving:
                self._halt(StopReason.MALFORMED)
            st.malformed += 1
            if st.malformed <= 10 or st.malformed % 100 == 0:
                log.warning("malformed command #%d (%d bytes): %s", st.malformed, len(payload), e)
            self._publish_status()
            return
        verdict = self.gate.check(cmd, rx_ns)
        if verdict is not Verdict.ACCEPT:
            if verdict is Verdict.STALE:
                st.rejected_stale += 1
            elif verdict is Verdict.SEQUENCE:
                st.rejected_sequence += 1
            elif verdict is Verdict.NO_TOKEN:
                st.rejected_no_token += 1
                self._explain_no_token(cmd)
            else:
                st.rejected_controller += 1
            log.debug("rejected %s command seq %d from %s", verdict.value, cmd.sequence, cmd.controller)
            self._publish_status()
            return
        try:
            if cmd.action == Action.STAY:
                self.adapter.stop()
                blocked = False
            else:
                blocked = self.adapter.execute(cmd.action)
        except Exception:
            log.exception("adapter failed to execute %s; stopping", cmd.action.name)
            self._halt(StopReason.SHUTDOWN)
            return
        finally:
            self._moves += 1  # (also for a failed one: it may have moved part way)
        self.watchdog.commanded(cmd.action, cmd.controller, time.monotonic(), cmd.session)
        with self._status_lock:
            st.controller = cmd.controller
            st.last_sequence = cmd.sequence
            st.last_action = cmd.action
            st.last_source = cmd.source
            st.blocked = blocked
            st.moving = self.watchdog.moving
            st.stop_reason = StopReason.COMMANDED if cmd.action == Action.STAY else StopReason.NONE
            st.executed += 1
        if self.on_command is not None:
            self.on_command(cmd, rx_ns)
        self._pose_pub.put(encode_pose(time.time_ns(), self.adapter.pose()))
        self._publish_status()

    def _explain_no_token(self, cmd: Command) -> None:
        """Say once per controller session why its commands are rejected, naming the
        protocol-1 token when that is what it holds."""
        protocol1 = cmd.controller in self._protocol1
        told = (cmd.controller, cmd.session, protocol1)
        if told in self._told:
            return
        if len(self._told) >= 256:
            self._told.clear()
        self._told.add(told)
        rid = self.config.robot_id
        if protocol1:
            log.warning(
                "controller %s holds the protocol-1 token %s; this robot speaks protocol %d and obeys a session "
                "only while it holds %s: its commands are counted as rejected_no_token",
                cmd.controller,
                f"{keys.root(rid)}/controller/{cmd.controller}",
                keys.PROTOCOL_VERSION,
                keys.controller_alive(rid, cmd.controller, cmd.session),
            )
        else:
            log.warning(
                "controller %s session %s holds no token %s: its commands are counted as rejected_no_token",
                cmd.controller,
                cmd.session,
                keys.controller_alive(rid, cmd.controller, cmd.session),
            )

    def _on_liveliness(self, key: str, alive: bool) -> None:
        old = keys.protocol1_controller_of(self.config.robot_id, key)
        if old is not None:
            (self._protocol1.add if alive else self._protocol1.discard)(old)
            return
        who = keys.controller_of(self.config.robot_id, key)
        if who is None:
            return
        if alive:
            self.gate.live.add(who)
            log.info("controller %s (session %s) connected", *who)
            return
        log.info("controller %s (session %s) went away", *who)
        if self.watchdog.controller_lost(*who):  # stop first: whoever sees the session gone sees the stop
            self._halt(StopReason.CONTROLLER_LOST)
            self._publish_status()
        self.gate.live.discard(who)

    def _halt(self, reason: StopReason) -> None:
        try:
            self.adapter.stop()
        finally:
            was_moving = self.watchdog.moving
            self.watchdog.stopped()
            with self._status_lock:
                if was_moving or reason in (StopReason.SHUTDOWN, StopReason.MALFORMED):
                    self.status.stop_reason = reason
                if was_moving:
                    self.status.last_action = Action.STAY
                self.status.moving = False
            if was_moving:
                log.info("robot stopped: %s", reason.name.lower())

    def _publish_status(self) -> None:
        with self._status_lock:
            self.status.stamp_ns = time.time_ns()
            data = encode_status(self.status)
        self._status_pub.put(data)

    def _serve_queries(self) -> None:
        while (query := self._queryable.try_recv()) is not None:
            with query:
                query.reply(keys.info(self.config.robot_id), json.dumps(self.info()).encode())
