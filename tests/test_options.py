"""Options dataclasses as flags (`flags.flag`, `add_flags`, `options_from`): a command's parser
is derived from its options class, so the command line and a Python caller get the same
defaults, and a subclass's default shows in its help."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import pytest

from legnav.cli import build_parser
from legnav.flags import COUNT, add_flags, flag, options_from
from legnav.learning import options as o

LOG = ["x.mcap"]
CASES: list[tuple[tuple[str, ...], type, list[str], dict[str, Any]]] = [
    (("train", "fdn"), o.TrainFDNOptions, [*LOG, "-o", "m.pt"], {"logs": LOG, "output": Path("m.pt")}),
    (
        ("train", "idm"),
        o.TrainIDMOptions,
        ["--fdn", "f.pt", *LOG, "-o", "m.pt"],
        {"logs": LOG, "fdn": Path("f.pt"), "output": Path("m.pt")},
    ),
    (
        ("label", "idm"),
        o.LabelIDMOptions,
        ["--fdn", "f.pt", "--idm", "i.pt", *LOG],
        {"logs": LOG, "fdn": Path("f.pt"), "idm": Path("i.pt")},
    ),
    (("label", "flow"), o.LabelFlowOptions, LOG, {"logs": LOG}),
    (("eval", "fdn"), o.EvalFDNOptions, LOG, {"logs": LOG}),
    (
        ("eval", "idm"),
        o.EvalIDMOptions,
        ["--fdn", "f.pt", "--idm", "i.pt", *LOG],
        {"logs": LOG, "fdn": Path("f.pt"), "idm": Path("i.pt")},
    ),
    (("eval", "labels"), o.EvalLabelsOptions, LOG, {"logs": LOG}),
]


@pytest.mark.parametrize("path, cls, argv, given", CASES, ids=lambda x: " ".join(x) if isinstance(x, tuple) else None)
def test_only_the_required_flags_give_the_options_defaults(
    path: tuple[str, ...], cls: type, argv: list[str], given: dict[str, Any]
) -> None:
    args = build_parser().parse_args([*path, *argv])
    assert options_from(cls, args) == cls(**given)


def test_every_flag_is_typed_and_read_back() -> None:
    args = build_parser().parse_args(
        [
            "train",
            "idm",
            "--fdn",
            "f.pt",
            *LOG,
            "-o",
            "m.pt",
            "--cameras",
            "a, b,",
            "--quiet",
            "--steps",
            "9",
            "--time-limit",
            "2m",
            "--checkpoint-every",
            "3",
            "--hidden",
            "8",
        ]
    )
    opts = options_from(o.TrainIDMOptions, args)
    assert (opts.cameras, opts.progress, opts.steps, opts.time_limit_s, opts.checkpoint_every, opts.hidden) == (
        ["a", "b"],
        False,
        9,
        120.0,
        3,
        8,
    )
    assert opts.log_every == 50  # not a flag: the class's default


@dataclasses.dataclass(kw_only=True)
class _Base:
    name: str = flag(help="a name")
    count: int = flag(default=3, type=COUNT, metavar="N", help="how many (default %(default)s)")
    progress: bool = flag("--quiet", default=True, help="no bars")


@dataclasses.dataclass(kw_only=True)
class _Sub(_Base):
    count: int = 7
    lead: str | None = flag(default=None, first=True)


def test_a_subclass_changes_a_default_and_leads_with_its_inputs(capsys: pytest.CaptureFixture[str]) -> None:
    p = argparse.ArgumentParser(prog="x")
    add_flags(p, _Sub)
    text = p.format_help()
    assert "how many (default 7)" in text and "--count N" in text and "--lead LEAD" in text
    assert text.index("--lead") < text.index("--name") < text.index("--count") < text.index("--quiet")
    assert options_from(_Sub, p.parse_args(["--name", "a", "--quiet"])) == _Sub(name="a", progress=False)
    with pytest.raises(SystemExit):
        p.parse_args([])
    assert "the following arguments are required: --name" in capsys.readouterr().err
