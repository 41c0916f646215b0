"""An empty result is not a success: a log cut short before its first whole chunk gives
`recover`, `replay --save`, `convert` and `label flow` nothing to keep, and each says so
in one line, exits 2 and leaves no output behind. One such log in a folder of good ones
is warned about and left out; the others are done."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from legnav.log import LogReader, LogWriter
from legnav.schemas import LogKind, LogMetadata
from logfactory import write_walk_log


def legnav(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "legnav", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def cut_log(path: Path) -> Path:
    """A walk log cut at a third of its bytes: inside its only chunk, so no message is whole."""
    full = write_walk_log(path.with_name("whole_" + path.name), steps=5)
    path.write_bytes(full.read_bytes()[: full.stat().st_size // 3])
    full.unlink()
    with LogReader(path) as r:
        assert r.truncated and r.readable_messages == 0
    return path


def listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


COMMANDS = {
    "recover": (
        ["recover", "cut.mcap", "-o", "fixed.mcap"],
        "cut.mcap: nothing to recover: it breaks off before its first whole message",
    ),
    "replay": (
        ["replay", "cut.mcap", "--save", "cut.rrd", "--no-progress"],
        "cut.mcap: nothing to replay: it breaks off before its first whole message",
    ),
    "convert": (
        ["convert", "cut.mcap", "-o", "cut_bag"],
        "cut.mcap: nothing to convert: it breaks off before its first whole message",
    ),
    "label flow": (
        ["label", "flow", "cut.mcap", "--quiet"],
        "cut.mcap: label flow: no step labelled: it breaks off before its first whole message",
    ),
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_a_log_cut_before_its_first_chunk_is_one_line_exit_2_and_no_output(tmp_path: Path, command: str) -> None:
    cut_log(tmp_path / "cut.mcap")
    before = listing(tmp_path)
    argv, said = COMMANDS[command]
    out = legnav(*argv, cwd=tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"legnav: error: {said}"), out.stderr
    assert out.stdout == ""
    assert listing(tmp_path) == before  # no output, no temporary file, no sidecar


def test_an_empty_whole_log_is_refused_as_well(tmp_path: Path) -> None:
    LogWriter(tmp_path / "empty.mcap", LogMetadata(kind=LogKind.HUMAN)).close()
    for argv, said in (
        (["recover", "empty.mcap", "-o", "fixed.mcap"], "nothing to recover: it holds no messages"),
        (["replay", "empty.mcap", "--save", "e.rrd"], "nothing to replay: it holds no messages"),
        (["convert", "empty.mcap", "-o", "bag"], "nothing to convert: it holds no messages"),
    ):
        out = legnav(*argv, cwd=tmp_path)
        assert out.returncode == 2 and out.stderr.strip() == f"legnav: error: empty.mcap: {said}" + (
            "; nothing written" if argv[0] != "replay" else ""
        ), out.stderr
    assert listing(tmp_path) == ["empty.mcap"]


def test_a_cut_log_among_good_ones_is_warned_about_and_the_rest_is_done(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    write_walk_log(logs / "a.mcap", steps=4)
    cut_log(logs / "b.mcap")
    out = legnav("replay", "logs", "--save", "all.rrd", "--no-progress", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr.strip() == (
        "legnav: warning: logs/b.mcap: nothing to replay: it breaks off before its first "
        "whole message (no valid footer: the writer did not finish); left out"
    )
    assert out.stdout.startswith("saved all.rrd: 1 log(s), ") and (tmp_path / "all.rrd").stat().st_size > 0
    out = legnav("label", "flow", "logs", "--quiet", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "logs/b.mcap: label flow: no step labelled: it breaks off" in out.stderr
    assert out.stdout.strip() == "labelled 4 steps in 2 logs (source FLOW)"
    assert sorted(p.name for p in logs.iterdir()) == ["a.labels.mcap", "a.mcap", "b.mcap"]


def test_a_bare_ros2_mcap_cut_before_its_first_chunk_converts_to_nothing(tmp_path: Path) -> None:
    """Not a legnav log (no metadata record): `convert` reads it as a ROS 2 bag."""
    from mcap.writer import Writer

    from legnav.schemas import messages, schema_text, serialize, topics

    whole = tmp_path / "whole.mcap"
    with open(whole, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        sid = w.register_schema(topics.POSE_TYPE, "ros2msg", schema_text(topics.POSE_TYPE))
        cid = w.register_channel("/odom_pose", "cdr", sid)
        for i in range(50):
            w.add_message(
                cid, log_time=i, data=serialize(messages.pose_stamped(i, i, 0, 0), topics.POSE_TYPE), publish_time=i
            )
        w.finish()
    from mcap.reader import make_reader

    with open(whole, "rb") as f:
        (chunk,) = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    (tmp_path / "bare.mcap").write_bytes(whole.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])
    whole.unlink()
    out = legnav("convert", "bare.mcap", "-o", "bare_log.mcap", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().startswith(
        "legnav: error: bare.mcap: nothing to convert: it breaks off before its first whole message"
    ), out.stderr
    assert listing(tmp_path) == ["bare.mcap"]
