"""The labelling GUI: its store (sidecar appends, undo, resume, pre-fill), the real
server killed and restarted, and the page driven by keyboard in headless Chromium."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from legnav.learning.labels.gui.store import LabelStore
from legnav.log import LogWriter
from legnav.log import LogReader, labels_path, read_steps
from legnav.log.steps import read_labels
from legnav.schemas import Action, LogKind, LogMetadata, Source, messages, topics
from logfactory import T0_NS, write_walk_log
from servers import raw_request

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _write_idm_flow(log: Path, idm: dict[int, Action], flow: dict[int, Action]) -> None:
    """A sidecar as another labeller writes it: IDM and FLOW labels."""
    with LogWriter(labels_path(log), LogMetadata(kind=LogKind.LABELS, extra={"labeller": "test"})) as w:
        t = T0_NS
        for src, labels in ((Source.IDM, idm), (Source.FLOW, flow)):
            for step, a in labels.items():
                t += 1000
                w.write(
                    topics.ACTION,
                    messages.nav_action(T0_NS + step * 10**9, step, a, src, confidence=0.7),
                    log_time_ns=t,
                )


# -- the store --------------------------------------------------------------------


def test_store_labels_undo_and_resume(tmp_path: Path) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=5)
    original = log.read_bytes()
    with LabelStore(log) as store:
        assert store.cameras == ["head", "chest", "waist"]  # rig order
        assert store.progress() == {"labelable": 5, "labelled": 0, "prefilled": 0, "disagreements": 0}
        store.label(0, Action.LEFT)
        store.label(1, Action.FORWARD)
        store.label(0, Action.RIGHT)  # relabel: step 0 is now the most recent
        store.label(2, Action.STAY)
        assert store.undo() == 2  # retracts step 2
        assert store.undo() == 0  # then step 0 (its latest label)
        # Saved at once: the sidecar already holds every event while the store is open.
        live = read_labels(labels_path(log))
        assert {i: r[Source.GUI].action for i, r in live.items() if Source.GUI in r} == {1: Action.FORWARD}
    assert log.read_bytes() == original  # the log itself is never touched
    with LabelStore(log) as store:
        assert store.resumed.gui_labels == 1 and store.resumed.messages == 6
        assert store.progress()["labelled"] == 1
        assert store.undo() == 1  # the undo order survives a reopen
        assert store.undo() is None
    steps = read_steps(log)
    assert all(s.label() is None for s in steps)
    with LogReader(labels_path(log)) as r:
        assert not r.truncated and r.metadata is not None and r.metadata.kind == LogKind.LABELS


def test_store_prefills_from_idm_flow_and_keeps_them(tmp_path: Path) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=4)
    _write_idm_flow(
        log, idm={0: Action.FORWARD, 1: Action.LEFT, 2: Action.RIGHT}, flow={1: Action.LEFT, 2: Action.STAY}
    )
    with LabelStore(log) as store:
        views = store.state()["steps"]
        assert views[0]["prefill"] == "forward" and views[0]["gui"] is None
        assert views[1]["auto"] == {
            "idm": {"action": "left", "confidence": 0.7},
            "flow": {"action": "left", "confidence": 0.7},
        }
        assert not views[1]["disagree"]
        assert views[2]["disagree"]  # IDM and FLOW differ
        assert store.progress()["prefilled"] == 3
        assert store.label(0, Action.BACKWARD)["disagree"]  # GUI differs from IDM
        assert not store.label(1, Action.LEFT)["disagree"]
    labels = read_labels(labels_path(log))
    assert labels[2][Source.IDM].action == Action.RIGHT and labels[2][Source.FLOW].action == Action.STAY
    assert labels[0][Source.GUI].action == Action.BACKWARD and labels[0][Source.IDM].action == Action.FORWARD
    with LogReader(labels_path(log)) as r:
        assert r.metadata is not None and r.metadata.extra.get("labeller") == "test"  # metadata kept
    assert read_steps(log)[0].label().source == Source.GUI  # type: ignore[union-attr]


def test_store_rejects_bad_logs_and_a_second_gui(tmp_path: Path) -> None:
    from legnav.errors import LogError

    path = tmp_path / "empty.mcap"
    with LogWriter(path, LogMetadata(kind=LogKind.HUMAN)) as w:
        w.write(topics.POSE, messages.pose_stamped(T0_NS, 0, 0, 0), log_time_ns=T0_NS)
    with pytest.raises(LogError, match="no /step"):
        LabelStore(path)
    log = write_walk_log(tmp_path / "walk.mcap", steps=2)
    with LabelStore(log) as first:
        first.label(0, Action.LEFT)
        with pytest.raises(LogError, match="open in another"):
            LabelStore(log)  # it would rewrite the sidecar under the first
        with pytest.raises(LogError, match="is a label sidecar"):
            LabelStore(labels_path(log))
    with LabelStore(log) as again:  # released on close
        assert again.progress()["labelled"] == 1


# -- the real server ------------------------------------------------------------------


def test_server_killed_loses_nothing(tmp_path: Path, server_factory) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=6)
    srv = server_factory(log)
    state = srv.get("/api/state")
    assert len(state["steps"]) == 7 and state["cameras"] == ["head", "chest", "waist"]
    with urllib.request.urlopen(srv.url + "/api/frame/0/head", timeout=5) as r:
        assert r.headers["content-type"] == "image/jpeg" and r.read()[:3] == b"\xff\xd8\xff"
    want = {0: "forward", 1: "left", 2: "right", 3: "stay"}
    for pos, a in want.items():
        assert srv.post("/api/label", {"pos": pos, "action": a})["step"]["gui"] == a
    assert srv.post("/api/undo", {})["pos"] == 3
    srv.kill()  # no shutdown, no footer
    with LogReader(labels_path(log)) as r:
        assert r.truncated  # really cut short...
    got = {i: r[Source.GUI].action.name.lower() for i, r in read_labels(labels_path(log)).items() if Source.GUI in r}
    assert got == {0: "forward", 1: "left", 2: "right"}  # ...and nothing lost
    srv2 = server_factory(log)
    steps = srv2.get("/api/state")["steps"]
    assert {s["pos"]: s["gui"] for s in steps if s["gui"]} == {0: "forward", 1: "left", 2: "right"}
    srv2.post("/api/label", {"pos": 5, "action": "backward"})
    srv2.stop()  # SIGTERM: a clean shutdown finalises the sidecar
    assert srv2.proc.returncode == 0
    with LogReader(labels_path(log)) as r:
        assert not r.truncated
    got = {i: r[Source.GUI].action.name.lower() for i, r in read_labels(labels_path(log)).items() if Source.GUI in r}
    assert got == {0: "forward", 1: "left", 2: "right", 5: "backward"}


def test_foreign_host_or_origin_is_refused_and_nothing_written(tmp_path: Path, server_factory) -> None:
    """DNS rebinding: a page on another site that points its name at 127.0.0.1 reaches the
    server with its own Host and Origin. Those get 421 / 403 and change nothing; this
    machine's own names, with the port, and curl (no Origin) keep working."""
    log = write_walk_log(tmp_path / "walk.mcap", steps=4)
    srv = server_factory(log)
    port = int(srv.url.rsplit(":", 1)[1])
    ours = f"127.0.0.1:{port}"
    label = {"pos": 0, "action": "left"}
    refused = [
        ("GET", "/", {"Host": "evil.example"}, None, 421),
        ("GET", "/api/state", {"Host": f"evil.example:{port}"}, None, 421),
        ("GET", "/api/frame/0/head", {"Host": f"127.0.0.1:{port + 1}"}, None, 421),  # another port
        ("GET", "/", {}, None, 400),  # no Host at all: not HTTP/1.1 (uvicorn's own answer)
        ("POST", "/api/label", {"Host": f"evil.example:{port}", "Origin": f"http://evil.example:{port}"}, label, 421),
        ("POST", "/api/label", {"Host": ours, "Origin": "http://evil.example"}, label, 403),
        ("POST", "/api/label", {"Host": ours, "Origin": f"http://evil.example:{port}"}, label, 403),
        ("POST", "/api/label", {"Host": ours, "Origin": f"http://127.0.0.1:{port + 1}"}, label, 403),
        ("POST", "/api/undo", {"Host": ours, "Origin": "null"}, {}, 403),
    ]
    for method, path, headers, body, want in refused:
        status, text = raw_request(srv.url, method, path, headers, body)
        assert status == want, (method, path, headers, status, text)
        assert (b"is not" in text or want == 400) and b"<html" not in text.lower()
    assert not labels_path(log).exists() or not read_labels(labels_path(log))  # nothing written
    # this machine's own names with the port, from a page of this server or from no page
    for pos, headers in enumerate(
        [
            {"Host": ours, "Origin": f"http://{ours}"},
            {"Host": f"localhost:{port}", "Origin": f"http://localhost:{port}"},
            {"Host": f"[::1]:{port}"},
        ]
    ):
        status, text = raw_request(srv.url, "POST", "/api/label", headers, {"pos": pos, "action": "forward"})
        assert status == 200, (headers, status, text)
    status, _ = raw_request(srv.url, "GET", "/", {"Host": f"LOCALHOST:{port}"})
    assert status == 200
    curl = shutil.which("curl")
    if curl:  # curl from this machine, as a user would type it
        out = subprocess.run(
            [
                curl,
                "-s",
                "-f",
                "-X",
                "POST",
                "-H",
                "Content-Type: application/json",
                "-d",
                '{"pos": 3, "action": "right"}',
                f"{srv.url}/api/label",
            ],
            capture_output=True,
            text=True,
            timeout=10,
        )
        assert out.returncode == 0 and json.loads(out.stdout)["step"]["gui"] == "right"
    got = {i: r[Source.GUI].action for i, r in read_labels(labels_path(log)).items() if Source.GUI in r}
    assert got == {0: Action.FORWARD, 1: Action.FORWARD, 2: Action.FORWARD, **({3: Action.RIGHT} if curl else {})}


def test_host_rule() -> None:
    from legnav.http_guard import HostRule

    local = HostRule("127.0.0.1", 8000)
    assert all(local.host_ok(h) for h in ("127.0.0.1:8000", "localhost:8000", "[::1]:8000", "LocalHost.:8000"))
    assert not any(
        local.host_ok(h)
        for h in (
            None,
            "",
            "evil.example:8000",
            "127.0.0.1:8001",
            "127.0.0.1",
            "192.168.1.5:8000",
            "127.0.0.1:8000:1",
            "[::1:8000",
            "127.0.0.1:x",
        )
    )
    assert HostRule("127.0.0.1", 80).host_ok("localhost")  # no port: 80
    assert local.refusal("GET", "localhost:8000", "http://evil.example") is None  # a read: CORS keeps it unread
    assert local.refusal("POST", "localhost:8000", None) is None  # curl
    assert local.refusal("POST", "localhost:8000", "http://localhost:8000") is None
    assert local.refusal("POST", "localhost:8000", "https://localhost:8000")[0] == 403  # type: ignore[index]
    assert local.refusal("DELETE", "localhost:8000", "null")[0] == 403  # type: ignore[index]
    lan = HostRule("192.168.1.5", 8000)
    assert lan.host_ok("192.168.1.5:8000") and not lan.host_ok("192.168.1.6:8000") and lan.host_ok("localhost:8000")
    anywhere = HostRule("0.0.0.0", 8000)
    assert anywhere.host_ok("192.168.1.6:8000") and anywhere.host_ok("[fe80::1]:8000")  # an IP cannot be rebound
    assert not anywhere.host_ok("evil.example:8000") and not anywhere.host_ok("192.168.1.6:8001")
    viewer = HostRule("127.0.0.1", 9876, origin_ports=(9090,))  # the gRPC proxy beside the web viewer
    assert viewer.refusal("POST", "127.0.0.1:9876", "http://127.0.0.1:9090") is None
    assert not viewer.host_ok("127.0.0.1:9090")


def test_bad_label_is_rejected(tmp_path: Path, server_factory) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=2)
    srv = server_factory(log)
    with pytest.raises(urllib.error.HTTPError) as e:
        srv.post("/api/label", {"pos": 0, "action": "jump"})
    assert e.value.code == 422
    with pytest.raises(urllib.error.HTTPError) as e:
        srv.post("/api/label", {"pos": 99, "action": "left"})
    assert e.value.code == 404


def test_cli_reports_bad_log(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_text("hello")
    r = subprocess.run(
        [sys.executable, "-m", "legnav", "label", "gui", str(bad), "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr


# -- the page, in a real browser ------------------------------------------------------------


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install -y chromium)")
def test_browser_keyboard_labelling_survives_a_kill(tmp_path: Path, server_factory) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    log = write_walk_log(tmp_path / "walk.mcap", steps=6)
    _write_idm_flow(log, idm={4: Action.LEFT}, flow={})
    srv = server_factory(log)
    args = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=args, headless=True)
        try:
            page = browser.new_page()
            page.goto(srv.url + "/")
            page.wait_for_selector("body[data-ready='1']", timeout=15000)
            # Both steps' frames from every camera are shown and really load.
            page.wait_for_function("document.querySelectorAll('#now img, #next img').length === 6")
            page.wait_for_function("[...document.images].every(i => i.complete && i.naturalWidth > 0)")

            def saved(n: int) -> None:
                page.wait_for_function(f"document.getElementById('saved').dataset.saved === '{n}'", timeout=10000)

            page.keyboard.press("w")  # step 0 forward
            page.keyboard.press("ArrowLeft")  # step 1 left
            page.keyboard.press("d")  # step 2 right
            page.keyboard.press("x")  # step 3 stay
            saved(4)
            assert page.get_attribute("body", "data-pos") == "4"
            assert "IDM left" in page.inner_text("#current")  # pre-filled from IDM
            page.keyboard.press("s")  # step 4 backward: disagrees with IDM
            saved(5)
            page.keyboard.press("z")  # undo step 4
            saved(6)
            assert page.get_attribute("body", "data-pos") == "4"
            page.keyboard.press("Enter")  # accept the IDM pre-fill for step 4
            saved(7)
            cells = page.eval_on_selector_all("#timeline .cell", "cs => cs.map(c => c.dataset.gui)")
            assert cells[:5] == ["forward", "left", "right", "stay", "left"]
            assert "5 / 6 labelled" in page.inner_text("#counts")
            page.keyboard.press("k")  # back to step 4 (no label)
            page.keyboard.press("s")  # and relabel it backward: a disagreement
            saved(8)
            page.keyboard.press("n")  # next unlabelled: step 5
            assert page.get_attribute("body", "data-pos") == "5"

            srv.kill()  # the server dies without warning
            srv2 = server_factory(log)
            page.goto(srv2.url + "/")
            page.wait_for_selector("body[data-ready='1']", timeout=15000)
            cells = page.eval_on_selector_all("#timeline .cell", "cs => cs.map(c => c.dataset.gui)")
            assert cells[:6] == ["forward", "left", "right", "stay", "backward", ""]
            assert page.get_attribute("body", "data-pos") == "5"  # resumes at the first unlabelled
            assert "1 disagreement" in page.inner_text("#counts")
            page.screenshot(path=str(tmp_path / "gui.png"))
        finally:
            browser.close()
    got = {i: r[Source.GUI].action for i, r in read_labels(labels_path(log)).items() if Source.GUI in r}
    assert got == {0: Action.FORWARD, 1: Action.LEFT, 2: Action.RIGHT, 3: Action.STAY, 4: Action.BACKWARD}


def test_port_in_use_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    from legnav.cli import main

    log = write_walk_log(tmp_path / "walk.mcap", steps=2)
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        code = main(["label", "gui", str(log), "--port", str(busy.getsockname()[1])])
    err = capsys.readouterr().err
    assert code == 2 and "cannot listen there" in err and len(err.strip().splitlines()) == 1, err
    with LabelStore(log) as store:  # the failed start let go of the log
        assert store.progress()["labelled"] == 0
