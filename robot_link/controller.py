"""The controller side: teleop plus autonomy, a live view, and a recording.

Teleop always overrides: a key press is sent at once and holds autonomy off
for one action period. Autonomy runs the policy on the newest robot-camera
frame captured after the previous action ended, and sends its first action
(source POLICY). When the policy says it has arrived (`done`) the controller
sends a STAY instead (its confidence the policy's belief that it is at the
goal), turns autonomy off and ends the run (`ended`): the episode record's
outcome is then SUCCESS, the policy's claim, as `y` is the operator's. Every
frame, pose and status received and every command sent goes to the tap (a log
of kind `robot`) when recording.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import secrets
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import zenoh

from ..errors import LinkError
from ..schemas import Action, CameraSpec, LogKind, LogMetadata, Outcome, Role, Source
from . import keys, qos, teleop
from .autonomy import Policy, decode_rgb
from .codec import Status, decode_frame, decode_pose, decode_status, encode_command
from .session import DEFAULT_CONNECT, SessionConfig, open_session

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class DriveConfig:
    robot_id: str = "laikago"
    controller_id: str = "drive"
    session: SessionConfig = SessionConfig(connect=(DEFAULT_CONNECT,), lease_s=0.5)
    """A short lease: a killed controller's liveliness goes within ~0.5 s and the robot stops."""
    record: Path | None = None
    """Record the run (kind `robot`) to this MCAP file."""
    overwrite: bool = False
    decide_every_s: float | None = None
    """Autonomy cadence; None: the robot's action period; 0: every new frame."""
    connect_timeout_s: float = 5.0
    view_spawn: bool = False
    view_save: Path | None = None
    goal_pose: tuple[float, float, float] | None = None
    """Written into the episode record when known (sim runs)."""
    step_limit: int | None = None
    """Autonomy moves at most this many times; then the policy is asked once more whether it
    has arrived, and autonomy ends (the eval harness's step limit). None: no limit."""

    def __post_init__(self) -> None:
        keys.check_id("robot", self.robot_id)
        keys.check_id("controller", self.controller_id)
        if self.step_limit is not None and self.step_limit < 0:
            raise ValueError(f"step_limit must be >= 0, got {self.step_limit}")


class Controller:
    """Drive one robot. `start()` connects (or raises LinkError), `close()` ends."""

    def __init__(
        self,
        config: DriveConfig = DriveConfig(),
        *,
        policy: Policy | None = None,
        goal_rgb: np.ndarray | None = None,
        goal_jpeg: bytes | None = None,
        observation: Callable[[bytes], np.ndarray] = decode_rgb,
    ) -> None:
        self.config = config
        self.policy = policy
        self.observation = observation
        """How a robot frame's JPEG becomes the policy's input (counted as policy compute)."""
        self.goal_rgb = goal_rgb
        self.goal_jpeg = goal_jpeg
        self.session_id = secrets.token_hex(4)
        self.robot_info: dict[str, Any] = {}
        self.autonomy = False
        self.outcome = Outcome.ABORTED
        """Written in the closing episode record; `y` (goal reached) sets SUCCESS."""
        self.status: Status | None = None
        self.pose: tuple[float, float, float] | None = None
        self.robot_alive = threading.Event()
        self.robot_lost = threading.Event()
        self.frames_received = 0
        self.sent: list[tuple[int, Action, Source]] = []
        self.decisions = 0
        self.policy_moves = 0
        """Moves autonomy has sent (a STAY for arrival is not one)."""
        self.arrival: float | None = None
        """The policy's belief that the robot was at the goal when it said it had arrived."""
        self.ended = threading.Event()
        """Autonomy ended the run: the policy said it had arrived, or its step limit was spent."""
        self.on_status: Callable[[Status], None] | None = None
        self._latest: dict[str, bytes] = {}
        self._changed = threading.Condition()
        self._send_lock = threading.Lock()
        self._seq = 0
        self._teleop_until = 0.0
        self._next_decision_ns = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._declared: list[Any] = []
        self._session: zenoh.Session | None = None
        self.tap: Any = None
        self.view: Any = None

    # -- lifecycle -----------------------------------------------------------

    def start(self) -> "Controller":
        cfg, rid = self.config, self.config.robot_id
        s = self._session = open_session(cfg.session)
        try:
            self._connect(s, rid)
        except BaseException:
            self.close()
            raise
        return self

    def _connect(self, s: zenoh.Session, rid: str) -> None:
        cfg = self.config
        # Our token first: the robot only obeys controllers whose liveliness it sees.
        self._declared.append(
            s.liveliness().declare_token(keys.controller_alive(rid, cfg.controller_id, self.session_id))
        )
        self._declared.append(s.liveliness().declare_subscriber(keys.alive(rid), self._on_robot_alive, history=True))
        where = ", ".join(cfg.session.connect) or "the --zenoh-config endpoints"
        if not self.robot_alive.wait(cfg.connect_timeout_s):
            raise LinkError(
                f"no robot {rid!r} at {where} within {cfg.connect_timeout_s:g} s "
                "(check --connect, --robot-id, and the credentials in --zenoh-config)"
            )
        self.robot_info = self._query_info(s, rid)
        theirs = self.robot_info.get("protocol")
        if theirs != keys.PROTOCOL_VERSION:
            raise LinkError(
                f"robot {rid!r} speaks link protocol {theirs}, this controller {keys.PROTOCOL_VERSION} "
                "(robot_link/PROTOCOL.md, section 8): update the side that is behind"
            )
        self.period_s = float(self.robot_info.get("action_period_s", 1.0))
        self._cmd_pub = s.declare_publisher(keys.cmd(rid), **qos.command_publisher())
        self._declared.append(self._cmd_pub)
        try:
            rig = tuple(CameraSpec(**c) for c in self.robot_info.get("rig", []))
        except (TypeError, ValueError) as e:
            raise LinkError(f"robot {rid!r} sent an invalid rig in {keys.info(rid)}: {e}") from None
        self.robot_camera = next((c.name for c in rig if c.role == Role.ROBOT), rig[0].name if rig else "robot")
        if cfg.record is not None:
            from .tap import LinkTap

            extra = {
                "robot_id": rid,
                "controller_id": cfg.controller_id,
                "link": where,
                "robot_info": json.dumps(self.robot_info),
            }
            goal_spec = (CameraSpec("goal", Role.HUMAN),) if self.goal_jpeg else ()
            meta = LogMetadata(
                kind=LogKind.ROBOT,
                rig=rig + goal_spec,
                world=str(self.robot_info.get("world", "")),
                seed=int(self.robot_info["seed"]) if str(self.robot_info.get("seed", "")).isdigit() else None,
                extra=extra,
            )
            self.tap = LinkTap(cfg.record, meta, overwrite=cfg.overwrite)
        if cfg.view_spawn or cfg.view_save is not None:
            from .view import LiveView

            self.view = LiveView(robot_id=rid, spawn=cfg.view_spawn, save=cfg.view_save)
            if self.goal_rgb is not None:
                self.view.goal(self.goal_rgb, time.time_ns())
        if self.policy is not None and self.goal_rgb is not None:
            self.policy.set_goal(self.goal_rgb)
        # Poses before frames: the robot puts each frame's pose just before the frame, so
        # every frame that reaches us has its pose on the way too (and in the recording).
        self._declared.append(s.declare_subscriber(keys.pose(rid), self._on_pose))
        self._declared.append(s.declare_subscriber(keys.status(rid), self._on_status))
        # The robot camera feeds the decision thread through a ring: one wake-up per
        # frame, never blocking zenoh, 17 s of 30 fps of slack for the tap. Other
        # cameras go straight to the tap.
        self._robot_frames: Any = s.declare_subscriber(
            keys.camera(rid, self.robot_camera), zenoh.handlers.RingChannel(512)
        )
        for cam in rig:
            if cam.name != self.robot_camera:
                self._declared.append(
                    s.declare_subscriber(keys.camera(rid, cam.name), functools.partial(self._take_frame, cam.name))
                )
        t = threading.Thread(target=self._decide_loop, name="legnav-drive-decide", daemon=True)
        t.start()
        self._threads.append(t)
        # Connected once a robot frame and a pose are in: a key pressed at once answers
        # that frame (a step stamped at its capture, where its pose is), not the send time,
        # which a pose after the step's own move could lie nearer to.
        self._wait(lambda: self.pose is not None and self.robot_camera in self._latest, min(2.0, cfg.connect_timeout_s))
        if self.tap is not None:
            if self.goal_jpeg:
                self.tap.image("goal", time.time_ns(), self.goal_jpeg)
            self.tap.episode(
                start=self.pose or (0.0, 0.0, 0.0),
                goal=cfg.goal_pose or (0.0, 0.0, 0.0),
                goal_camera="goal" if self.goal_jpeg else "",
            )
        log.info("driving %s via %s as %s", rid, where, cfg.controller_id)

    def _query_info(self, s: zenoh.Session, rid: str) -> dict[str, Any]:
        for reply in s.get(keys.info(rid), timeout=self.config.connect_timeout_s):
            if reply.ok is not None:
                try:
                    return dict(json.loads(reply.ok.payload.to_bytes()))
                except ValueError:
                    break
        raise LinkError(f"robot {rid!r} is alive but did not answer {keys.info(rid)} (an ACL may deny queries)")

    def close(self, outcome: Outcome | None = None) -> None:
        """Leave the link (the robot stops at once: our liveliness goes), finish the log."""
        outcome = self.outcome if outcome is None else outcome
        if self._stop.is_set() and self._session is None and (self.tap is None or self.tap.writer.closed):
            return
        self._stop.set()
        if getattr(self, "_robot_frames", None) is not None:
            self._robot_frames.undeclare()  # ends the decision thread's recv()
            self._robot_frames = None
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        for d in reversed(self._declared):
            try:
                d.undeclare()
            except Exception:
                pass
        self._declared.clear()
        if self._session is not None:
            self._session.close()
            self._session = None
        if self.tap is not None:
            self.tap.episode(
                start=self._start_pose(),
                goal=self.config.goal_pose or (0.0, 0.0, 0.0),
                goal_camera="goal" if self.goal_jpeg else "",
                steps_taken=len(self.sent),
                outcome=outcome,
            )
            self.tap.close()
        if self.view is not None:
            self.view.close()
            self.view = None

    def _start_pose(self) -> tuple[float, float, float]:
        return self._first_pose if hasattr(self, "_first_pose") else (self.pose or (0.0, 0.0, 0.0))

    def __enter__(self) -> "Controller":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- commands ------------------------------------------------------------

    def send(
        self, action: Action, source: Source = Source.TELEOP, *, confidence: float = 1.0, observed_ns: int | None = None
    ) -> int:
        """Send one command now; returns its sequence number."""
        with self._send_lock:
            seq, data, now = self._send_locked(action, source, confidence)
        self._tap_command(data, seq, observed_ns, now)
        return seq

    def _send_locked(self, action: Action, source: Source, confidence: float) -> tuple[int, bytes, int]:
        """Under `_send_lock`: number, record and put one command.

        Recorded in `sent` before the put: once it is on the wire the robot can
        execute it and its status can come back (and be acted on) before `put`
        returns to this thread, so whoever sees the status must find it in `sent`.
        """
        seq = self._seq
        self._seq += 1
        now = time.time_ns()
        data = encode_command(
            action=Action(action),
            source=source,
            sequence=seq,
            stamp_ns=now,
            controller=self.config.controller_id,
            session=self.session_id,
            confidence=confidence,
        )
        self.sent.append((seq, Action(action), source))
        try:
            self._cmd_pub.put(data)
        except BaseException:
            self.sent.pop()  # ours: appended under the lock we hold
            raise
        return seq, data, now

    def _tap_command(self, data: bytes, seq: int, observed_ns: int | None, sent_ns: int) -> None:
        """Record a sent command, stamped with the frame it answered (else the latest, else now)."""
        if self.tap is not None:
            self.tap.command(
                data, sequence=seq, observed_ns=observed_ns or self._latest_stamp() or sent_ns, sent_ns=sent_ns
            )

    def press(self, key: str) -> bool:
        """Handle one teleop key; False means quit."""
        if key in teleop.QUIT:
            return False
        if key == teleop.SUCCESS:
            self.outcome = Outcome.SUCCESS
            return False
        if key == teleop.TOGGLE_AUTONOMY:
            self.set_autonomy(not self.autonomy)
        elif key in teleop.KEYMAP:
            self._teleop_until = time.monotonic() + self.period_s
            self.send(teleop.KEYMAP[key], Source.TELEOP)
        return True

    def set_autonomy(self, on: bool) -> None:
        if on and self.policy is None:
            log.warning("autonomy needs --goal, --fdn and --policy")
            return
        with self._send_lock:  # a decision being sent finishes first; none is sent after `off`
            self.autonomy = on
            self._next_decision_ns = 0

    # -- receiving (zenoh threads: no zenoh calls here) ----------------------

    def _on_robot_alive(self, smp: zenoh.Sample) -> None:
        if smp.kind == zenoh.SampleKind.PUT:
            self.robot_lost.clear()
            self.robot_alive.set()
        else:
            self.robot_lost.set()

    def _take_frame(self, camera: str, smp: zenoh.Sample) -> bytes:
        data = smp.payload.to_bytes()
        self.frames_received += 1
        if self.tap is not None:
            self.tap.frame(camera, data, time.time_ns())
        self._latest[camera] = data
        with self._changed:
            self._changed.notify_all()
        return data

    def _on_pose(self, smp: zenoh.Sample) -> None:
        data = smp.payload.to_bytes()
        if self.tap is not None:
            self.tap.pose(data, time.time_ns())
        try:
            _, pose = decode_pose(data)
        except ValueError:
            return
        if self.pose is None:
            self._first_pose = pose
        self.pose = pose
        with self._changed:
            self._changed.notify_all()

    def _on_status(self, smp: zenoh.Sample) -> None:
        data = smp.payload.to_bytes()
        if self.tap is not None:
            self.tap.status(data, time.time_ns())
        try:
            self.status = decode_status(data)
        except ValueError:
            return
        with self._changed:
            self._changed.notify_all()

    def _latest_stamp(self) -> int:
        data = self._latest.get(getattr(self, "robot_camera", ""))
        return decode_frame(data).stamp_ns if data else 0

    def latest_frame(self, camera: str | None = None) -> tuple[int, bytes] | None:
        """(stamp_ns, jpeg) of the newest frame of a camera (default the robot's)."""
        data = self._latest.get(camera or self.robot_camera)
        if data is None:
            return None
        f = decode_frame(data)
        return f.stamp_ns, f.jpeg

    def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(min(left, 0.05))
        return True

    def wait_frame(self, after_ns: int, timeout_s: float, camera: str | None = None) -> bool:
        """Block until a frame captured after `after_ns` has arrived (bounded)."""
        return self._wait(lambda: (f := self.latest_frame(camera)) is not None and f[0] > after_ns, timeout_s)

    def wait_status(self, predicate: Callable[[Status], bool], timeout_s: float) -> Status | None:
        """Block until a received status satisfies `predicate` (bounded)."""
        ok = self._wait(lambda: self.status is not None and predicate(self.status), timeout_s)
        return self.status if ok else None

    # -- autonomy ------------------------------------------------------------

    def _decide_loop(self) -> None:
        every = self.config.decide_every_s
        period_ns = int((self.period_s if every is None else every) * 1e9)
        handler = self._robot_frames.handler
        while not self._stop.is_set():
            try:
                data = self._take_frame(self.robot_camera, handler.recv())
            except zenoh.ZError:  # undeclared: closing
                return
            try:
                while (more := handler.try_recv()) is not None:  # catch up: decide on the newest only
                    data = self._take_frame(self.robot_camera, more)
            except zenoh.ZError:  # undeclared while catching up: closing
                return
            try:
                frame = decode_frame(data)
            except ValueError:
                continue
            self._decide(frame, period_ns)

    def _decide(self, frame: Any, period_ns: int) -> None:
        if self.view is not None:
            self.view.frame(self.robot_camera, frame.stamp_ns, frame.jpeg)
            if self.status is not None:
                self.view.status(frame.stamp_ns, self.status.line())
        if (
            not self.autonomy
            or self.policy is None
            or time.monotonic() < self._teleop_until
            or frame.stamp_ns < self._next_decision_ns
        ):
            return
        try:
            decision = self.policy.act(self.observation(frame.jpeg))
        except Exception:
            log.exception("policy failed; autonomy off")
            self.autonomy = False
            return
        done = bool(getattr(decision, "done", False))
        arrival = float(getattr(decision, "arrival", 0.0))
        limit = self.config.step_limit
        sent_ns = time.time_ns()
        with self._send_lock:  # checked and sent at once: `set_autonomy(False)` cannot fall between
            if not self.autonomy or time.monotonic() < self._teleop_until:
                return  # autonomy went off or a key press came while planning: teleop wins
            if not done and limit is not None and self.policy_moves >= limit:
                self.autonomy = False  # the last decision was only for arrival: no more moves
                self.ended.set()
                log.info("autonomy: step limit of %d moves spent; stopped", limit)
                return
            action, confidence = (
                (Action.STAY, arrival) if done else (Action(decision.action), float(decision.confidence))
            )
            seq, data, now = self._send_locked(action, Source.POLICY, confidence)
            self._next_decision_ns = sent_ns + period_ns
            if done:
                self.autonomy = False
                self.arrival = arrival
                self.outcome = Outcome.SUCCESS
            else:
                self.policy_moves += 1
        self._tap_command(data, seq, frame.stamp_ns, now)
        self.decisions += 1
        if self.view is not None:
            self.view.plan(frame.stamp_ns, [action] if done else list(decision.plan), "POLICY", confidence)
        if done:
            log.info("autonomy: the policy believes the robot is at the goal (belief %.2f); stopped", arrival)
            self.ended.set()
