"""Robot link over real zenoh sessions on 127.0.0.1 (random ports, scouting off):
teleop to a goal in the sim, autonomy, a killed controller, malformed and stale
commands, and the recorded run replaying. Every wait is bounded."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from legnav.log.reader import LogReader
from legnav.log.steps import read_steps
from legnav.robot_link import codec, keys
from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.autonomy import FixedPolicy
from legnav.robot_link.controller import Controller
from legnav.robot_link.safety import SafetyConfig
from legnav.robot_link.session import SessionConfig, open_session
from legnav.schemas import Action, LogKind, Outcome, Source, messages, topics
from legnav.schemas.messages import stamp_ns
from linkrig import CONTROLLER_SCRIPT, KEY_OF, drive_config, free_endpoint, serve, until


def test_teleop_drives_sim_robot_to_goal_and_the_run_replays(world: Any, tmp_path: Path) -> None:
    start, goal = world.sample_task(np.random.default_rng(3), 5)
    path = world.shortest_path(start, goal)
    ep, log = free_endpoint(), tmp_path / "run.mcap"
    agent = serve(world, start, ep)
    try:
        ctl = Controller(drive_config(ep, record=log, goal_pose=world.pose(goal)))
        ctl.start()
        states = [start]
        for i, action in enumerate(path):
            assert ctl.press(KEY_OF[action])
            # the robot executed command i before the next key (status comes back over the link)
            assert ctl.wait_status(lambda s, i=i: s.executed == i + 1 and s.last_sequence == i, 3.0) is not None
            states.append(world.move(states[-1], action)[0])
            assert until(lambda: ctl.pose == pytest.approx(world.pose(states[-1])), 2.0)
            assert ctl.status is not None and ctl.wait_frame(ctl.status.stamp_ns, 2.0)  # look, then press
        assert agent.adapter.state == goal  # type: ignore[attr-defined]
        assert not ctl.press("y")  # operator: goal reached
        ctl.close()
    finally:
        agent.close()

    # the recorded run: kind robot, one step per key with its frame, pose and TELEOP action
    with LogReader(log) as r:
        assert r.metadata is not None and r.metadata.kind == LogKind.ROBOT
        assert (
            r.metadata.cameras()
            == [
                "robot",
            ]
            and r.metadata.world == "navworld"
        )
        episodes = [msg for _, msg in r.decoded([topics.EPISODE])]
    assert [e.outcome for e in episodes] == [Outcome.RUNNING, Outcome.SUCCESS]
    assert episodes[-1].steps_taken == len(path)
    steps = read_steps(log)
    assert [s.index for s in steps] == list(range(len(path)))
    for s, action, state in zip(steps, path, states):
        rec = s.action()
        assert rec is not None and rec.action == action and rec.source == Source.TELEOP
        assert "robot" in s.frames and s.frames["robot"].data == world.jpeg(state, "robot")
        assert s.pose == pytest.approx(world.pose(state))

    # and it replays like any other log
    from legnav.replay.rerun_replay import ReplayOptions
    from legnav.replay.rerun_sinks import replay_save

    stats = replay_save([log], tmp_path / "run.rrd", ReplayOptions(progress=False))
    assert stats.steps == len(path) and stats.frames["robot"] >= len(path)


def test_autonomy_sends_policy_commands_and_teleop_overrides(world: Any, tmp_path: Path) -> None:
    start = world.states()[0]
    ep = free_endpoint()
    agent = serve(world, start, ep, period_s=0.1)
    policy = FixedPolicy(Action.LEFT, horizon=4)
    goal = world.render(world.states()[1], "chest")
    try:
        with Controller(
            drive_config(ep, decide_every_s=0.1, view_save=tmp_path / "view.rrd"), policy=policy, goal_rgb=goal
        ) as ctl:
            assert policy.goal is goal
            ctl.set_autonomy(True)
            assert ctl.wait_status(lambda s: s.executed >= 3 and s.last_source == Source.POLICY, 5.0)
            ctl.press("w")  # teleop wins immediately and holds autonomy off for one period
            teleop = ctl.wait_status(lambda s: s.last_source == Source.TELEOP, 2.0)
            assert teleop is not None and teleop.last_action == Action.FORWARD
            # autonomy resumes: a POLICY command executed after the teleop one (not a late
            # status of one before it, which a loaded machine can deliver after the key)
            assert ctl.wait_status(lambda s: s.last_source == Source.POLICY and s.executed > teleop.executed, 3.0)
            ctl.set_autonomy(False)
            sent = list(ctl.sent)
    finally:
        agent.close()
    sources = [s for _, _, s in sent]
    assert sources.count(Source.TELEOP) == 1 and sources.count(Source.POLICY) >= 4
    assert all(a == Action.LEFT for _, a, s in sent if s == Source.POLICY)
    assert policy.calls >= 4
    # the robot turned left once per POLICY command it executed
    n_left = sum(1 for _, a, s in sent if s == Source.POLICY)
    assert agent.status.executed == len(sent) and n_left == len(sent) - 1

    # the live view was saved and holds the robot camera, the goal and the plan
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(tmp_path / "view.rrd").stream().to_chunks()}
    assert {"/robot/robot", "/goal", "/plan"} <= entities


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGSTOP], ids=["killed", "frozen"])
def test_killed_or_frozen_controller_stops_robot_within_1s(world: Any, sig: int) -> None:
    """SIGKILL closes the socket (liveliness goes at once); SIGSTOP leaves it open
    and silent, so only the lease (0.5 s) or the action's end can stop the robot."""
    ep = free_endpoint()
    fresh = __import__("threading").Event()
    agent = serve(world, world.states()[0], ep, period_s=1.0)
    agent.on_command = lambda cmd, rx: fresh.set()
    proc = subprocess.Popen(
        [sys.executable, "-c", CONTROLLER_SCRIPT, ep], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        assert until(lambda: agent.status.executed >= 5 and agent.watchdog.moving, 20.0)
        fresh.clear()
        assert fresh.wait(2.0)  # kill right after a command: the worst case for a timeout
        t_kill = time.monotonic()
        proc.send_signal(sig)
        assert until(lambda: not agent.watchdog.moving, 2.0, step_s=0.002)
        stopped_after_s = time.monotonic() - t_kill
        executed = agent.status.executed
        assert stopped_after_s <= 1.0, f"robot still moving {stopped_after_s:.3f} s after the kill"
        reason = agent.status.stop_reason
        assert reason in (codec.StopReason.CONTROLLER_LOST, codec.StopReason.DONE)
        assert agent.status.last_action == Action.STAY
        time.sleep(0.3)
        assert agent.status.executed == executed  # nothing ran after the stop
    finally:
        proc.kill()
        proc.wait(5)
        agent.close()
    print(f"stopped {stopped_after_s * 1000:.0f} ms after signal {sig} ({reason.name})")


def test_malformed_stale_replayed_and_unknown_commands_are_rejected_and_counted(world: Any) -> None:
    ep = free_endpoint()
    agent = serve(
        world,
        world.states()[0],
        ep,
        period_s=1.0,
        safety=SafetyConfig(allowed_controllers=frozenset({"pilot", "intruder"}) - {"intruder"}),
    )
    rogue = open_session(SessionConfig(connect=(ep,)))
    try:
        token = rogue.liveliness().declare_token(keys.controller_alive("laikago", "pilot", "s1"))
        pub = rogue.declare_publisher(keys.cmd("laikago"))
        assert until(lambda: ("pilot", "s1") in agent.gate.live, 3.0)

        def cmd(seq: int, *, age_s: float = 0.0, controller: str = "pilot", action: Action = Action.FORWARD) -> bytes:
            return codec.encode_command(
                action=action,
                source=Source.TELEOP,
                sequence=seq,
                stamp_ns=time.time_ns() - int(age_s * 1e9),
                controller=controller,
                session="s1",
            )

        pub.put(cmd(0))
        assert until(lambda: agent.status.executed == 1 and agent.watchdog.moving, 2.0)
        # garbage while moving: counted, logged, and the robot stops at once
        pub.put(b"\x00\x01\x00\x00garbage")
        assert until(lambda: agent.status.malformed == 1, 2.0)
        assert not agent.watchdog.moving and agent.status.stop_reason == codec.StopReason.MALFORMED
        bad_source = messages.nav_action(time.time_ns(), 9, Action.LEFT, Source.EXPERT)
        bad_source.header.frame_id = "pilot/s1"
        from legnav.schemas import serialize

        for payload in (b"", b"\xff" * 7, cmd(1)[:-5], serialize(bad_source, topics.ACTION_TYPE)):
            pub.put(payload)
        pub.put(cmd(2, age_s=2.0))  # stale: 2 s old
        pub.put(cmd(3, age_s=-2.0))  # from the future
        pub.put(cmd(0))  # replayed sequence
        pub.put(cmd(4, controller="intruder"))  # not allowed (and no token: the allow list is checked first)
        assert until(lambda: agent.status.rejected_controller == 1, 2.0)
        st = agent.status
        assert (st.malformed, st.rejected_stale, st.rejected_sequence, st.rejected_controller) == (5, 2, 1, 1)
        assert st.executed == 1 and agent.adapter.moves == 1  # type: ignore[attr-defined]
        # the agent survived all of it: a fresh command still runs
        pub.put(cmd(5, action=Action.LEFT))
        assert until(lambda: agent.status.executed == 2 and agent.status.last_action == Action.LEFT, 2.0)
        # a controller whose liveliness the robot cannot see is not obeyed
        token.undeclare()
        assert until(lambda: ("pilot", "s1") not in agent.gate.live, 3.0)
        assert not agent.watchdog.moving and agent.status.stop_reason == codec.StopReason.CONTROLLER_LOST
        pub.put(cmd(6))
        assert until(lambda: agent.status.rejected_no_token == 1, 2.0) and agent.status.rejected_controller == 1
        assert agent.status.executed == 2
        pub.undeclare()
    finally:
        rogue.close()
        agent.close()


def test_status_and_frames_cross_the_link_as_log_schemas(world: Any) -> None:
    """A foreign (non-legnav) client needs only zenoh + the CDR schemas."""
    ep = free_endpoint()
    agent = serve(world, world.states()[0], ep)
    client = open_session(SessionConfig(connect=(ep,)))
    try:
        with client.declare_subscriber(keys.camera("laikago", "robot"), zenoh.handlers.RingChannel(1)) as frames:
            sample = None
            deadline = time.monotonic() + 3.0
            while sample is None and time.monotonic() < deadline:
                sample = frames.try_recv()
                time.sleep(0.01)
        assert sample is not None
        from legnav.schemas import deserialize

        img = deserialize(sample.payload.to_bytes(), topics.IMAGE_TYPE)
        assert img.format == "jpeg" and img.header.frame_id == "robot"
        assert bytes(img.data) == world.jpeg(world.states()[0], "robot")
        assert abs(time.time_ns() - stamp_ns(img)) < 2e9
        replies = list(client.get(keys.info("laikago"), timeout=2.0))
        info = __import__("json").loads(replies[0].ok.payload.to_bytes())
        assert info["robot"] == "laikago" and info["rig"][0]["name"] == "robot" and info["world"] == "navworld"
        alive = list(client.liveliness().get(keys.alive("laikago"), timeout=2.0))
        assert [str(r.ok.key_expr) for r in alive] == [keys.alive("laikago")]
    finally:
        client.close()
        agent.close()


def test_camera_robot_turns_commands_into_1s_velocities(tmp_path: Path) -> None:
    """The real-robot seam: a video-file camera, and each command a constant
    velocity for one action period, then (0, 0) from the agent's watchdog."""
    import cv2

    from legnav.robot_link.camera_adapter import CameraAdapter

    video = tmp_path / "cam.avi"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(10):
        out.write(np.full((48, 64, 3), 20 * i, np.uint8))
    out.release()
    calls: list[tuple[float, float, float]] = []
    adapter = CameraAdapter(
        str(video), lambda v, w: calls.append((time.monotonic(), v, w)), image_size=32, action_period_s=0.4
    )
    ep = free_endpoint()
    agent = Agent(adapter, AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=20)).start()
    try:
        with Controller(drive_config(ep)) as ctl:
            assert ctl.wait_frame(0, 3.0)
            t0 = time.monotonic()
            ctl.press("w")
            assert until(lambda: len(calls) >= 2, 2.0)
    finally:
        agent.close()
    (t_go, v, w), (t_stop, v0, w0) = calls[0], calls[1]
    assert v == pytest.approx(0.2 / 0.4) and w == 0.0 and (v0, w0) == (0.0, 0.0)
    assert 0.35 <= t_stop - t_go <= 0.55 and t_go - t0 < 0.2


def test_autonomy_with_a_small_untrained_mpc_policy_records_policy_actions(world: Any, tmp_path: Path) -> None:
    import torch

    from legnav.learning.models.imitation import UPN, UPNConfig
    from legnav.learning.models.mpc import MPCPolicy

    torch.manual_seed(0)
    upn = UPN(
        UPNConfig(
            encoder="pixels", feature_dim=32, image_size=32, latent_dim=8, hidden_dim=16, horizon=3, mpc_inner_steps=4
        )
    )
    policy = MPCPolicy(upn, threads=1)
    ep, log = free_endpoint(), tmp_path / "auto.mcap"
    start, goal = world.sample_task(np.random.default_rng(1), 3)
    agent = serve(world, start, ep, period_s=0.15)
    try:
        with Controller(drive_config(ep, record=log), policy=policy, goal_rgb=world.render(goal, "chest")) as ctl:
            ctl.set_autonomy(True)
            assert ctl.wait_status(lambda s: s.executed >= 3, 10.0) is not None
            ctl.set_autonomy(False)
    finally:
        agent.close()
    assert len(policy.latencies_s) >= 3
    steps = read_steps(log)
    recs = [s.action() for s in steps]
    assert len(steps) >= 3 and all(r is not None and r.source == Source.POLICY for r in recs)
    assert all(0.0 < r.confidence <= 1.0 for r in recs if r is not None)
    assert all("robot" in s.frames for s in steps)
