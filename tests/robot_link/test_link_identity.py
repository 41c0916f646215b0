"""Commands are tied to the live session that sent them: another session holding a
token of the same controller id (a second driver, a viewer) neither keeps a dead
session's commands alive nor delays the stop. Real zenoh sessions on 127.0.0.1."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from typing import Any

import pytest

from legnav.robot_link import codec, keys
from legnav.robot_link.session import SessionConfig, open_session
from legnav.schemas import Action
from linkrig import CONTROLLER_SCRIPT, drive_config, free_endpoint, serve, until


def test_a_duplicate_controller_token_does_not_delay_the_stop(world: Any) -> None:  # noqa: F811
    ep = free_endpoint()
    fresh = threading.Event()
    agent = serve(world, world.states()[0], ep, period_s=1.0)
    agent.on_command = lambda cmd, rx: fresh.set()
    other = open_session(SessionConfig(connect=(ep,)))
    proc = subprocess.Popen(
        [sys.executable, "-c", CONTROLLER_SCRIPT, ep], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        assert until(lambda: agent.status.executed >= 5 and agent.watchdog.moving, 20.0)
        (driver,) = [s for c, s in agent.gate.live if c == "drive"]
        # another session declares tokens of the same controller id, as a viewer could
        decoy = other.liveliness().declare_token(keys.controller_alive("laikago", "drive", "decoy"))
        assert until(lambda: ("drive", "decoy") in agent.gate.live, 3.0)
        fresh.clear()
        assert fresh.wait(2.0)  # right after a command: a 1 s action has almost all of it to run
        t_kill = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        assert until(lambda: not agent.watchdog.moving, 2.0, step_s=0.001)
        stopped_after_s = time.monotonic() - t_kill
        assert agent.status.stop_reason == codec.StopReason.CONTROLLER_LOST
        assert stopped_after_s <= 0.1, f"stopped {stopped_after_s * 1000:.0f} ms after the driver died"
        assert until(lambda: ("drive", driver) not in agent.gate.live, 1.0) and ("drive", "decoy") in agent.gate.live
        # the dead session's commands are not obeyed, whatever the decoy holds
        pub = other.declare_publisher(keys.cmd("laikago"))
        executed = agent.status.executed
        pub.put(
            codec.encode_command(
                action=Action.FORWARD,
                source=codec.Source.TELEOP,
                sequence=10_000,
                stamp_ns=time.time_ns(),
                controller="drive",
                session=driver,
            )
        )
        assert until(lambda: agent.status.rejected_no_token >= 1, 2.0) and agent.status.rejected_controller == 0
        assert agent.status.executed == executed and not agent.watchdog.moving
        decoy.undeclare()
        pub.undeclare()
    finally:
        proc.kill()
        proc.wait(5)
        other.close()
        agent.close()
    print(f"stopped {stopped_after_s * 1000:.1f} ms after the driver died, a decoy token held")


def test_an_empty_session_id_is_malformed() -> None:
    from legnav.robot_link.codec import MalformedPayload, decode_command, encode_command

    for session in ("", "a/b", "x" * 65):
        payload = encode_command(
            action=Action.STAY, source=codec.Source.TELEOP, sequence=0, stamp_ns=1, controller="drive", session=session
        )
        with pytest.raises(MalformedPayload):
            decode_command(payload)


def test_the_ros2_bridge_names_of_the_keys() -> None:
    """What zenoh-bridge-ros2dds with namespace /legnav/<robot> calls each key, and the
    robot ids ROS 2 cannot name."""
    import pytest

    assert keys.ros2_topic("laikago", keys.camera("laikago", "robot")) == "/camera/robot"
    assert keys.ros2_topic("laikago", keys.cmd("laikago")) == "/cmd"
    assert keys.ros2_topic("laikago", keys.status("laikago")) == "/status"
    assert keys.ros2_topic("laikago", keys.pose("laikago")) == "/pose"
    for robot in ("laika-go", "7dog"):
        keys.check_id("robot", robot)  # the link allows them
        with pytest.raises(ValueError, match="not a ROS 2 name"):
            keys.ros2_topic(robot, keys.cmd(robot))


def test_a_protocol_1_controller_is_told_why_its_commands_are_not_obeyed(world: Any, caplog: Any) -> None:  # noqa: F811
    """A client written for protocol 1 declares `controller/<id>` (no session) and drives:
    the robot obeys none of it and says why, in the status it reads (`rejected_no_token`,
    not `rejected_controller`: it is allowed), in `info` (protocol 2) and in its log."""
    import json
    import logging

    import zenoh

    caplog.set_level(logging.WARNING, logger="legnav.robot_link.agent")
    ep = free_endpoint()
    agent = serve(world, world.states()[0], ep, period_s=1.0)
    old = open_session(SessionConfig(connect=(ep,)))
    try:
        token = old.liveliness().declare_token("legnav/laikago/controller/drive")
        statuses = old.declare_subscriber(keys.status("laikago"), zenoh.handlers.RingChannel(64))
        (reply,) = list(old.get(keys.info("laikago"), timeout=2.0))
        assert json.loads(reply.ok.payload.to_bytes())["protocol"] == 2 == keys.PROTOCOL_VERSION
        assert until(lambda: "drive" in agent._protocol1, 3.0)
        pub = old.declare_publisher(keys.cmd("laikago"))
        for seq in range(3):
            pub.put(
                codec.encode_command(
                    action=Action.FORWARD,
                    source=codec.Source.TELEOP,
                    sequence=seq,
                    stamp_ns=time.time_ns(),
                    controller="drive",
                    session="s1",
                )
            )
        seen: list[codec.Status] = []

        def told() -> bool:
            while (smp := statuses.try_recv()) is not None:
                seen.append(codec.decode_status(smp.payload.to_bytes()))
            return bool(seen) and seen[-1].rejected_no_token == 3

        assert until(told, 3.0), seen[-1:] if seen else "no status"
        st = seen[-1]
        assert (st.executed, st.rejected_controller, st.rejected_stale, st.rejected_sequence, st.malformed) == (0,) * 5
        assert not st.moving and agent.adapter.moves == 0  # type: ignore[attr-defined]
        said = [r.getMessage() for r in caplog.records if "rejected_no_token" in r.getMessage()]
        assert said == [
            "controller drive holds the protocol-1 token legnav/laikago/controller/drive; this robot speaks protocol 2 "
            "and obeys a session only while it holds legnav/laikago/controller/drive/s1: its commands are counted as "
            "rejected_no_token"
        ]
        token.undeclare()
        pub.undeclare()
        statuses.undeclare()
    finally:
        old.close()
        agent.close()


def test_a_controller_refuses_a_robot_of_another_protocol() -> None:
    """A robot that answers `info` with protocol 1 is refused in one line, before any command."""
    import json

    import zenoh

    from legnav.errors import LinkError
    from legnav.robot_link.controller import Controller

    ep = free_endpoint()
    robot = open_session(SessionConfig(listen=(ep,)))
    try:
        alive = robot.liveliness().declare_token(keys.alive("laikago"))
        info = robot.declare_queryable(keys.info("laikago"), zenoh.handlers.FifoChannel(4))
        cmds = robot.declare_subscriber(keys.cmd("laikago"), zenoh.handlers.RingChannel(8))
        stop = threading.Event()

        def answer() -> None:
            while not stop.is_set():
                q = info.try_recv()
                if q is None:
                    time.sleep(0.01)
                    continue
                with q:
                    q.reply(keys.info("laikago"), json.dumps({"protocol": 1, "robot": "laikago", "rig": []}).encode())

        t = threading.Thread(target=answer, daemon=True)
        t.start()
        with pytest.raises(LinkError) as e:
            Controller(drive_config(ep)).start()
        stop.set()
        t.join(2.0)
        assert str(e.value) == (
            "robot 'laikago' speaks link protocol 1, this controller 2 "
            "(robot_link/PROTOCOL.md, section 8): update the side that is behind"
        )
        assert cmds.try_recv() is None
        for d in (cmds, info, alive):
            d.undeclare()
    finally:
        robot.close()


def test_a_run_recorded_under_protocol_1_still_decodes_its_status(tmp_path: Any) -> None:
    """A log holds its own RobotStatus definition: one written before `rejected_no_token`
    was added is decoded by that definition (the field is absent), not misread by today's."""
    from mcap.writer import Writer

    from legnav.schemas import schema_text
    from legnav.log import LogReader

    text = schema_text(codec.STATUS_TYPE).decode()
    old_text = "\n".join(line for line in text.splitlines() if not line.startswith("uint32 rejected_no_token"))
    assert old_text != text and "rejected_no_token" not in old_text.split("=" * 80)[0]
    st = codec.Status(stamp_ns=5, controller="drive", executed=7, rejected_controller=2, malformed=1)
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema(codec.STATUS_TYPE, "ros2msg", old_text.encode())
        cid = w.register_channel("/status", "cdr", sid)
        w.add_message(cid, log_time=5, data=codec.encode_status(st)[:-4], publish_time=5)
        w.finish()
    with LogReader(path) as r:
        ((_, msg),) = list(r.decoded(["/status"]))
    assert (msg.controller, msg.executed, msg.rejected_controller, msg.malformed) == ("drive", 7, 2, 1)
    assert not hasattr(msg, "rejected_no_token")
    # and it goes to a ROS 2 bag under that definition
    from rosbags.rosbag2 import Reader as BagReader

    from legnav.convert.bags import convert

    convert(path, tmp_path / "old_bag")
    with BagReader(tmp_path / "old_bag") as bag:
        (conn,) = [c for c in bag.connections if c.topic == "/status"]
        assert "rejected_no_token" not in conn.msgdef.data
        ((_, _, raw),) = list(bag.messages([conn]))
    assert raw == codec.encode_status(st)[:-4]
