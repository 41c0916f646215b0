"""The label sidecar under every mix of labellers: the GUI appending while `label flow`
runs, both killed and restarted, sidecars from before the label topic, and where the
labels sit in time. Real logs, real processes, real locks."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from legnav.errors import LogError
from legnav.learning.labels.gui.store import LabelStore
from legnav.log.labels import Label, write_labels
from legnav.log import LogWriter
from legnav.log import LogReader, labels_path, read_steps
from legnav.log.steps import read_labels
from legnav.schemas import Action, LogKind, LogMetadata, Source, messages, topics
from logfactory import T0_NS, write_walk_log

WALL_NS = 1_750_000_000 * 10**9  # a wall clock far from the log's T0, as old sidecars used


def _gui(log: Path) -> dict[int, Action]:
    return {i: r[Source.GUI].action for i, r in read_labels(labels_path(log)).items() if Source.GUI in r}


def _flow(log: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "legnav", "label", "flow", str(log), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_label_flow_beside_an_open_gui_loses_no_acknowledged_label(tmp_path: Path, server_factory) -> None:  # noqa: F811
    log = write_walk_log(tmp_path / "walk.mcap", steps=8)
    srv = server_factory(log)
    acked: dict[int, str] = {}
    for pos, a in ((0, "left"), (1, "forward")):
        assert srv.post("/api/label", {"pos": pos, "action": a})["step"]["gui"] == a
        acked[pos] = a
    out = _flow(log)  # the GUI is appending to the sidecar: flow must not swap it
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and str(log) in lines[0] and "open in another labeller" in lines[0], out.stderr
    for pos, a in ((2, "right"), (3, "stay"), (4, "backward")):
        assert srv.post("/api/label", {"pos": pos, "action": a})["step"]["gui"] == a
        acked[pos] = a
    srv.kill()  # no shutdown: the sidecar is cut short, the lock goes with the process
    assert {k: v.name.lower() for k, v in _gui(log).items()} == acked
    out = _flow(log)
    assert out.returncode == 0, out.stderr
    labels = read_labels(labels_path(log))
    assert {k: v.name.lower() for k, v in _gui(log).items()} == acked
    assert sum(Source.FLOW in r for r in labels.values()) == 8
    srv2 = server_factory(log)
    state = srv2.get("/api/state")["steps"]
    assert {s["pos"]: s["gui"] for s in state if s["gui"]} == acked
    assert srv2.post("/api/label", {"pos": 5, "action": "left"})["step"]["gui"] == "left"
    srv2.stop()
    acked[5] = "left"
    assert {k: v.name.lower() for k, v in _gui(log).items()} == acked


def test_labellers_racing_the_gui_keep_every_label(tmp_path: Path) -> None:
    """A batch labeller rewriting the sidecar in a loop while GUI sessions open,
    label and close: every label the GUI acknowledged is in the sidecar at the end."""
    log = write_walk_log(tmp_path / "walk.mcap", steps=12)
    steps = read_steps(log, with_frames=False)
    idm = [Label(s.index, s.stamp_ns, Action.STAY, 0.5) for s in steps[:-1]]
    stop = threading.Event()
    outcome = {"written": 0, "refused": 0}

    def labeller() -> None:
        deadline = time.monotonic() + 60
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                write_labels(log, idm, Source.IDM, log_sha256="x")
                outcome["written"] += 1
            except LogError as e:
                assert "open in another labeller" in str(e)
                outcome["refused"] += 1

    acked: dict[int, Action] = {}
    worker = threading.Thread(target=labeller)
    worker.start()
    try:
        for session in range(4):
            for attempt in range(100):
                try:
                    store = LabelStore(log)
                    break
                except LogError:
                    time.sleep(0.01)  # the labeller is mid-rewrite; the GUI waits its turn
            else:
                pytest.fail("the GUI never got the sidecar")
            with store:
                for k in range(3):
                    pos = (session * 3 + k) % 12
                    action = Action((session + k) % 5)
                    store.label(pos, action)
                    acked[steps[pos].index] = action
                    time.sleep(0.02)
            time.sleep(0.05)  # the labeller's turn
    finally:
        stop.set()
        worker.join(timeout=60)
    assert outcome["written"] > 0, outcome
    assert _gui(log) == acked
    assert all(Source.IDM in r for i, r in read_labels(labels_path(log)).items() if i < 11)


def test_old_sidecar_on_action_with_wall_clock_times_is_read_and_moved(tmp_path: Path) -> None:
    """A sidecar written before the label topic: `/action`, wall-clock log times.
    It still reads; the GUI's and the labellers' rewrites move it to the label topic at
    step log times, and a label given after the rewrite is the newest."""
    log = write_walk_log(tmp_path / "walk.mcap", steps=4)
    with LogWriter(labels_path(log), LogMetadata(kind=LogKind.LABELS, extra={"labeller": "old"})) as w:
        for step, a in ((0, Action.LEFT), (1, Action.RIGHT)):
            w.write(
                topics.ACTION,
                messages.nav_action(T0_NS + step * 10**9, step, a, Source.GUI),
                log_time_ns=WALL_NS + step,
            )
        w.write(topics.ACTION, messages.nav_action(T0_NS, 0, Action.STAY, Source.GUI), log_time_ns=WALL_NS + 10)
        w.write(
            topics.ACTION,
            messages.nav_action(T0_NS + 2 * 10**9, 2, Action.FORWARD, Source.IDM, confidence=0.9),
            log_time_ns=WALL_NS + 11,
        )
    assert _gui(log) == {0: Action.STAY, 1: Action.RIGHT}
    with LabelStore(log) as store:
        assert store.resumed.gui_labels == 2
        assert store.undo() == 0  # the old file's last GUI label was step 0's: its order is kept
        store.label(1, Action.BACKWARD)  # written at step time, before the old wall-clock one, yet newer
        store.label(0, Action.FORWARD)
    write_labels(log, [Label(3, T0_NS + 3 * 10**9, Action.LEFT, 0.4)], Source.FLOW, log_sha256="x")
    labels = read_labels(labels_path(log))
    assert _gui(log) == {0: Action.FORWARD, 1: Action.BACKWARD}
    assert labels[2][Source.IDM].action == Action.FORWARD and labels[3][Source.FLOW].action == Action.LEFT
    span = {s.index: s.log_time_ns for s in read_steps(log, with_frames=False)}
    with LogReader(labels_path(log)) as r:
        assert not list(r.messages([topics.ACTION]))
        found = [(m.log_time_ns, r.decode(m).step) for m in r.messages([topics.LABEL])]
        assert r.metadata.extra["labeller"] == "old"  # type: ignore[union-attr]
    assert found and all(t == span[int(step)] for t, step in found)


def test_labels_at_one_step_time_keep_their_order_in_both_readers(tmp_path: Path) -> None:
    """Every label of a step shares its log time: the order they were given decides,
    in our reader and in rerun's (the replay's lanes)."""
    from legnav.replay._rerun import rows as rerun_rows

    log = write_walk_log(tmp_path / "walk.mcap", steps=5)
    with LabelStore(log) as store:
        store.label(0, Action.LEFT)
        store.label(0, Action.RIGHT)  # relabel: the newest wins
        store.label(1, Action.STAY)
        store.label(2, Action.FORWARD)
        store.label(2, Action.BACKWARD)
        store.undo()  # retracts step 2
        store.label(3, Action.LEFT)
    write_labels(log, [Label(s, T0_NS + s * 10**9, Action.STAY, 0.3) for s in range(5)], Source.FLOW, log_sha256="x")
    want = read_labels(labels_path(log))
    assert rerun_rows.read_labels(labels_path(log)) == want
    assert _gui(log) == {0: Action.RIGHT, 1: Action.STAY, 3: Action.LEFT}
    assert all(want[s][Source.FLOW].action == Action.STAY for s in range(5))
