"""`legnav replay --web`: the rerun web viewer served on 127.0.0.1, and (slow) a
headless-Chromium screenshot of it showing a simulated log.

`LEGNAV_UPDATE_SCREENSHOT=1 python -m pytest -m slow tests/replay/test_web_viewer.py`
also copies the screenshot to docs/replay_web.png.
"""

from __future__ import annotations

import os
import shutil
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from servers import Served, raw_request
from simlogs import collect_sim_log, write_sim_log


DOCS = Path(__file__).resolve().parents[2] / "docs"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    s = Served(write_sim_log(tmp_path / "sim.mcap", episodes=1))
    yield s
    s.stop()


def test_web_viewer_serves_on_localhost_and_stops_on_ctrl_c(served: Served) -> None:
    import psutil

    assert served.url.startswith("http://127.0.0.1:") and "rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in served.url
    assert any(line.startswith("sent: 1 log(s)") for line in served.lines)
    with urllib.request.urlopen(served.url, timeout=10) as page:
        assert page.status == 200 and b"<html" in page.read(4096).lower()
    children = psutil.Process(served.proc.pid).children(recursive=True)
    procs = [psutil.Process(served.proc.pid), *children]
    listening = [c.laddr for p in procs for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
    assert len(listening) >= 4 and {a.ip for a in listening} == {"127.0.0.1"}  # the guards and the binary
    assert served.stop() in (0, 130)
    assert not any(ch.is_running() and ch.status() != psutil.STATUS_ZOMBIE for ch in children)


def test_web_viewer_refuses_a_foreign_host_or_origin(served: Served) -> None:
    """DNS rebinding: the rerun binary answers any Host, so the guards in front of it refuse
    a page of another site (its Host, or its Origin on a post to the gRPC proxy) and let
    this machine's own names through."""
    web = urllib.parse.urlsplit(served.url)
    grpc = urllib.parse.urlsplit(urllib.parse.parse_qs(web.query)["url"][0].replace("rerun+http", "http", 1))
    page = f"{web.path}?{web.query}"
    rpc = "/rerun.sdk_comms.v1alpha1.MessageProxyService/ReadMessages"
    grpc_web = {"Content-Type": "application/grpc-web+proto", "X-Grpc-Web": "1"}
    assert raw_request(served.url, "GET", page, {"Host": web.netloc})[0] == 200
    assert raw_request(served.url, "GET", page, {"Host": f"localhost:{web.port}"})[0] == 200
    status, text = raw_request(served.url, "GET", page, {"Host": f"evil.example:{web.port}"})
    assert status == 421 and b"is not this server" in text
    empty = b"\x00\x00\x00\x00\x00"  # a gRPC-web frame of an empty request
    status, text = raw_request(grpc.geturl(), "POST", rpc, {"Host": f"evil.example:{grpc.port}", **grpc_web}, empty)
    assert status == 421 and b"is not this server" in text
    status, text = raw_request(
        grpc.geturl(), "POST", rpc, {"Host": grpc.netloc, "Origin": "http://evil.example", **grpc_web}, empty
    )
    assert status == 403 and b"is not a page of this server" in text
    # the page's own origin reaches the binary (it answers a preflight and a post)
    preflight = {"Host": grpc.netloc, "Origin": f"http://{web.netloc}", "Access-Control-Request-Method": "POST"}
    assert raw_request(grpc.geturl(), "OPTIONS", rpc, preflight)[0] == 200
    status, _ = raw_request(
        grpc.geturl(),
        "POST",
        rpc,
        {"Host": grpc.netloc, "Origin": f"http://{web.netloc}", **grpc_web},
        empty,
        read=False,
    )
    assert status == 200


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install -y chromium)")
def test_screenshot_of_a_sim_log_in_headless_chromium(tmp_path: Path) -> None:
    playwright = pytest.importorskip("playwright.sync_api")
    try:
        log = collect_sim_log(tmp_path / "demos")
    except ImportError:
        log = write_sim_log(tmp_path / "sim.mcap")
    served = Served(log)
    shot = tmp_path / "replay_web.png"
    try:
        with playwright.sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=[
                    "--no-sandbox",
                    "--use-gl=angle",
                    "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--disable-background-networking",
                ],
            )
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(served.url + "&renderer=webgl", timeout=60_000)
            page.wait_for_timeout(45_000)  # wasm start, then the whole log streams in under the software rasteriser
            page.screenshot(path=str(shot))
            browser.close()
    finally:
        served.stop()
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None and img.shape[:2] == (1000, 1600)
    # not a blank or loading page: many distinct colours (camera images, map, lanes)
    colors = np.unique((img[::4, ::4] // 16).reshape(-1, 3), axis=0)
    assert len(colors) > 200, f"only {len(colors)} colours: the viewer shows no data"
    if os.environ.get("LEGNAV_UPDATE_SCREENSHOT"):
        DOCS.mkdir(exist_ok=True)
        shutil.copy(shot, DOCS / "replay_web.png")


def test_a_busy_port_fails_with_one_line(tmp_path: Path, capsys) -> None:
    import socket

    from legnav.cli import main

    log = write_sim_log(tmp_path / "sim.mcap", episodes=1, labels=False)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["replay", str(log), "--web", "--web-port", str(port), "--grpc-port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"legnav: error: --web-port {port}: already in use on 127.0.0.1 (0 picks a free port)"
