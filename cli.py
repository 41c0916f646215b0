"""The `legnav` command: parses arguments and delegates, nothing more.

Each package contributes its sub-commands through `commands.register(sub)`;
every LegnavError becomes one line on stderr and exit code 2, here and only here.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from . import __version__
from .errors import LegnavError
from .flags import check_outputs
from .log.signals import exit_on_signals

#: Modules with a `register(subparsers)` function, in `--help` order.
COMMAND_MODULES = [
    "legnav.replay.commands",
    "legnav.convert.commands",
    "legnav.recorder.commands",
    "legnav.sim.commands",
    "legnav.learning.commands",
    "legnav.learning.gui_commands",
    "legnav.learning.imitation_commands",
    "legnav.pipelines.commands",
    "legnav.robot_link.commands",
    "legnav.learning.nav.commands",
]


class Parser(argparse.ArgumentParser):
    """Bad flags end in one line and exit code 2, like every other error (sub-commands
    are made of the same class)."""

    def error(self, message: str) -> NoReturn:
        where = self.prog.removeprefix("legnav").strip()
        self.exit(2, f"legnav: error: {where + ': ' if where else ''}{message} (see `{self.prog} --help`)\n")


class _OneLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"legnav: {record.levelname.lower()}: {record.getMessage()}"


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="legnav",
        description=(
            "Legged-robot visual navigation from human demonstrations: record, replay, "
            "simulate, train, evaluate and drive. Everything is an MCAP log."
        ),
        epilog="Run `legnav COMMAND --help` for one command's options and an example.",
    )
    parser.add_argument("--version", action="version", version=f"legnav {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # a bad flag, one line (Parser.error): the exit code, as for every error
        if e.code == 2:
            return 2
        raise  # --help and --version
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLine())
    root = logging.getLogger("legnav")
    root.handlers[:] = [handler]
    root.setLevel(logging.DEBUG if args.verbose else logging.INFO)
    root.propagate = False
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        # SIGTERM and SIGHUP unwind like Ctrl-C, so every command's temporary files,
        # open logs and servers are cleaned up on the way out, whichever signal ends it.
        with exit_on_signals():
            check_outputs(parser, args)
            return int(args.func(args) or 0)
    except LegnavError as e:
        print(f"legnav: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("legnav: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
