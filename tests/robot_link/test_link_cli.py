"""`legnav robot serve` and `legnav drive` as a user runs them."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from legnav.cli import main
from linkrig import free_port


def test_help_shows_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["robot", "serve", "--help"], ["drive", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        out = capsys.readouterr().out.replace("\n", " ")
        assert "Example: legnav " in out and "127.0.0.1:7447" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["drive", "--connect", "tcp/127.0.0.1:{port}", "--connect-timeout-s", "0.5", "--keys", "w"],
            "no robot 'laikago' at tcp/127.0.0.1:{port}",
        ),
        (
            ["drive", "--connect", "nonsense", "--keys", "w"],
            "expected an endpoint like tcp/127.0.0.1:7447, got 'nonsense'",
        ),
        (["drive", "--goal", "missing.jpg", "--fdn", "f.pt", "--policy", "u.pt"], "--goal missing.jpg: not a readable"),
        (["drive", "--goal", "{video}", "--policy", "u.pt"], "--policy u.pt: no such checkpoint file"),
        (["drive", "--fdn", "f.pt"], "autonomy needs --goal and --policy"),
        (["drive", "--autonomy"], "--autonomy needs --goal and --policy"),
        (["robot", "serve", "--camera", "missing.avi"], "--camera missing.avi: cannot open"),
        (
            ["robot", "serve", "--sim", "navworld", "--command-timeout-s", "3"],
            "argument --command-timeout-s: expected a number > 0 and <= 1",
        ),
        (
            ["robot", "serve", "--camera", "0", "--zenoh-config", "nope.json5"],
            "--zenoh-config nope.json5: no such file",
        ),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    port = free_port()
    argv = [a.format(port=port, video=_jpeg(tmp_path)) for a in argv]
    if argv[:2] == ["robot", "serve"] and "--zenoh-config" in argv:
        argv[argv.index("--camera") + 1] = str(_video(tmp_path))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message.format(port=port) in err, err


def _jpeg(tmp_path: Path) -> Path:
    import cv2
    import numpy as np

    path = tmp_path / "goal.jpg"
    cv2.imwrite(str(path), np.zeros((32, 32, 3), np.uint8))
    return path


def _video(tmp_path: Path) -> Path:
    import cv2
    import numpy as np

    path = tmp_path / "v.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, (32, 32))
    for i in range(5):  # one frame would be a still image, refused as a camera
        out.write(np.full((32, 32, 3), 40 * i, np.uint8))
    out.release()
    return path


@pytest.mark.slow
def test_serve_and_drive_from_the_command_line(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = tmp_path / "run.mcap"
    serve = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "legnav",
            "robot",
            "serve",
            "--sim",
            "navworld",
            "--image-size",
            "64",
            "--listen",
            ep,
            "--action-period-s",
            "0.3",
            "--duration-s",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        drive = None
        while time.monotonic() < deadline:  # the robot needs a few seconds to build its world
            drive = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "legnav",
                    "drive",
                    "--connect",
                    ep,
                    "--keys",
                    "wwady",
                    "--record",
                    str(run),
                    "--force",
                    "--connect-timeout-s",
                    "3",
                ],
                capture_output=True,
                text=True,
                timeout=60,
            )
            if drive.returncode == 0:
                break
        assert drive is not None and drive.returncode == 0, drive.stderr if drive else ""
        assert "sent 4 commands (0 by the policy); robot executed 4" in drive.stdout
        # autonomy from the command line: a small untrained pixel UPN checkpoint and a goal image
        import cv2
        import numpy as np
        import torch

        from legnav.learning.models.imitation import UPN, UPNConfig
        from legnav.learning.train.imitation import ImitationTrainConfig, save_upn

        torch.manual_seed(0)
        save_upn(
            tmp_path / "upn.pt",
            UPN(
                UPNConfig(
                    encoder="pixels",
                    feature_dim=32,
                    image_size=32,
                    latent_dim=8,
                    hidden_dim=16,
                    horizon=3,
                    mpc_inner_steps=4,
                )
            ),
            ImitationTrainConfig(),
        )
        cv2.imwrite(str(tmp_path / "goal.jpg"), np.full((64, 64, 3), 90, np.uint8))
        auto = subprocess.run(
            [
                sys.executable,
                "-m",
                "legnav",
                "drive",
                "--connect",
                ep,
                "--goal",
                str(tmp_path / "goal.jpg"),
                "--policy",
                str(tmp_path / "upn.pt"),
                "--autonomy",
                "--duration-s",
                "3",
                "--keys",
                "",
                "--record",
                str(tmp_path / "auto.mcap"),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert auto.returncode == 0, auto.stderr
        n_policy = int(auto.stdout.split("commands (")[1].split(" by the policy")[0])
        assert n_policy >= 2, auto.stdout
    finally:
        serve.terminate()
        out, err = serve.communicate(timeout=30)
    assert serve.returncode == 0, err
    assert "executed" in out
    info = subprocess.run(
        [sys.executable, "-m", "legnav", "info", "--json", str(run)], capture_output=True, text=True, timeout=60
    )
    import json

    rec = json.loads(info.stdout)
    assert rec["kind"] == "robot", rec


@pytest.mark.slow
@pytest.mark.skipif(__import__("shutil").which("tmux") is None, reason="needs tmux for a real terminal")
def test_keyboard_teleop_in_a_real_terminal(tmp_path: Path) -> None:
    """`legnav drive` in a tmux pane reads raw keys: w, a, then q."""
    import os

    from legnav.log.steps import read_steps
    from legnav.robot_link.agent import Agent, AgentConfig
    from legnav.robot_link.session import SessionConfig
    from legnav.robot_link.sim_adapter import SimAdapter
    from legnav.schemas import Action, Source
    from legnav.sim import make_world

    world = make_world("navworld", seed=0, image_size=64)
    ep = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "keys.mcap"
    sock = f"legnav-test-{os.getpid()}"
    agent = Agent(
        SimAdapter(world, world.states()[0], action_period_s=0.3),
        AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=10),
    ).start()
    tmux = ["tmux", "-L", sock]
    try:
        cmd = f"{sys.executable} -m legnav drive --connect {ep} --record {log} --duration-s 60"
        subprocess.run(
            [*tmux, "new-session", "-d", "-s", "drive", "-x", "160", "-y", "20", cmd], check=True, timeout=10
        )
        deadline = time.monotonic() + 60
        while not any(c == "drive" for c, _ in agent.gate.live) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert any(c == "drive" for c, _ in agent.gate.live)
        time.sleep(1.0)  # the key loop starts right after connecting
        for key, n in (("w", 1), ("a", 2)):
            subprocess.run([*tmux, "send-keys", "-t", "drive", key], check=True, timeout=10)
            t = time.monotonic()
            while agent.status.executed < n and time.monotonic() - t < 5:
                time.sleep(0.05)
            assert agent.status.executed == n
        subprocess.run([*tmux, "send-keys", "-t", "drive", "q"], check=True, timeout=10)
        t = time.monotonic()
        while subprocess.run([*tmux, "has-session", "-t", "drive"], capture_output=True).returncode == 0:
            assert time.monotonic() - t < 20, "drive did not quit on q"
            time.sleep(0.2)
    finally:
        subprocess.run([*tmux, "kill-server"], capture_output=True, timeout=10)
        agent.close()
    steps = read_steps(log)
    assert [(s.action().action, s.action().source) for s in steps] == [  # type: ignore[union-attr]
        (Action.FORWARD, Source.TELEOP),
        (Action.LEFT, Source.TELEOP),
    ]
