"""A sim robot served over a real zenoh link on 127.0.0.1 (free ports, scouting off), and the
bounded waits the link tests share."""

from __future__ import annotations

import socket
import time
from typing import Any, Callable

from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.controller import DriveConfig
from legnav.robot_link.safety import SafetyConfig
from legnav.robot_link.session import SessionConfig
from legnav.robot_link.sim_adapter import SimAdapter
from legnav.schemas import Action

KEY_OF = {Action.FORWARD: "w", Action.BACKWARD: "s", Action.LEFT: "a", Action.RIGHT: "d", Action.STAY: " "}


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def until(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve(world: Any, start: Any, ep: str, *, period_s: float = 0.2, **agent_kw: Any) -> Agent:
    safety = agent_kw.pop("safety", SafetyConfig())
    cfg = AgentConfig(session=SessionConfig(listen=(ep,)), safety=safety, frame_rate_hz=20, **agent_kw)
    return Agent(SimAdapter(world, start, action_period_s=period_s), cfg).start()


def drive_config(ep: str, **kw: Any) -> DriveConfig:
    return DriveConfig(session=SessionConfig(connect=(ep,), lease_s=0.5), connect_timeout_s=5.0, **kw)


CONTROLLER_SCRIPT = r"""
import sys, time
from legnav.robot_link.controller import Controller, DriveConfig
from legnav.robot_link.session import SessionConfig
from legnav.schemas import Action
ctl = Controller(DriveConfig(session=SessionConfig(connect=(sys.argv[1],), lease_s=0.5))).start()
print("connected", flush=True)
for _ in range(300):  # hold FORWARD, as a held key would
    ctl.send(Action.FORWARD)
    time.sleep(0.1)
"""
