"""`legnav map build|info|show`: place maps from log folders (argument parsing only)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ...flags import command_group
from ...errors import UsageError
from ...flags import LOGS_HELP, SEED, Int, output_file
from ...sim.names import WORLD_NAMES as WORLDS


def register(sub: Any) -> None:
    _, group = command_group(sub, "map", "place maps built from logs, for the map policy")
    b = group.add_parser(
        "build",
        help="build a place map from human demonstrations (and robot walks for the IDM)",
        description=(
            "Places are the demonstrations' steps (identical human views merged); their poses are dead-reckoned "
            "through the steps' action labels with the robot's odometry, a wrong label outvoted by the other "
            "paths through the same places. With --walks the labels come from a pixel IDM trained on the robot's "
            "walks (refined where it agrees with --labels); without, from --labels. No pose in the logs is used."
            "\n\nexample:\n  legnav map build logs/navworld/human --walks logs/navworld/robot --labels flow "
            "--world navworld -o navworld.map.npz"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    b.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help="human demonstrations: " + LOGS_HELP)
    b.add_argument(
        "--walks", nargs="+", metavar="LOG_OR_DIR", help="robot walks (executed actions) to train the IDM on"
    )
    b.add_argument(
        "--labels",
        default="flow",
        help="comma-separated label sources read from the logs' sidecars, first found wins "
        "(gui, idm, flow; expert for the sim's own actions); default flow; 'none' for no labels",
    )
    b.add_argument("--world", choices=WORLDS, help="the robot's kinematics (default: the logs' world)")
    b.add_argument(
        "--idm-steps", type=Int(1, 1_000_000), default=1500, help="IDM training steps per round (default 1500)"
    )
    b.add_argument("--seed", type=SEED, default=0)
    b.add_argument("--force", action="store_true", help="overwrite an existing -o")
    b.add_argument("-o", "--output", required=True, type=output_file, help="the map file (.npz)")
    b.set_defaults(func=_build)

    i = group.add_parser(
        "info",
        help="what a map holds (JSON)",
        description="Places, transitions, cameras and how it was built.\n\n"
        "example:\n  legnav map info navworld.map.npz",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    i.add_argument("map", metavar="MAP")
    i.set_defaults(func=_info)

    s = group.add_parser(
        "show",
        help="draw a map in rerun (places on the top-down view, transitions)",
        description=(
            "Every place at its map-frame pose with an arrow for its heading, and its "
            "transitions; --save writes an .rrd instead of spawning the viewer."
            "\n\nexample:\n  legnav map show navworld.map.npz --save map.rrd"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    s.add_argument("map", metavar="MAP")
    s.add_argument("--save", type=output_file, help="write the recording to this .rrd")
    s.set_defaults(func=_show)


def _build(args: argparse.Namespace) -> int:
    from ..data.datasets import StepTable
    from ...log import expand_logs
    from ...log.reader import LogReader
    from .mapping.map_build import MAP_FRAME_SIZE, build_place_map, parse_label_sources
    from ..train.pair_net import PairLabelConfig

    if args.output.suffix != ".npz":
        raise UsageError(f"-o {args.output}: a map is written as .npz")
    if args.output.exists() and not args.force:
        raise UsageError(f"-o {args.output}: already exists (pass --force to overwrite)")
    labels = (
        () if args.labels.strip().lower() == "none" else parse_label_sources([x for x in args.labels.split(",") if x])
    )
    logs = expand_logs(args.logs)
    world = args.world
    if world is None:
        with LogReader(logs[0]) as r:
            world = (r.metadata.world if r.metadata else "") or ""
        if world not in WORLDS:
            raise UsageError(f"{logs[0]}: the log names no known world ({world!r}); give --world")
    table = StepTable.load(logs, size=MAP_FRAME_SIZE)
    walks = StepTable.load(args.walks, size=MAP_FRAME_SIZE) if args.walks else None
    if walks is not None and "robot" not in walks.cameras():
        raise UsageError(f"--walks {' '.join(args.walks)}: no robot-camera frames (robot walks are expected)")
    pmap = build_place_map(
        table, world=world, labels=labels, walks=walks, idm=PairLabelConfig(steps=args.idm_steps, seed=args.seed)
    )
    pmap.save(args.output)
    print(f"wrote {args.output}: " + json.dumps(pmap.info))
    return 0


def _info(args: argparse.Namespace) -> int:
    from .place_map import PlaceMap

    pmap = PlaceMap.load(args.map)
    print(
        json.dumps(
            {
                "world": pmap.world,
                "places": len(pmap),
                "cameras": pmap.cameras,
                "transitions": int(len(pmap.edges)),
                "features": pmap.feature_spec,
                "built": pmap.info,
            }
        )
    )
    return 0


def _show(args: argparse.Namespace) -> int:
    from .map_view import show_map
    from .place_map import PlaceMap

    show_map(PlaceMap.load(args.map), save=args.save)
    return 0
