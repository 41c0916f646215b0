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
from test_link import CONTROLLER_SCRIPT, free_endpoint, serve, until, world  # noqa: F401 - the fixture


def test_a_duplicate_controller_token_does_not_delay_the_stop(world: Any) -> None:  # noqa: F811
    ep = free_endpoint()
    fresh = threading.Event()
    agent = serve(world, world.states()[0], ep, period_s=1.0)
    agent.on_command = lambda cmd, rx: fresh.set()
    other = open_session(SessionConfig(connect=(ep,)))
    proc = subprocess.Popen([sys.executable, "-c", CONTROLLER_SCRIPT, ep], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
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
        pub.put(codec.encode_command(action=Action.FORWARD, source=codec.Source.TELEOP, sequence=10_000,
                                     stamp_ns=time.time_ns(), controller="drive", session=driver))
        assert until(lambda: agent.status.rejected_controller >= 1, 2.0)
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
        payload = encode_command(action=Action.STAY, source=codec.Source.TELEOP, sequence=0, stamp_ns=1,
                                 controller="drive", session=session)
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
