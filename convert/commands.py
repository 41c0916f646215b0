"""Sub-commands of the convert package: convert."""

from __future__ import annotations

import argparse
from typing import Any

from ..flags import HERTZ, JPEG_QUALITY, Float, Int, name_list, output_path

_FRACTION_01 = Float(0, 1)
_STEP_M = Float(0, 100, lo_open=True)
_TURN_DEG = Float(0, 180, lo_open=True)
_FPS = Int(1, 1000)


def register(sub: Any) -> None:
    p = sub.add_parser(
        "convert",
        help="ROS 1/2 bags to legnav logs (-o x.mcap), logs to ROS 2 bags (-o DIR), GNM and LeRobot v3.0 datasets "
        "both ways (--to/--from gnm|lerobot)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "A ROS 1 .bag or ROS 2 bag folder (sqlite3 or mcap) becomes a legnav log when -o ends\n"
            "in .mcap: image topics become cameras (JPEG bytes unchanged), PoseStamped or Odometry\n"
            "becomes /pose, detected by type unless --map decides. A legnav log with -o DIR becomes\n"
            "a ROS 2 bag that rosbags and ROS 2 tools read.\n"
            "--to gnm: logs (files or folders) become a GNM / ViNT dataset folder, one trajectory\n"
            "per episode and camera; --from gnm: a GNM dataset folder becomes one log per trajectory\n"
            "(--map PATTERN=camera:NAME[:ROLE] names the camera of the trajectories PATTERN globs).\n"
            "--to lerobot: logs become a LeRobotDataset v3.0 (one episode per log episode, every camera\n"
            "as MP4 video observation.images.<camera>, or --images: JPEG bytes in the parquet;\n"
            "observation.state = /pose x, y, yaw; action = float32 (vx m/s, wz rad/s), the velocity of\n"
            "the step's move held for 1 s (from --labels; STAY and no move: 0, 0); action.discrete =\n"
            "the move's Action integer; --cameras for the policies that take one image);\n"
            "--from lerobot: a v3.0 dataset becomes one log per episode (--map KEY=camera:NAME[:ROLE],\n"
            "KEY=skip or KEY=pose, KEY a glob on feature keys). Lossy: video frames are decoded and\n"
            "re-encoded (MPEG-4 on export, JPEG on import); poses are float32.\n\n"
            "Example: legnav convert run.bag -o run.mcap --map /usb_cam/image_raw/compressed=camera:front\n"
            "         legnav convert run.mcap -o run_bag\n"
            "         legnav convert logs/navworld/human -o gnm/navworld --to gnm\n"
            "         legnav convert gnm/recon -o logs/recon --from gnm --rate 5 --map '*=camera:front'\n"
            "         legnav convert logs/navworld/human -o lerobot/navworld --to lerobot --labels idm\n"
            "         legnav convert lerobot/navworld -o logs/from_lerobot --from lerobot"
        ),
    )
    p.add_argument(
        "input",
        nargs="+",
        metavar="IN",
        help="a ROS 1 .bag, a ROS 2 bag folder, or a legnav .mcap log; with --to gnm|lerobot logs or "
        "folders of logs (several); with --from gnm|lerobot a dataset folder",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        type=output_path,
        help="OUT.mcap (from a bag), a bag folder (from a log), a dataset folder (--to) or a folder of logs (--from)",
    )
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument(
        "--to", dest="to_format", choices=["gnm", "lerobot"], help="write the logs as a dataset of this format"
    )
    fmt.add_argument(
        "--from", dest="from_format", choices=["gnm", "lerobot"], help="read IN as a dataset of this format"
    )
    p.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="TOPIC=TARGET",
        help="TOPIC=camera:NAME[:human|robot], TOPIC=pose or TOPIC=skip (repeatable); with --from gnm "
        "TOPIC is a glob on trajectory names (default camera: what the export recorded, else 'camera'); "
        "with --from lerobot a glob on feature keys (default camera: the key after observation.images.), "
        "KEY=pose takes the poses from that [3] feature",
    )
    p.add_argument(
        "--test-fraction",
        type=_FRACTION_01,
        default=0.2,
        metavar="F",
        help="--to gnm: share of episodes in test/traj_names.txt, by a hash of the name (default 0.2)",
    )
    p.add_argument(
        "--step-m",
        type=_STEP_M,
        metavar="M",
        help="--to gnm: metres per forward step for dead reckoning (default: the log's step_m, else 0.2); "
        "--to lerobot: for action's vx (default: the log's step_m, its robot's, its world's; else refused); "
        "--from lerobot: to round a velocity action to moves (default: the dataset's, else 0.2)",
    )
    p.add_argument(
        "--turn-deg",
        type=_TURN_DEG,
        metavar="DEG",
        help="--to gnm: degrees per left/right turn for dead reckoning (default: the log's turn_deg, else 30); "
        "--to lerobot: for action's wz (default: the log's turn_deg, its robot's, its world's; else refused); "
        "--from lerobot: to round a velocity action to moves (default: the dataset's, else 30)",
    )
    p.add_argument(
        "--rate",
        type=HERTZ,
        metavar="HZ",
        help="--from gnm: frame rate of the dataset (default: its data_config.yaml frame_rate_hz)",
    )
    p.add_argument(
        "--labels",
        metavar="SOURCE[,SOURCE]",
        help="--to lerobot: sources of the action column, the first present wins (expert, teleop, policy, "
        "gui, idm, flow; default auto: the log's own action, then GUI over IDM over FLOW); --from "
        "lerobot: the source of a foreign dataset's actions, moves or velocity commands rounded to moves "
        "(default teleop)",
    )
    p.add_argument(
        "--fps",
        type=_FPS,
        metavar="N",
        help="--to lerobot: frames per second of the dataset (default: the first log's step rate, rounded)",
    )
    p.add_argument(
        "--images",
        action="store_true",
        help="--to lerobot: frames as image features holding the logged JPEG bytes unchanged (lossless, "
        "larger) instead of MP4 video",
    )
    p.add_argument(
        "--cameras",
        type=name_list,
        metavar="NAME[,NAME]",
        help="--to lerobot: export only these cameras, in this order (default: every camera; VQ-BeT takes one)",
    )
    p.add_argument("--no-auto", action="store_true", help="convert only the --map topics (and legnav's own)")
    p.add_argument(
        "--kind",
        choices=["robot", "human", "sim", "eval"],
        help="kind of the log written from a bag (default: what a legnav-written bag recorded, else robot)",
    )
    p.add_argument(
        "--jpeg-quality", type=JPEG_QUALITY, default=90, help="JPEG quality 1..100 for raw Image topics (default 90)"
    )
    p.add_argument("--storage", default="mcap", choices=["mcap", "sqlite3"], help="storage of a bag written from a log")
    p.add_argument("--force", action="store_true", help="overwrite the output if it exists")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_convert)


def _convert(args: argparse.Namespace) -> int:
    from .bags import ConvertOptions, convert, parse_map

    if args.to_format or args.from_format:
        return _convert_dataset(args)
    if len(args.input) > 1:
        from ..errors import UsageError

        raise UsageError("convert takes one bag or log (several logs only with --to gnm or --to lerobot)")
    args.input = args.input[0]
    options = ConvertOptions(
        maps=tuple(parse_map(m) for m in args.map),
        auto=not args.no_auto,
        kind=args.kind,
        jpeg_quality=args.jpeg_quality,
        storage=args.storage,
        overwrite=args.force,
        progress=not args.no_progress,
    )
    print(convert(args.input, args.output, options).summary())
    return 0


def _convert_dataset(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from .bags import parse_map
    from .gnm import GnmExportOptions, GnmImportOptions, gnm_to_logs, logs_to_gnm

    if "lerobot" in (args.to_format, args.from_format):
        return _convert_lerobot(args)
    if args.labels or args.fps or args.images or args.cameras:
        raise UsageError("--labels, --fps, --images and --cameras are for --to/--from lerobot")
    if args.to_format:
        if args.map or args.rate is not None or args.kind:
            raise UsageError("--map, --rate and --kind are for --from; --to gnm takes logs as they are")
        options = GnmExportOptions(
            test_fraction=args.test_fraction,
            step_m=args.step_m,
            turn_deg=args.turn_deg,
            overwrite=args.force,
            progress=not args.no_progress,
        )
        print(logs_to_gnm(args.input, args.output, options).summary())
        return 0
    if len(args.input) > 1:
        raise UsageError("--from gnm takes one dataset folder")
    imports = GnmImportOptions(
        maps=tuple(parse_map(m) for m in args.map),
        rate_hz=args.rate,
        kind=args.kind,
        overwrite=args.force,
        progress=not args.no_progress,
    )
    print(gnm_to_logs(args.input[0], args.output, imports).summary())
    return 0


def _convert_lerobot(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from .bags import parse_map
    from .lerobot_export import LeRobotExportOptions, logs_to_lerobot
    from .lerobot_format import parse_sources
    from .lerobot_import import LeRobotImportOptions, lerobot_to_logs

    gnm_only = [
        f
        for f, v in (
            ("--test-fraction", args.test_fraction != 0.2),
            ("--rate", args.rate),
        )
        if v
    ]
    if gnm_only:
        raise UsageError(f"{', '.join(gnm_only)}: for --to/--from gnm, not lerobot")
    labels = parse_sources(args.labels)
    if args.to_format:
        if args.map or args.kind:
            raise UsageError("--map and --kind are for --from; --to lerobot takes logs as they are")
        options = LeRobotExportOptions(
            labels=labels,
            fps=args.fps,
            images=args.images,
            cameras=tuple(args.cameras or ()),
            step_m=args.step_m,
            turn_deg=args.turn_deg,
            overwrite=args.force,
            progress=not args.no_progress,
        )
        print(logs_to_lerobot(args.input, args.output, options).summary())
        return 0
    if len(args.input) > 1:
        raise UsageError("--from lerobot takes one dataset folder")
    if args.fps or args.images or args.cameras:
        raise UsageError("--fps, --images and --cameras are for --to lerobot (an import keeps the dataset's fps)")
    imports = LeRobotImportOptions(
        maps=tuple(parse_map(m) for m in args.map),
        labels=labels[:1],
        step_m=args.step_m,
        turn_deg=args.turn_deg,
        kind=args.kind,
        overwrite=args.force,
        progress=not args.no_progress,
    )
    print(lerobot_to_logs(args.input[0], args.output, imports).summary())
    return 0
