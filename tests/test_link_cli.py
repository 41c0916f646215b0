"""`legnav robot serve` and `legnav drive` as a user runs them."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from legnav.cli import main


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_help_shows_an_example(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["robot", "serve", "--help"], ["drive", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        out = capsys.readouterr().out.replace("\n", " ")
        assert "Example: legnav " in out and "127.0.0.1:7447" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["drive", "--connect", "tcp/127.0.0.1:{port}", "--connect-timeout-s", "0.5", "--keys", "w"],
         "no robot 'laikago' at tcp/127.0.0.1:{port}"),
        (["drive", "--connect", "nonsense", "--keys", "w"], "endpoint 'nonsense' must look like"),
        (["drive", "--goal", "missing.jpg", "--fdn", "f.pt", "--policy", "u.pt"], "--goal missing.jpg: not a readable"),
        (["drive", "--fdn", "f.pt"], "autonomy needs all of --goal, --fdn and --policy"),
        (["robot", "serve", "--camera", "missing.avi"], "--camera missing.avi: cannot open"),
        (["robot", "serve", "--sim", "navworld", "--command-timeout-s", "3"], "--command-timeout-s must be in (0, 1]"),
        (["robot", "serve", "--camera", "0", "--zenoh-config", "nope.json5"], "--zenoh-config nope.json5: no such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    port = free_port()
    argv = [a.format(port=port) for a in argv]
    if argv[:2] == ["robot", "serve"] and "--zenoh-config" in argv:
        argv[argv.index("--camera") + 1] = str(_video(tmp_path))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and message.format(port=port) in err, err


def _video(tmp_path: Path) -> Path:
    import cv2
    import numpy as np

    path = tmp_path / "v.avi"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 5, (32, 32))
    out.write(np.zeros((32, 32, 3), np.uint8))
    out.release()
    return path


@pytest.mark.slow
def test_serve_and_drive_from_the_command_line(tmp_path: Path) -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = tmp_path / "run.mcap"
    serve = subprocess.Popen(
        [sys.executable, "-m", "legnav", "robot", "serve", "--sim", "navworld", "--image-size", "64",
         "--listen", ep, "--action-period-s", "0.3", "--duration-s", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        drive = None
        while time.monotonic() < deadline:  # the robot needs a few seconds to build its world
            drive = subprocess.run(
                [sys.executable, "-m", "legnav", "drive", "--connect", ep, "--keys", "wwady", "--record", str(run),
                 "--force", "--connect-timeout-s", "3"], capture_output=True, text=True, timeout=60)
            if drive.returncode == 0:
                break
        assert drive is not None and drive.returncode == 0, drive.stderr if drive else ""
        assert "sent 4 commands (0 by the policy); robot executed 4" in drive.stdout
    finally:
        serve.terminate()
        out, err = serve.communicate(timeout=30)
    assert serve.returncode == 0, err
    assert "executed 4" in out
    info = subprocess.run([sys.executable, "-m", "legnav", "info", "--json", str(run)], capture_output=True,
                          text=True, timeout=60)
    import json

    rec = json.loads(info.stdout)
    assert rec["kind"] == "robot", rec
