"""Sub-commands of the replay package: info, recover, replay."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..flags import LOGS_HELP, PORT, Float, output_file

#: A window edge in seconds after a log's first message.
_OFFSET_S = Float(0, 10**9)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "info",
        help="what a log holds: kind, duration, topics, rates, gaps, cameras, metadata",
        description="Print a table per log (or --json). Example: legnav info logs/navworld/human",
    )
    p.add_argument(
        "logs",
        nargs="+",
        metavar="LOG",
        help="log files or folders (searched recursively); a file that cannot be read is reported "
        "as BAD (with --json: an object with its error) and the others are still shown; exit 2 if any is bad",
    )
    p.add_argument("--json", action="store_true", help="one JSON object per log, one per line")
    p.set_defaults(func=_info)

    p = sub.add_parser(
        "recover",
        help="rewrite the readable part of a broken log as a valid, indexed log",
        description="Every readable message into a new log; the original is never touched. "
        "Example: legnav recover walk.mcap -o walk.fixed.mcap",
    )
    p.add_argument("log", metavar="BROKEN.mcap")
    p.add_argument("-o", "--output", required=True, metavar="FIXED.mcap", type=output_file)
    p.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    p.set_defaults(func=_recover)
    _register_replay(sub)


def _info(args: argparse.Namespace) -> int:
    from ..errors import LegnavError
    from ..log.info import format_info, log_info
    from ..log.logset import expand_logs

    bad: list[LegnavError] = []
    for i, path in enumerate(expand_logs(args.logs, check=False)):
        try:
            info = log_info(path)
        except LegnavError as e:  # reported in its place; the other logs are still shown
            bad.append(e)
            if args.json:
                print(json.dumps({"path": str(path), "error": str(e)}))
            else:
                print(("\n" if i else "") + f"{path}\n  BAD        {getattr(e, 'problem', e)}")
            continue
        if args.json:
            print(json.dumps(info))
        else:
            print(("\n" if i else "") + format_info(info))
    if len(bad) == 1:
        raise bad[0]
    if bad:
        raise LegnavError(f"{len(bad)} of the logs given cannot be read (marked BAD above), the first: {bad[0]}")
    return 0


def _recover(args: argparse.Namespace) -> int:
    from ..log.recover import recover

    result = recover(args.log, args.output, overwrite=args.force)
    state = "input was complete" if result.complete else f"input broke off: {result.reason}"
    print(f"kept {result.kept} messages in {args.output} ({state})")
    return 0


def _register_replay(sub: Any) -> None:
    p = sub.add_parser(
        "replay",
        help="open logs in rerun: cameras, top-down map, actions with their source, outcomes",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Stream logs into rerun, one recording per log (a folder replays all its logs).\n"
            "Default: the native viewer (the one open on --grpc-port, else a new one; needs a\n"
            "display); --save writes an .rrd; --web serves the web viewer\n"
            "on 127.0.0.1 and prints its URL. Timelines: log_time, step, episode.\n\n"
            "Example: legnav replay logs/navworld/human/ep_000000.mcap --save ep0.rrd"
        ),
    )
    p.add_argument("logs", nargs="+", metavar="LOG", help=LOGS_HELP)
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--save", metavar="OUT.rrd", type=output_file, help="write a recording file; no viewer")
    mode.add_argument("--web", action="store_true", help="serve the web viewer and print its URL (Ctrl-C stops)")
    p.add_argument(
        "--topics",
        action="append",
        metavar="T1,T2",
        help="only these topics (names or globs like '/camera/*'; repeatable)",
    )
    p.add_argument(
        "--from",
        dest="from_s",
        type=_OFFSET_S,
        metavar="SECONDS",
        help="start of the window, seconds after each log's first message",
    )
    p.add_argument(
        "--to",
        dest="to_s",
        type=_OFFSET_S,
        metavar="SECONDS",
        help="end of the window (exclusive), seconds after each log's first message",
    )
    p.add_argument("--bind", default="127.0.0.1", help="--web: address to listen on (default 127.0.0.1)")
    p.add_argument("--web-port", type=PORT, default=9090, help="--web: HTTP port of the viewer (0: any free port)")
    p.add_argument(
        "--grpc-port",
        type=PORT,
        default=9876,
        help="gRPC port of the viewer (--web, or the native viewer: one open there is used, else one is "
        "started; 0: any free port)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from .rerun_replay import ReplayOptions
    from .rerun_sinks import NativeViewer, WebViewer, replay_save, replay_spawn, replay_web

    topics = tuple(t.strip() for arg in (args.topics or []) for t in arg.split(",") if t.strip())
    options = ReplayOptions(topics=topics, from_s=args.from_s, to_s=args.to_s, progress=not args.no_progress)
    if args.save:
        stats = replay_save(args.logs, args.save, options)
        print(f"saved {args.save}: {stats.summary()}")
        return 0
    if not args.web:
        viewer = NativeViewer(args.grpc_port)
        stats = replay_spawn(args.logs, options, viewer)
        print(f"sent to the viewer ({viewer.describe()}): {stats.summary()}")
        return 0
    from .rerun_replay import plan_replay

    plan_replay(args.logs, options)  # bad logs or --topics fail before a server starts
    with WebViewer(bind=args.bind, web_port=args.web_port, grpc_port=args.grpc_port) as web:
        print(f"web viewer: {web.url}", flush=True)
        stats = replay_web(args.logs, options, web)
        print(f"sent: {stats.summary()}", flush=True)
        print("serving; press Ctrl-C to stop", flush=True)
        web.wait()
    return 0
