"""Progress off a terminal (nohup, CI, a pipe): whole lines, one per stage and one per
`LINE_INTERVAL_S` of a long one, never a redraw; on a terminal, tqdm's own bar."""

from __future__ import annotations

import io
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from tqdm import tqdm

from legnav import progress
from legnav.progress import LineBar, progress_bar
from logfactory import write_walk_log


def test_a_quick_stage_off_a_terminal_is_one_line() -> None:
    out = io.StringIO()
    for _ in progress_bar(range(50_000), desc="demos navworld", unit="ep", file=out):
        pass
    text = out.getvalue()
    assert "\r" not in text and text.count("\n") == 1, repr(text)
    assert text.startswith("demos navworld: 100% 50000/50000 [")
    inner = io.StringIO()  # transient on a terminal (leave=False): no line when quick
    for _ in progress_bar(range(50_000), desc="place depth", unit="place", file=inner, leave=False):
        pass
    assert inner.getvalue() == ""


def test_a_long_stage_off_a_terminal_is_a_line_per_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(progress, "LINE_INTERVAL_S", 0.25)
    out = io.StringIO()
    t0 = time.monotonic()
    with progress_bar(total=40, desc="bridges", unit="bridge", file=out) as bar:
        for i in range(40):  # 1.2 s, updated 33 times a second
            time.sleep(0.03)
            bar.update(1)
            bar.set_postfix(moved=i)  # refreshes: gated too
            if i == 10:
                tqdm.write("a message between the lines", file=out)
    elapsed = time.monotonic() - t0
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue() and "a message between the lines" in lines
    progress_lines = [line for line in lines if line.startswith("bridges: ")]
    assert 2 <= len(progress_lines) <= elapsed / 0.25 + 1, lines  # not one per update (40)
    assert progress_lines[-1].startswith("bridges: 100% 40/40 [")


def test_on_a_terminal_it_is_tqdm_and_disable_none_keeps_its_meaning() -> None:
    master, slave = os.openpty()
    try:
        with os.fdopen(slave, "w") as tty:
            bar = progress_bar(total=3, file=tty)
            assert type(bar) is tqdm and not bar.disable
            bar.close()
    finally:
        os.close(master)
    assert isinstance(progress_bar(total=3, file=io.StringIO()), LineBar)
    quiet = progress_bar(total=3, file=io.StringIO(), disable=None)  # tqdm's "only on a terminal"
    assert type(quiet) is tqdm and quiet.disable


def test_label_flow_through_a_pipe_writes_one_progress_line(tmp_path: Path) -> None:
    for i in range(3):
        write_walk_log(tmp_path / f"walk{i}.mcap", steps=4)
    out = subprocess.run(
        [sys.executable, "-m", "legnav", "label", "flow", str(tmp_path)], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stderr
    assert [line.split(" [")[0] for line in out.stderr.splitlines()] == ["flow labels: 100% 3/3"], out.stderr
