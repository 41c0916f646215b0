"""The native rerun viewer as a desktop user meets it: `legnav replay LOG` run by its
full path (no venv activated) starts the viewer of the rerun-sdk wheel in a real X
window and fills it; a second replay goes to the open viewer; with no display, or a
viewer that cannot start, one line and exit 2. `record` and `drive` live views use
the same viewer.

The window is Xvfb's (`-extension Composite`: with compositing on, the viewer's
window reads back black) rendered by Mesa's CPU Vulkan (`mesa-vulkan-drivers`;
rerun's GL path fails on it), screenshotted with Pillow's X grab.
`LEGNAV_UPDATE_SCREENSHOT=1 python -m pytest tests/replay/test_native_viewer.py` also
copies the replay screenshot to docs/replay_native.png.
"""

from __future__ import annotations

import glob
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import psutil
import pytest
from linkrig import free_port
from simlogs import collect_sim_log, write_sim_log

DOCS = Path(__file__).resolve().parents[2] / "docs"
XVFB = shutil.which("Xvfb")
LAVAPIPE = glob.glob("/usr/share/vulkan/icd.d/lvp_icd*.json")
LEGNAV = Path(sys.executable).with_name("legnav")  # the venv's entry point, run by its path
SCREEN = (1600, 1000)
WHY_NO_WINDOW = (
    "Xvfb is Linux's"
    if not sys.platform.startswith("linux")
    else "Xvfb is not installed (apt-get install -y xvfb)"
    if XVFB is None
    else "Mesa's CPU Vulkan is not installed (apt-get install -y mesa-vulkan-drivers)"
    if not LAVAPIPE
    else ""
)
needs_window = pytest.mark.skipif(bool(WHY_NO_WINDOW), reason=WHY_NO_WINDOW)


def bare_env(**extra: str) -> dict[str, str]:
    """A desktop user's environment: no venv activated (PATH without its bin), no display unless given."""
    env = {"HOME": os.environ.get("HOME", "/tmp"), "PATH": "/usr/local/bin:/usr/bin:/bin", "LANG": "C.UTF-8"}
    return {**env, **extra}


def legnav(*args: str, env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess[str]:
    if not LEGNAV.exists():
        pytest.skip(f"no legnav entry point beside {sys.executable} (pip install -e .)")
    return subprocess.run([str(LEGNAV), *args], env=env, capture_output=True, text=True, timeout=timeout)


def viewers_on(port: int) -> list[psutil.Process]:
    """The rerun viewers listening on `port`."""
    found = []
    for proc in psutil.process_iter(["name"]):
        try:
            if proc.info["name"] == "rerun" and any(
                c.status == psutil.CONN_LISTEN and c.laddr.port == port for c in proc.net_connections(kind="tcp")
            ):
                found.append(proc)
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            pass
    return found


def stop(procs: list[psutil.Process]) -> None:
    for proc in procs:
        try:
            proc.kill()
            proc.wait(10)
        except psutil.NoSuchProcess:
            pass


@pytest.fixture
def port() -> Iterator[int]:
    """A free port for a viewer; the viewer listening there at the end is killed."""
    p = free_port()
    yield p
    stop(viewers_on(p))


@pytest.fixture
def xvfb() -> Iterator[str]:
    """A fresh X display (the server picks a free number), killed afterwards."""
    read, write = os.pipe()
    cmd = [
        str(XVFB),
        "-displayfd",
        str(write),
        "-screen",
        "0",
        f"{SCREEN[0]}x{SCREEN[1]}x24",
        "-extension",
        "Composite",
        "-nolisten",
        "tcp",
    ]
    log = tempfile.TemporaryFile()
    server = subprocess.Popen(cmd, pass_fds=(write,), stdout=log, stderr=subprocess.STDOUT)
    os.close(write)
    try:
        ready, _, _ = select.select([read], [], [], 30)
        number = os.read(read, 16).decode().strip() if ready else ""
        if not number:
            log.seek(0)
            pytest.skip(f"Xvfb gave no display within 30 s: {log.read().decode(errors='replace')[-300:]}")
        yield f":{number}"
    finally:
        os.close(read)
        log.close()
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()


def grab(display: str) -> np.ndarray:
    """The whole screen as RGB."""
    from PIL import ImageGrab, features

    if not features.check("xcb"):
        pytest.skip("this Pillow has no X screen grab (xcb)")
    for attempt in range(10):
        try:
            return np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB"))
        except OSError:  # ("X connection failed: error 1": a few in a hundred connections to Xvfb)
            if attempt == 9:
                raise
            time.sleep(0.2)
    raise AssertionError("unreachable")


def last_frames(log: Path) -> dict[str, np.ndarray]:
    """Each camera's last frame in `log`, grey: what the viewer shows at the end of the timeline."""
    from legnav.log import LogReader
    from legnav.schemas import topics

    last: dict[str, bytes] = {}
    with LogReader(log) as reader:
        for m, msg in reader.decoded():
            if (cam := topics.camera_of(m.topic)) is not None:
                last[cam] = bytes(msg.data)
    return {cam: cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE) for cam, jpeg in last.items()}


def find(frame: np.ndarray, screen: np.ndarray) -> tuple[float, tuple[int, int], int]:
    """Where `frame` shows on `screen` at whatever size its panel draws it: best normalised
    correlation, top-left corner and width (on a half-size screen)."""
    grey = cv2.resize(cv2.cvtColor(screen, cv2.COLOR_RGB2GRAY), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    best: tuple[float, tuple[int, int], int] = (-1.0, (0, 0), 0)
    for scale in np.geomspace(0.3, 2.0, 40):
        tpl = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        if min(tpl.shape) < 16 or tpl.shape[0] >= grey.shape[0] or tpl.shape[1] >= grey.shape[1]:
            continue
        _, score, _, at = cv2.minMaxLoc(cv2.matchTemplate(grey, tpl, cv2.TM_CCOEFF_NORMED))
        if score > best[0]:
            best = (float(score), (int(at[0]), int(at[1])), tpl.shape[1])
    return best


def colours(img: np.ndarray) -> int:
    return len(np.unique((img[::4, ::4] // 16).reshape(-1, 3), axis=0))


def wait_for_screen(display: str, ok, timeout_s: float = 90.0) -> np.ndarray:
    """Screenshots until `ok(img)` (the CPU renderer is slow on a busy machine), the last one either way."""
    deadline = time.monotonic() + timeout_s
    while True:
        img = grab(display)
        if ok(img) or time.monotonic() > deadline:
            return img
        time.sleep(1.0)


def one_line_error(r: subprocess.CompletedProcess[str]) -> str:
    err = r.stderr.strip()
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert err.startswith("legnav: error:") and err.count("\n") == 0 and "Traceback" not in err, err
    return err


@pytest.mark.timeout(280)
@needs_window
def test_replay_opens_the_viewer_in_a_real_window(tmp_path: Path, xvfb: str, port: int) -> None:
    log = collect_sim_log(tmp_path / "demos")  # a NavWorld expert demo, all four cameras
    env = bare_env(DISPLAY=xvfb)
    r = legnav("replay", str(log), "--grpc-port", str(port), "--no-progress", env=env)
    assert r.returncode == 0, r.stderr
    started = re.search(rf"sent to the viewer \(started on 127\.0\.0\.1:{port}, pid (\d+)\): 1 log\(s\)", r.stdout)
    assert started, r.stdout
    viewer = psutil.Process(int(started.group(1)))
    assert viewer.is_running() and Path(viewer.exe()).name == "rerun"  # stays open after legnav exits
    assert {c.laddr.ip for c in viewer.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN} == {"127.0.0.1"}

    frames = last_frames(log)
    assert set(frames) == {"robot", "head", "chest", "waist"}

    def shows_the_cameras(img: np.ndarray) -> bool:  # (a blank viewer has a few dozen colours)
        return colours(img) > 200 and all(find(f, img)[0] > 0.75 for f in frames.values())

    img = wait_for_screen(xvfb, shows_the_cameras)
    shot = tmp_path / "replay_native.png"
    cv2.imwrite(str(shot), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    found = {cam: find(f, img) for cam, f in frames.items()}
    assert all(score > 0.75 for score, _, _ in found.values()), (
        f"camera frames not on screen: {found} (screenshot {shot})"
    )
    corners = [at for _, at, _ in found.values()]
    width = min(w for *_, w in found.values())
    assert all(
        abs(a[0] - b[0]) + abs(a[1] - b[1]) > width // 2 for i, a in enumerate(corners) for b in corners[i + 1 :]
    ), found  # four panels
    if os.environ.get("LEGNAV_UPDATE_SCREENSHOT"):
        DOCS.mkdir(exist_ok=True)
        shutil.copy(shot, DOCS / "replay_native.png")

    again = legnav("replay", str(log), "--grpc-port", str(port), "--no-progress", env=env)
    assert again.returncode == 0, again.stderr
    assert f"sent to the viewer (already open on 127.0.0.1:{port}): 1 log(s)" in again.stdout
    assert [p.pid for p in viewers_on(port)] == [viewer.pid]  # no second viewer


@needs_window
def test_a_viewer_that_cannot_start_is_one_line(tmp_path: Path, xvfb: str, port: int) -> None:
    """Without Vulkan the viewer falls back to GL, which Mesa's CPU GL cannot draw with: it exits."""
    log = write_sim_log(tmp_path / "sim.mcap", episodes=1, labels=False)
    r = legnav(
        "replay",
        str(log),
        "--grpc-port",
        str(port),
        "--no-progress",
        env=bare_env(DISPLAY=xvfb, VK_ICD_FILENAMES="/nonexistent.json"),
    )
    err = one_line_error(r)
    assert f"the rerun viewer could not start on DISPLAY={xvfb} (exit " in err and err.endswith(
        "use --save OUT.rrd or --web instead"
    ), err
    assert viewers_on(port) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="off Linux a display is always there")
def test_no_display_is_one_line(
    tmp_path: Path, port: int, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    log = write_sim_log(tmp_path / "sim.mcap", episodes=1, labels=False)
    r = legnav("replay", str(log), "--grpc-port", str(port), "--no-progress", env=bare_env())
    assert one_line_error(r) == (
        "legnav: error: no display for the rerun viewer (DISPLAY and WAYLAND_DISPLAY are not set): "
        "use --save OUT.rrd or --web instead"
    )
    if not Path("/tmp/.X11-unix/X7731").exists():
        r = legnav("replay", str(log), "--grpc-port", str(port), "--no-progress", env=bare_env(DISPLAY=":7731"))
        err = one_line_error(r)  # the real viewer ran and found no X server there
        assert "the rerun viewer could not start on DISPLAY=:7731 (exit 1: " in err and "X server" in err, err
        assert viewers_on(port) == []
    from legnav.cli import main
    from legnav.replay import rerun_sinks

    monkeypatch.setattr(rerun_sinks, "VIEWER_PORT", port)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    argv = [
        "record",
        "--camera",
        "head=synth:5",
        "-o",
        str(tmp_path / "x.mcap"),
        "--duration",
        "1",
        "--view",
        "spawn",
        "--quiet",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "legnav: error: --view spawn: cannot open the rerun view: no display for the rerun viewer "
        "(DISPLAY and WAYLAND_DISPLAY are not set): use --view FILE.rrd instead"
    ), err


def magenta_jpeg() -> bytes:
    ok, buf = cv2.imencode(".jpg", np.full((96, 128, 3), (255, 0, 255), np.uint8))
    assert ok
    return buf.tobytes()


def magenta_pixels(img: np.ndarray) -> int:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(((r > 200) & (b > 200) & (g < 60)).sum())


@needs_window
def test_record_and_drive_live_views_open_the_viewer(
    tmp_path: Path, xvfb: str, port: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The live views of `record --view spawn` and `drive --view spawn` (with `--view-save`
    too): a frame shows in the window they start, and drive's also lands in its file."""
    from rerun.chunk import RrdReader

    from legnav.recorder.record import LiveView as RecordView
    from legnav.replay import rerun_sinks
    from legnav.robot_link.view import LiveView as DriveView

    monkeypatch.setenv("DISPLAY", xvfb)
    monkeypatch.setattr(rerun_sinks, "VIEWER_PORT", port)
    t = time.time_ns()
    view = RecordView("spawn", max_hz=10)
    (viewer,) = viewers_on(port)
    view.frame("head", t, magenta_jpeg())
    view.close()
    img = wait_for_screen(xvfb, lambda im: magenta_pixels(im) > 5000)
    assert magenta_pixels(img) > 5000, "record's frame is not in the window"
    stop([viewer])
    assert (
        magenta_pixels(wait_for_screen(xvfb, lambda im: magenta_pixels(im) == 0, timeout_s=20)) == 0
    )  # its window went with it

    saved = tmp_path / "drive.rrd"
    view = DriveView(robot_id="t", spawn=True, save=saved)
    (second,) = viewers_on(port)
    assert second.pid != viewer.pid
    view.frame("robot", t, magenta_jpeg())
    view.status(t, "driving")
    view.close()
    img = wait_for_screen(xvfb, lambda im: magenta_pixels(im) > 5000)
    assert magenta_pixels(img) > 5000, "drive's frame is not in the window"
    entities = {chunk.entity_path for chunk in RrdReader(saved).stream().to_chunks()}
    assert {"/robot/robot", "/status"} <= entities, entities
