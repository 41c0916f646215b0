"""Every flag of every command, from the real argparse tree (so a new flag is swept
the day it is added): numbers out of range, NaN, infinity and huge values end in one
line and exit code 2, and no output may be one of the inputs."""

from __future__ import annotations

import argparse
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from legnav.cli import build_parser, main
from legnav.flags import Duration, Endpoint, Float, Int, Numbers, _Output
from logfactory import write_walk_log

SWEEP = ("0", "-1", "nan", "inf", "100000000000000000000", "1e300")
NEVER = ("nan", "inf", "100000000000000000000", "1e300")
#: dests that name what a command writes: each must be typed as an output.
OUTPUT_DESTS = {"output", "save", "record", "rerun", "view_save"}


def commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from commands(sub, (*path, name))


def numeric_flags() -> list[tuple[tuple[str, ...], argparse.Action]]:
    out = []
    for path, parser in commands(build_parser()):
        for a in parser._actions:
            if not a.option_strings or isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                continue
            typed = isinstance(a.type, (Int, Float, Numbers, Endpoint))
            plain = a.type in (int, float) or (
                a.type is None
                and isinstance(a.default, (int, float))
                and not isinstance(a.default, bool)
                and a.nargs != 0
            )
            if typed or plain:
                out.append((path, a))
    return out


FLAGS = numeric_flags()
_PARSER = build_parser()


def test_the_sweep_sees_every_command() -> None:
    paths = {p for p, _ in commands(build_parser())}
    assert {("sim", "demos"), ("train", "fdn"), ("replay",), ("record",), ("robot", "serve"), ("drive",)} <= paths
    assert len(FLAGS) > 60, len(FLAGS)


@pytest.mark.parametrize(
    "path, action",
    FLAGS,
    ids=lambda x: x if isinstance(x, str) else (" ".join(x) if isinstance(x, tuple) else x.option_strings[-1]),
)
def test_numeric_flag_rejects_bad_values_in_one_line(
    path: tuple[str, ...], action: argparse.Action, capsys, monkeypatch
) -> None:
    import legnav.cli

    monkeypatch.setattr(legnav.cli, "build_parser", lambda parser=_PARSER: parser)  # parsing does not change it
    flag = action.option_strings[-1]
    assert isinstance(action.type, (Int, Float, Numbers, Endpoint)), (
        f"legnav {' '.join(path)} {flag}: type it with a legnav.flags converter (Int, Float, ...), not {action.type}"
    )
    for value in SWEEP:
        if isinstance(action.type, Endpoint):
            value = f"tcp/127.0.0.1:{value}"
        try:
            action.type(value)
            accepted = True
        except argparse.ArgumentTypeError:
            accepted = False
        if accepted:
            assert value not in NEVER, f"{flag} accepts {value}"
            continue
        code = main([*path, f"{flag}={value}"])
        err = capsys.readouterr().err
        assert code == 2, (flag, value)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("legnav: error: ") and flag in lines[0], (flag, value, err)
        assert "Traceback" not in err


def test_a_rejected_flag_as_a_user_sees_it() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "legnav", "sim", "demos", "-n", "99999999999999999999", "-o", "x"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "-n/--episodes" in out.stderr, out.stderr


def test_every_output_flag_is_typed_as_an_output() -> None:
    for path, parser in commands(build_parser()):
        for a in parser._actions:
            if a.dest in OUTPUT_DESTS:
                assert isinstance(a.type, _Output), (
                    f"legnav {' '.join(path)} {a.option_strings}: type=output_file/folder/path"
                )


def _inputs(tmp: Path) -> dict[str, Path]:
    log = write_walk_log(tmp / "walk.mcap", steps=2)
    video = tmp / "a.mp4"
    video.write_bytes(b"not really a video")
    model = tmp / "fdn.pt"
    model.write_bytes(b"a model")
    return {"log": log, "video": video, "model": model, "dir": tmp}


#: A command per output flag, writing over one of its inputs.
OVER_INPUTS = [
    ["recover", "{log}", "-o", "{log}", "--force"],
    ["replay", "{log}", "--save", "{log}"],
    ["convert", "{log}", "-o", "{log}", "--force"],
    ["convert", "{log}", "-o", "{dir}", "--force"],  # a bag folder that holds the log
    ["ingest", "{video}", "{video}", "--names", "a,b", "-o", "{video}", "--force"],
    ["train", "fdn", "{log}", "-o", "{log}", "--force"],
    ["train", "idm", "--fdn", "{model}", "{log}", "-o", "{model}", "--force"],
    ["train", "fdn", "{log}", "-o", "x.pt", "--rerun", "{log}"],
    ["train", "imitation", "--fdn", "{model}", "{log}", "-o", "{model}", "--force"],
    ["drive", "--goal", "{log}", "--record", "{log}", "--force"],
    ["eval", "--world", "navworld", "--policy", "{model}", "-o", "{dir}"],
]


@pytest.mark.parametrize("argv", OVER_INPUTS, ids=lambda a: " ".join(a[:2]))
def test_no_output_replaces_an_input(argv: list[str], tmp_path: Path, capsys) -> None:
    paths = _inputs(tmp_path)
    before = {k: p.read_bytes() for k, p in paths.items() if p.is_file()}
    listing = sorted(tmp_path.iterdir())
    assert main([a.format(**paths) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "an output never replaces an input" in err, err
    assert {k: p.read_bytes() for k, p in paths.items() if p.is_file()} == before
    assert sorted(tmp_path.iterdir()) == listing


def test_output_folder_and_file_kinds(tmp_path: Path, capsys) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=2)
    (tmp_path / "adir").mkdir()
    assert main(["recover", str(log), "-o", str(tmp_path / "adir"), "--force"]) == 2
    assert "is a folder; give a file name" in capsys.readouterr().err
    assert main(["sim", "demos", "-n", "1", "-o", str(log)]) == 2
    assert "is a file; give a folder" in capsys.readouterr().err
    # a missing folder for an output is made
    assert main(["recover", str(log), "-o", str(tmp_path / "new" / "deeper" / "fixed.mcap")]) == 0
    assert (tmp_path / "new" / "deeper" / "fixed.mcap").is_file()


def test_train_imitation_needs_force_over_an_existing_checkpoint(tmp_path: Path, capsys) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=2)
    old = tmp_path / "upn.pt"
    old.write_bytes(b"an earlier model")
    assert main(["train", "imitation", str(log), "-o", str(old)]) == 2
    err = capsys.readouterr().err
    assert "already exists (pass --force" in err and err.count("\n") == 1
    assert old.read_bytes() == b"an earlier model"


def test_duration_and_lists() -> None:
    d = Duration()
    assert d("90m") == 5400 and d("1.5h") == 5400 and d("45") == 45
    for bad in ("0", "-1m", "nan", "infh", "1e300", "two hours"):
        with pytest.raises(argparse.ArgumentTypeError):
            d(bad)
    pair = Numbers(Float(0, 1), count=2)
    assert pair("0.5,0.25") == (0.5, 0.25)
    with pytest.raises(argparse.ArgumentTypeError):
        pair("0.5")
