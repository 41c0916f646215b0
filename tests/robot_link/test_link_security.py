"""The shipped lab security configs, for real: TLS with mutual authentication
(certificates from the shipped make_certs.sh), usrpwd and the ACL. Wrong
credentials, a missing client certificate, or a user without the command
permission cannot move the robot; a pilot can."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from legnav.errors import LinkError, UsageError
from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.controller import Controller, DriveConfig
from legnav.robot_link.session import SessionConfig, build_config
from legnav.robot_link.sim_adapter import SimAdapter
from legnav.schemas import Action

CONFIGS = Path(__file__).resolve().parents[2] / "robot_link" / "configs"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make certificates")


def free_endpoint(scheme: str = "tls") -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"{scheme}/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def lab(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A lab folder: certificates, credentials, and the shipped configs."""
    monkeypatch.chdir(tmp_path)
    subprocess.run(
        ["sh", str(CONFIGS / "make_certs.sh"), "robot", "pilot", "viewer"], check=True, capture_output=True, timeout=60
    )
    (tmp_path / "credentials.txt").write_text("pilot:pilot-secret\nviewer:viewer-secret\n")
    shutil.copy(CONFIGS / "lab.json5", tmp_path / "lab.json5")
    return tmp_path


def controller_config(lab: Path, name: str, *, user: str, password: str, cert: str | None) -> Path:
    text = (CONFIGS / "lab_controller.json5").read_text()
    text = text.replace('user: "pilot"', f'user: "{user}"').replace('"change-me-pilot"', f'"{password}"')
    if cert is None:  # no client certificate at all
        text = text.replace('connect_certificate: "pilot.pem",', "").replace(
            'connect_private_key: "pilot-key.pem",', ""
        )
    else:
        text = text.replace('"pilot.pem"', f'"{cert}.pem"').replace('"pilot-key.pem"', f'"{cert}-key.pem"')
    path = lab / f"{name}.json5"
    path.write_text(text)
    return path


class FakeWorld:
    """Two-state corridor: enough to see whether the robot moved."""

    rig = (__import__("legnav.schemas", fromlist=["CameraSpec"]).CameraSpec("robot", "robot", 0.9),)
    robot_camera = "robot"

    def move(self, s: int, a: Action) -> tuple[int, bool]:
        return (s + 1, False) if a == Action.FORWARD else (s, False)

    def pose(self, s: int) -> tuple[float, float, float]:
        return (0.2 * s, 0.0, 0.0)

    def jpeg(self, s: int, camera: str) -> bytes:
        import cv2
        import numpy as np

        return cv2.imencode(".jpg", np.full((16, 16, 3), 10 * s % 255, np.uint8))[1].tobytes()


def drive(ep: str, cfg: Path, controller_id: str = "drive", timeout_s: float = 3.0) -> Controller:
    return Controller(
        DriveConfig(
            session=SessionConfig(connect=(ep,), zenoh_config=cfg, lease_s=0.5),
            controller_id=controller_id,
            connect_timeout_s=timeout_s,
        )
    ).start()


def test_lab_acl_usrpwd_and_mtls(lab: Path) -> None:
    ep = free_endpoint()
    adapter = SimAdapter(FakeWorld(), 0, action_period_s=0.2)
    agent = Agent(
        adapter, AgentConfig(session=SessionConfig(listen=(ep,), zenoh_config=lab / "lab.json5"), frame_rate_hz=20)
    ).start()
    try:
        # a pilot with the right password and certificate drives
        pilot = drive(ep, controller_config(lab, "pilot", user="pilot", password="pilot-secret", cert="pilot"))
        try:
            pilot.press("w")
            assert pilot.wait_status(lambda s: s.executed == 1, 3.0) is not None
            assert adapter.state == 1
        finally:
            pilot.close()

        # wrong password, or no client certificate: no link at all
        for name, kw in (
            ("wrongpw", dict(user="pilot", password="guess", cert="pilot")),
            ("nocert", dict(user="pilot", password="pilot-secret", cert=None)),
        ):
            with pytest.raises(LinkError, match="no robot 'laikago'"):
                drive(ep, controller_config(lab, name, **kw), timeout_s=1.5)  # type: ignore[arg-type]

        # a viewer (right password and certificate, no command permission) watches but cannot move it
        viewer = drive(
            ep,
            controller_config(lab, "viewer", user="viewer", password="viewer-secret", cert="viewer"),
            controller_id="viewer",
        )
        try:
            assert viewer.wait_frame(0, 3.0) and viewer.robot_info["robot"] == "laikago"
            for _ in range(3):
                viewer.press("w")
            time.sleep(0.6)
            assert viewer.status is not None and viewer.status.executed == 1  # still only the pilot's command
        finally:
            viewer.close()
        assert adapter.state == 1 and adapter.moves == 1
        st = agent.status  # the viewer's commands never reached the agent: the ACL dropped them
        assert (st.executed, st.rejected_controller, st.rejected_stale, st.rejected_sequence, st.malformed) == (
            1,
            0,
            0,
            0,
            0,
        )
        assert not any(c == "viewer" for c, _ in agent.gate.live)  # nor did its controller token

        # a viewer's certificate with the pilot's password is neither pilot nor viewer: the ACL
        # subjects bind the user name to the certificate's common name, so it gets nothing
        with pytest.raises(LinkError, match="no robot 'laikago'"):
            drive(
                ep,
                controller_config(lab, "mixed", user="pilot", password="pilot-secret", cert="viewer"),
                controller_id="mixed",
                timeout_s=1.5,
            )
        assert adapter.moves == 1 and agent.status.executed == 1
    finally:
        agent.close()


def test_bad_zenoh_config_is_a_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--zenoh-config .*missing.json5: no such file"):
        build_config(SessionConfig(zenoh_config=tmp_path / "missing.json5"))
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(UsageError, match="bad.json5: not a valid zenoh config"):
        build_config(SessionConfig(zenoh_config=bad))


def test_defaults_listen_on_loopback_with_scouting_off() -> None:
    import json

    cfg = build_config(SessionConfig(default_listen=("tcp/127.0.0.1:7447",)))
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 1000
    # a controller listens nowhere (zenoh's own default would be tcp/[::]:0, every interface)
    ctl = build_config(SessionConfig(connect=("tcp/127.0.0.1:7447",)))
    assert json.loads(ctl.get_json("listen/endpoints")) == []
    # a config file's own endpoints are kept; explicit flags win over them
    lab_cfg = build_config(SessionConfig(zenoh_config=CONFIGS / "lab.json5", default_listen=("tcp/127.0.0.1:7447",)))
    assert json.loads(lab_cfg.get_json("listen/endpoints")) == ["tls/192.168.1.20:7447"]
    flagged = build_config(SessionConfig(zenoh_config=CONFIGS / "lab.json5", listen=("tls/127.0.0.1:9000",)))
    assert json.loads(flagged.get_json("listen/endpoints")) == ["tls/127.0.0.1:9000"]
