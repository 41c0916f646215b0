"""Sub-commands of the replay package: info, recover."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "info",
        help="what a log holds: kind, duration, topics, rates, gaps, cameras, metadata",
        description="Print a table per log (or --json). Example: legnav info logs/navworld/human",
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help="log files or folders (searched recursively)")
    p.add_argument("--json", action="store_true", help="one JSON object per log, one per line")
    p.set_defaults(func=_info)

    p = sub.add_parser(
        "recover",
        help="rewrite the readable part of a broken log as a valid, indexed log",
        description="Every readable message into a new log; the original is never touched. "
        "Example: legnav recover walk.mcap -o walk.fixed.mcap",
    )
    p.add_argument("log", metavar="BROKEN.mcap")
    p.add_argument("-o", "--output", required=True, metavar="FIXED.mcap")
    p.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    p.set_defaults(func=_recover)


def _info(args: argparse.Namespace) -> int:
    from .info import format_info, log_info
    from .logset import expand_logs

    for i, path in enumerate(expand_logs(args.logs)):
        info = log_info(path)
        if args.json:
            print(json.dumps(info))
        else:
            print(("\n" if i else "") + format_info(info))
    return 0


def _recover(args: argparse.Namespace) -> int:
    from .recover import recover

    result = recover(args.log, args.output, overwrite=args.force)
    state = "input was complete" if result.complete else f"input broke off: {result.reason}"
    print(f"kept {result.kept} messages in {args.output} ({state})")
    return 0
