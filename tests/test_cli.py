"""The `legnav` command as a user runs it: tables, JSON, recover, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from legnav import __version__


def legnav(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "legnav", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def test_help_and_version() -> None:
    out = legnav("--help")
    assert out.returncode == 0 and "info" in out.stdout and "recover" in out.stdout
    out = legnav("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"legnav {__version__}"


def test_info_table_and_json(walk_log, tmp_path: Path) -> None:
    path = walk_log(steps=4, drop={(2, "chest")})
    out = legnav("info", str(path))
    assert out.returncode == 0, out.stderr
    assert "kind       sim" in out.stdout and "/camera/head/image/compressed" in out.stdout
    assert "head (human, 0.60 m" in out.stdout
    out = legnav("info", "--json", str(tmp_path))
    assert out.returncode == 0, out.stderr
    (info,) = [json.loads(line) for line in out.stdout.splitlines()]
    counts = {t["topic"]: t["count"] for t in info["topics"]}
    assert counts["/step"] == 5 and counts["/action"] == 4 and counts["/camera/chest/image/compressed"] == 4
    assert info["kind"] == "sim" and info["duration_s"] == pytest.approx(4.0) and info["complete"]
    assert {c["name"] for c in info["rig"]} == {"head", "chest", "waist"}
    step_row = next(t for t in info["topics"] if t["topic"] == "/step")
    assert step_row["rate_hz"] == pytest.approx(1.0) and step_row["gaps"] == []


def test_info_reports_gaps(walk_log) -> None:
    drop = {(i, "head") for i in (5, 6, 7)}
    path = walk_log(steps=12, drop=drop)
    out = legnav("info", "--json", str(path))
    info = json.loads(out.stdout)
    head = next(t for t in info["topics"] if t["topic"] == "/camera/head/image/compressed")
    assert head["gaps"] == [{"at_s": 4.0, "length_s": 4.0}]


def test_recover_prints_what_it_kept(walk_log, tmp_path: Path) -> None:
    full = walk_log(steps=40, chunk_size_bytes=4096)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:-3000])
    fixed = tmp_path / "fixed.mcap"
    out = legnav("recover", str(cut), "-o", str(fixed))
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("kept ") and "broke off" in out.stdout
    info = json.loads(legnav("info", "--json", str(fixed)).stdout)
    assert info["complete"] and 0 < info["message_count"] == int(out.stdout.split()[1])
    again = legnav("recover", str(cut), "-o", str(fixed))
    assert again.returncode == 2 and "already exists" in again.stderr


def _bad_inputs(tmp: Path, walk_log) -> dict[str, Path]:
    (tmp / "empty.mcap").write_bytes(b"")
    (tmp / "notes.mcap").write_text("hello, I am text\n")
    (tmp / "image.mcap").write_bytes(b"\x89PNG\r\n\x1a\n" + os.urandom(64))
    (tmp / "noise.mcap").write_bytes(b"\x00\xfe" + os.urandom(200))
    return {
        "missing": tmp / "missing.mcap",
        "empty": tmp / "empty.mcap",
        "text": tmp / "notes.mcap",
        "png": tmp / "image.mcap",
        "random": tmp / "noise.mcap",
    }


EXPECTED = {
    "missing": "no such file",
    "empty": "empty file",
    "text": "not an MCAP file (looks like text)",
    "png": "not an MCAP file (looks like a PNG image)",
    "random": "not an MCAP file",
}

#: Every sub-command that reads a log, with `{log}` and `{out}` placeholders.
LOG_COMMANDS = [
    ["info", "{log}"],
    ["recover", "{log}", "-o", "{out}"],
    ["replay", "{log}", "--save", "{out}.rrd"],
    ["convert", "{log}", "-o", "{out}"],
    ["label", "flow", "{log}"],
    ["label", "gui", "{log}", "--port", "0"],
    ["train", "fdn", "{log}", "-o", "{out}.pt", "--steps", "1"],
    ["eval", "labels", "{log}"],
]


@pytest.mark.parametrize("command", LOG_COMMANDS, ids=lambda c: "-".join(c[:2]).replace("-{log}", ""))
def test_bad_input_is_one_line_and_exit_2(command: list[str], tmp_path: Path, walk_log, capsys) -> None:
    from legnav.cli import main

    for kind, path in _bad_inputs(tmp_path, walk_log).items():
        argv = [a.format(log=path, out=tmp_path / f"out_{kind}.mcap") for a in command]
        rc = main(argv)  # in-process: the same code path as the console script, without start-up cost
        out = capsys.readouterr()
        assert rc == 2, (kind, out.out, out.err)
        lines = out.err.strip().splitlines()
        assert len(lines) == 1, (kind, out.err)
        expected = EXPECTED[kind]
        if command[0] == "convert" and kind != "missing":  # convert also accepts bags, and says so
            expected = "not a ROS 1 bag, ROS 2 bag or MCAP log"
        assert lines[0].startswith("legnav: error: ") and str(path) in lines[0] and expected in lines[0], lines
        assert "Traceback" not in out.err


def test_truncated_log_is_a_warning_for_info(walk_log, tmp_path: Path) -> None:
    full = walk_log(steps=30, chunk_size_bytes=4096)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:-2000])
    out = legnav("info", str(cut))
    assert out.returncode == 0
    assert "TRUNCATED" in out.stdout and "warning" in out.stderr and "Traceback" not in out.stderr
