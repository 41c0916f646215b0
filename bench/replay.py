"""Benchmark `legnav replay --save` against `rerun mcap convert` on the same logs.

Writes two sim-like logs (robot + 3 human cameras, 128x128 JPEG frames, /step,
/pose, /action, /episode every step, a labels sidecar), the long one ten times
the short one, then runs each command as its own process, interleaved, best of
`--repeats`:

* throughput ratio = rerun's time / ours on the long log (target >= 0.5: ours
  adds steps, the map, action lanes, labels and outcomes; rerun only decodes);
* memory ratio = our peak RSS on the long log / on the short one (target <= 1.5:
  replay streams, so memory must not grow with log length);
* for scale: the CPU ratio, a process that only reads the log through
  LogReader (no rerun at all), and the SDK floor: a process that imports rerun,
  reads the log with rerun's own MCAP reader and sends every chunk unchanged to
  a recording saved as .rrd (the least a replay through the rerun SDK's Python
  layer costs; legnav's replay runs on rerun's native bindings instead, see
  replay/_rerun/native.py, so it is a reference, not a bound), timed the same way;
* with `--before DIR` (a folder holding an older checkout as DIR/legnav, e.g. a
  `git worktree` linked there), that version's `legnav replay` on the long log,
  interleaved with the others: before/after on the same machine at the same load.

Prints one JSON line.  Example: python bench/replay.py --steps 300 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from legnav.log import LogWriter
from legnav.log import labels_path
from legnav.replay.rerun_sinks import rerun_cli
from legnav.schemas import Action, CameraSpec, LogKind, LogMetadata, Outcome, Role, Source, messages, topics

CAMERAS = ("robot", "head", "chest", "waist")
T0 = 1_700_000_000 * 10**9
S = 10**9
EPISODE_STEPS = 20


def frames(n: int, size: int = 128) -> list[bytes]:
    """`n` distinct JPEGs about the size of a rendered 128x128 sim view (~5-7 KB)."""
    rng = np.random.default_rng(0)
    out = []
    yy, xx = np.mgrid[0:size, 0:size]
    for i in range(n):
        base = (np.stack([xx * (1 + i % 3), yy * (2 + i % 5), (xx + yy) * (1 + i % 7)], -1) % 256).astype(np.uint8)
        noisy = np.clip(base.astype(int) + rng.integers(-12, 12, base.shape), 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", noisy, [cv2.IMWRITE_JPEG_QUALITY, 85])
        out.append(buf.tobytes())
    return out


def write_log(path: Path, steps: int, jpegs: list[bytes]) -> Path:
    rig = (CameraSpec("robot", Role.ROBOT, 0.9, 10.0, 128, 128),) + tuple(
        CameraSpec(c, Role.HUMAN, 1.0 + 0.2 * i, 5.0 * i, 128, 128) for i, c in enumerate(CAMERAS[1:])
    )
    with LogWriter(path, LogMetadata(kind=LogKind.SIM, rig=rig, world="bench", seed=0), overwrite=True) as log:
        for k in range(steps):
            t = T0 + k * S
            e, i = divmod(k, EPISODE_STEPS)
            if i == 0:
                log.write(
                    topics.EPISODE,
                    messages.episode(t, e, start=(0, 0, 0), goal=(4, 0, 0), optimal_distance=EPISODE_STEPS),
                    log_time_ns=t,
                )
            log.write(topics.STEP, messages.step(t, k), log_time_ns=t)
            for j, cam in enumerate(CAMERAS):
                log.write_image(cam, t, jpegs[(k * 4 + j) % len(jpegs)])
            log.write(topics.POSE, messages.pose_stamped(t, 0.2 * i, 0.0, 0.0), log_time_ns=t)
            log.write(topics.ACTION, messages.nav_action(t, k, Action(k % 5), Source.EXPERT), log_time_ns=t)
            if i == EPISODE_STEPS - 1:
                log.write(
                    topics.EPISODE,
                    messages.episode(
                        t + S // 2,
                        e,
                        start=(0, 0, 0),
                        goal=(4, 0, 0),
                        steps_taken=EPISODE_STEPS,
                        outcome=Outcome.SUCCESS,
                    ),
                    log_time_ns=t + S // 2,
                )
    with LogWriter(labels_path(path), LogMetadata(kind=LogKind.LABELS), overwrite=True) as lab:
        for k in range(steps):
            lab.write(
                topics.ACTION,
                messages.nav_action(T0 + k, k, Action((k * 7) % 5), Source.IDM, confidence=0.7),
                log_time_ns=T0 + k,
            )
    return path


def run(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, int]:
    """(wall seconds, CPU seconds (user + system), peak RSS in KiB) of one child process."""
    t = time.perf_counter()
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        code = os.waitstatus_to_exitcode(status)
        proc.returncode = code
        if code != 0:
            err.seek(0)
            raise SystemExit(f"{' '.join(cmd)} failed ({code}): {err.read().decode()[-800:]}")
    return wall, usage.ru_utime + usage.ru_stime, int(usage.ru_maxrss)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=300, help="steps of the short log (the long one has 10x)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", type=Path, help="folder with an older checkout as <folder>/legnav, run side by side")
    args = ap.parse_args()
    if args.before is not None and not (args.before / "legnav" / "cli.py").exists():
        raise SystemExit(f"--before {args.before}: no legnav checkout at {args.before / 'legnav'}")
    with tempfile.TemporaryDirectory(prefix="legnav-bench-replay-") as tmp:
        d = Path(tmp)
        jpegs = frames(64)
        short = write_log(d / "short.mcap", args.steps, jpegs)
        long = write_log(d / "long.mcap", 10 * args.steps, jpegs)
        ours = lambda log: [  # noqa: E731
            sys.executable,
            "-m",
            "legnav",
            "replay",
            str(log),
            "--save",
            str(d / "ours.rrd"),
            "--no-progress",
        ]
        theirs = lambda log: [rerun_cli(), "mcap", "convert", str(log), "-o", str(d / "rerun.rrd")]  # noqa: E731
        # the floor: a process that only reads every message through LogReader (no rerun at all)
        read_only = lambda log: [  # noqa: E731
            sys.executable,
            "-c",
            "try:\n    from legnav.log import LogReader\n"
            "except ImportError:  # a checkout from before the log core moved\n"
            "    from legnav.replay import LogReader\n"
            f"with LogReader({str(log)!r}) as r:\n    sum(1 for _ in r.messages())",
        ]
        # the SDK floor: rerun's reader straight into a saved recording, nothing else
        sdk_floor = lambda log: [sys.executable, "-c", _SDK_FLOOR, str(log), str(d / "floor.rrd")]  # noqa: E731
        best: dict[str, float] = {}
        cpu: dict[str, float] = {}
        rss: dict[str, int] = {}
        plain = dict(os.environ)
        runs = [
            ("ours_long", ours(long), plain),
            ("rerun_long", theirs(long), plain),
            ("read_long", read_only(long), plain),
            ("floor_long", sdk_floor(long), plain),
            ("ours_short", ours(short), plain),
            ("rerun_short", theirs(short), plain),
        ]
        if args.before is not None:
            runs.insert(2, ("before_long", ours(long), {**plain, "PYTHONPATH": str(args.before.resolve())}))
        for _ in range(args.repeats):
            for name, cmd, env in runs:
                wall, cpu_s, peak = run(cmd, env)
                best[name] = min(best.get(name, float("inf")), wall)
                cpu[name] = min(cpu.get(name, float("inf")), cpu_s)
                rss[name] = max(rss.get(name, 0), peak)
        long_messages = sum(1 for _ in _messages(long))
        load = os.getloadavg()[0]
        result = {
            "short_steps": args.steps,
            "long_steps": 10 * args.steps,
            "long_messages": long_messages,
            "long_mib": round(long.stat().st_size / 2**20, 1),
            "ours_long_s": round(best["ours_long"], 2),
            "rerun_long_s": round(best["rerun_long"], 2),
            "ours_long_msg_per_s": round(long_messages / best["ours_long"]),
            "rerun_long_msg_per_s": round(long_messages / best["rerun_long"]),
            "throughput_ratio": round(best["rerun_long"] / best["ours_long"], 3),
            "ours_long_cpu_s": round(cpu["ours_long"], 2),
            "rerun_long_cpu_s": round(cpu["rerun_long"], 2),
            "cpu_ratio": round(cpu["rerun_long"] / cpu["ours_long"], 3),
            "read_only_long_s": round(best["read_long"], 2),
            "read_only_ratio": round(best["rerun_long"] / best["read_long"], 3),
            "sdk_floor_long_s": round(best["floor_long"], 2),
            "sdk_floor_ratio": round(best["rerun_long"] / best["floor_long"], 3),
            "ours_short_s": round(best["ours_short"], 2),
            "rerun_short_s": round(best["rerun_short"], 2),
            "ours_peak_rss_short_mib": round(rss["ours_short"] / 1024, 1),
            "ours_peak_rss_long_mib": round(rss["ours_long"] / 1024, 1),
            "memory_ratio_long_over_short": round(rss["ours_long"] / rss["ours_short"], 3),
            "rerun_peak_rss_short_mib": round(rss["rerun_short"] / 1024, 1),
            "rerun_peak_rss_long_mib": round(rss["rerun_long"] / 1024, 1),
            **(
                {
                    "before_long_s": round(best["before_long"], 2),
                    "before_throughput_ratio": round(best["rerun_long"] / best["before_long"], 3),
                    "before_long_cpu_s": round(cpu["before_long"], 2),
                    "before_peak_rss_long_mib": round(rss["before_long"] / 1024, 1),
                }
                if args.before is not None
                else {}
            ),
            "rerun_sdk": _rerun_version(),
            "repeats": args.repeats,
            "load_avg_1min": round(load, 1),
            "cpus": os.cpu_count(),
        }
        print(json.dumps(result))


_SDK_FLOOR = """
import sys
import rerun as rr
from rerun.chunk import McapReader
rec = rr.RecordingStream("legnav-floor")
rec.set_log_time_enabled(False)
rec.save(sys.argv[2])
rec.send_chunks(McapReader(sys.argv[1], decoders=["ros2_reflection", "ros2msg"]).stream())
rec.flush()
"""


def _rerun_version() -> str:
    from importlib.metadata import version

    return version("rerun-sdk")


def _messages(log: Path):
    from legnav.log import LogReader

    with LogReader(log) as r:
        yield from r.messages()


if __name__ == "__main__":
    main()
