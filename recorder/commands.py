"""Sub-commands of the recorder package: record (live cameras), ingest (video files)."""

from __future__ import annotations

import argparse
import json
import textwrap
from pathlib import Path
from typing import Any

from ..errors import UsageError
from ..flags import HERTZ, JPEG_QUALITY, SECONDS, Float, Int, Numbers, output_file

#: Where a camera is mounted: height above the floor and downward pitch.
_HEIGHT_M = Float(0, 100)
_PITCH_DEG = Float(-90, 90)
#: Seconds on the first file's clock at which a video starts.
_OFFSETS = Numbers(Float(-(10**6), 10**6))


def _offsets(text: str) -> tuple[float, ...] | None:
    """`auto` (None: estimate them) or one offset in seconds per video."""
    return None if text.strip().lower() == "auto" else _OFFSETS(text)


RECORD_EXAMPLE = "legnav record --camera head=0 --camera chest=2 --camera waist=4 -o walk.mcap --fps 30 --size 640x480"
INGEST_EXAMPLE = "legnav ingest head.MP4 chest.MP4 waist.MP4 --names head,chest,waist -o walk.mcap --size 128x128"


def register(sub: Any) -> None:
    p = sub.add_parser(
        "record",
        help="record a human demonstration from live cameras (device, file or URL) into one log",
        description=textwrap.fill(
            "Capture several cameras at once, one thread each, every frame stamped at capture on one "
            "clock and written as it comes; /step marks an observation every --step-period. A status "
            "line shows fps, drops and file size per camera; a camera that stops delivering is "
            "reported and the others go on. Ctrl-C (or SIGTERM) ends the recording and finalises "
            "the log.",
            88,
        )
        + f"\n\nExample:\n  {RECORD_EXAMPLE}\n"
        "  legnav record --camera head=head.mp4 --camera chest=synth:1 -o try.mcap --duration 10",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--camera",
        action="append",
        default=[],
        metavar="NAME=SOURCE",
        required=True,
        help="a camera: device index (0), video file (played at its own rate), URL, or synth:SEED; repeat per camera",
    )
    p.add_argument("-o", "--output", required=True, metavar="LOG.mcap", type=output_file)
    p.add_argument("--fps", type=HERTZ, default=30.0, help="frame rate asked of devices (default 30)")
    p.add_argument("--size", default="640x480", help="WIDTHxHEIGHT frames are stored at, or 'source' (default 640x480)")
    p.add_argument(
        "--step-period", type=SECONDS, default=1.0, metavar="S", help="seconds between /step marks (default 1.0)"
    )
    p.add_argument(
        "--duration", type=SECONDS, default=None, metavar="S", help="stop after S seconds (default: until Ctrl-C)"
    )
    p.add_argument(
        "--mount",
        action="append",
        default=[],
        metavar="NAME=HEIGHT_M[:PITCH_DEG]",
        help="mounting of a camera for the rig metadata, e.g. head=1.65:10 (pitch: positive looks down)",
    )
    p.add_argument("--quality", type=JPEG_QUALITY, default=90, help="JPEG quality 1..100 (default 90)")
    p.add_argument(
        "--buffer-frames",
        type=Int(1, 64),
        default=4,
        metavar="N",
        help="frames a camera holds while the recorder is late (default 4; more rides out a busy machine)",
    )
    p.add_argument(
        "--view",
        default=None,
        metavar="spawn|FILE.rrd",
        help="live rerun view: spawn a viewer, or stream into an .rrd file",
    )
    p.add_argument(
        "--stall-timeout", type=SECONDS, default=2.0, metavar="S", help="report a camera silent this long (default 2)"
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite the output if it exists, and record video files that start with the same picture",
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no status line")
    p.set_defaults(func=_record)

    p = sub.add_parser(
        "ingest",
        help="video files (GoPro or any) into one time-aligned human-demonstration log",
        description=textwrap.fill(
            "Decode each video once, read its telemetry (a GoPro's gyro, accelerometer and GPS), "
            "estimate each file's time offset to the first by cross-correlating their gyros (the "
            "cameras ride on one body), else their pictures' motion, else the files' creation times, "
            "and write the frames every camera covers, resized, on /camera/<name>/image/compressed, "
            "the IMU on /camera/<name>/imu and GPS on /camera/<name>/gps/fix, with /step at the step "
            "period. Files that cannot be one session (one video twice, camera clocks too far apart, "
            "an offset nothing backs) are refused. --offsets overrides the estimate (seconds on the "
            "first file's clock at which each file starts).",
            88,
        )
        + f"\n\nExample:\n  {INGEST_EXAMPLE}\n"
        "  legnav ingest a.mp4 b.mp4 --names head,chest -o walk.mcap --offsets 0,1.25",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("videos", nargs="+", metavar="VIDEO")
    p.add_argument("--names", required=True, help="camera names, comma-separated, one per video")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="LOG.mcap",
        type=output_file,
        help="the log to write (never one of the videos)",
    )
    p.add_argument("--size", default="128x128", help="WIDTHxHEIGHT of the stored frames (default 128x128)")
    p.add_argument(
        "--fit", choices=("crop", "stretch"), default="crop", help="crop the centre to the aspect (default) or stretch"
    )
    p.add_argument(
        "--offsets", type=_offsets, default=None, metavar="auto|A,B,C", help="auto (default) or seconds per video"
    )
    p.add_argument(
        "--step-period", type=SECONDS, default=1.0, metavar="S", help="seconds between /step marks (default 1.0)"
    )
    p.add_argument(
        "--fps", type=HERTZ, default=None, help="keep at most this many frames per second and camera (default: all)"
    )
    p.add_argument(
        "--mount",
        action="append",
        default=[],
        metavar="NAME=HEIGHT_M[:PITCH_DEG]",
        help="camera mounting for the rig metadata",
    )
    p.add_argument(
        "--min-confidence",
        type=Float(0, 1),
        default=0.3,
        help="below this correlation the motion signal counts as weak (default 0.3)",
    )
    p.add_argument("--max-lag", type=SECONDS, default=None, metavar="S", help="search offsets within ±S seconds only")
    p.add_argument("--quality", type=JPEG_QUALITY, default=90, help="JPEG quality 1..100 (default 90)")
    p.add_argument(
        "--no-telemetry",
        action="store_true",
        help="ignore the files' telemetry (GoPro gyro, accelerometer, GPS): pictures only",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite the output if it exists, and ingest files the checks refuse as one session "
        "(one video twice, clocks too far apart, an offset nothing backs)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_ingest)


def parse_mounts(values: list[str]) -> dict[str, tuple[float, float]]:
    """`head=1.65:10` -> {"head": (1.65, 10.0)}."""
    out: dict[str, tuple[float, float]] = {}
    for text in values:
        name, sep, rest = text.partition("=")
        height, _, pitch = rest.partition(":")
        try:
            if not sep or not name:
                raise ValueError
            out[name.strip()] = (_HEIGHT_M(height), _PITCH_DEG(pitch or "0"))
        except (ValueError, argparse.ArgumentTypeError):
            raise UsageError(f"--mount {text!r}: expected NAME=HEIGHT_M[:PITCH_DEG], e.g. head=1.65:10") from None
    return out


def _record(args: argparse.Namespace) -> int:
    from .cameras import CameraConfig, parse_camera, parse_size
    from .record import RecordConfig, record

    size = None if args.size == "source" else parse_size(args.size)
    cams = tuple(
        CameraConfig(name, source, fps=args.fps, size=size, jpeg_quality=args.quality, buffer_frames=args.buffer_frames)
        for name, source in map(parse_camera, args.camera)
    )
    cfg = RecordConfig(
        output=Path(args.output),
        cameras=cams,
        step_period_s=args.step_period,
        duration_s=args.duration,
        mounts=parse_mounts(args.mount),
        view=args.view,
        stall_timeout_s=args.stall_timeout,
        overwrite=args.force,
        force=args.force,
        status=not args.quiet,
    )
    if cfg.output.exists() and not cfg.overwrite:
        raise UsageError(f"-o {cfg.output}: already exists (pass --force to overwrite)")
    summary = record(cfg)
    if args.json:
        print(json.dumps(summary.to_json()))
    else:
        state = "interrupted, log finalised" if summary.interrupted else "done"
        print(
            f"{summary.path}: {summary.duration_s:.1f} s, {summary.steps} steps, "
            f"{summary.size_bytes / 2**20:.1f} MiB ({state})"
        )
        for name, c in summary.cameras.items():
            ended = f", stopped: {c['ended']}" if c["ended"] else ""
            print(f"  {name}: {c['frames']} frames at {c['fps']:.1f} fps, {c['dropped']} dropped{ended}")
    return 0


def _telemetry_line(c: dict[str, Any]) -> str:
    t = c["telemetry"]
    if t is None:
        return f"pictures only: {c['telemetry_note']}"
    rot = c["rotation_to_first"]
    turned = f", {rot['angle_deg']:.1f} deg from the first" if rot and c["method"] != "reference" else ""
    return f"{t['model']}: gyro {t['gyro_rate_hz']:.0f} Hz, {t['gps_samples']} GPS fixes{turned}"


def _ingest(args: argparse.Namespace) -> int:
    from .align import AlignConfig
    from .cameras import parse_size
    from .ingest import IngestConfig, ingest

    names = tuple(n.strip() for n in args.names.split(",") if n.strip())
    cfg = IngestConfig(
        videos=tuple(Path(v) for v in args.videos),
        names=names,
        output=Path(args.output),
        size=parse_size(args.size),
        offsets_s=args.offsets,
        step_period_s=args.step_period,
        max_fps=args.fps,
        fit=args.fit,
        mounts=parse_mounts(args.mount),
        jpeg_quality=args.quality,
        overwrite=args.force,
        force=args.force,
        telemetry=not args.no_telemetry,
        align=AlignConfig(min_confidence=args.min_confidence, max_lag_s=args.max_lag),
        progress=not args.quiet,
    )
    result = ingest(cfg)
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(
            f"{result.path}: {result.steps} steps, {result.frames} frames, "
            f"{result.window_s[1] - result.window_s[0]:.1f} s shared; {result.speed:.1f} video-s/s"
        )
        for c in result.tracks:
            print(
                f"  {c['name']}: offset {c['offset_s']:+.3f} s ({c['method']}, confidence {c['confidence']:.2f}), "
                f"{c['fps']:g} fps {c['source_size']}, " + _telemetry_line(c)
            )
    return 0
