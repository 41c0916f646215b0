"""Dataset exports: `legnav convert --to gnm` and `--to lerobot` on sim demos, frames/s
and peak RSS for a small and a large set of episodes (the exporters stream, so memory
must not grow with the episode count).

    python bench/datasets.py [--logs logs/navworld/human] [--episodes 100 500]

`--logs`: a folder of sim demos (one episode per log); without it, 500 demos of
NavWorld at 64 px are collected first (`legnav.sim.collect.collect_demos`). Each
(format, count) runs in its own process, on the first `count` logs, so its peak RSS
(`ru_maxrss`) is its own. Prints a table and one JSON line per run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _one(fmt: str, logs: Path, out: Path) -> dict:
    """Runs in the child: one export, timed."""
    from legnav.convert.gnm import GnmExportOptions, logs_to_gnm
    from legnav.convert.lerobot_export import LeRobotExportOptions, logs_to_lerobot

    t = time.perf_counter()
    if fmt == "gnm":
        r = logs_to_gnm([logs], out, GnmExportOptions(progress=False))
        frames, episodes, images = r.frames, r.trajectories, r.frames  # a GNM frame is one camera's image
    else:
        r2 = logs_to_lerobot([logs], out, LeRobotExportOptions(progress=False))
        frames, episodes, images = r2.frames, r2.episodes, r2.frames * len(r2.cameras)  # a row holds every camera
    wall = time.perf_counter() - t
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    return {
        "format": fmt,
        "logs": len(list(logs.glob("*[0-9].mcap"))),
        "episodes_written": episodes,
        "frames": frames,
        "images": images,
        "wall_s": round(wall, 2),
        "frames_per_s": round(frames / wall, 1),
        "images_per_s": round(images / wall, 1),
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "output_mib": round(size / 2**20, 1),
    }


def _subset(src: Path, n: int, into: Path) -> Path:
    """The first `n` logs of `src` (and their label sidecars), linked into a folder."""
    into.mkdir()
    logs = sorted(p for p in src.glob("*.mcap") if not p.name.endswith(".labels.mcap"))
    if len(logs) < n:
        raise SystemExit(f"{src} holds {len(logs)} logs, fewer than {n}")
    for p in logs[:n]:
        (into / p.name).symlink_to(p.resolve())
        side = p.with_name(p.stem + ".labels.mcap")
        if side.exists():
            (into / side.name).symlink_to(side.resolve())
    return into


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", type=Path, help="folder of sim demos (default: collect 500 NavWorld demos at 64 px)")
    ap.add_argument("--episodes", type=int, nargs="+", default=[100, 500])
    ap.add_argument("--formats", nargs="+", default=["gnm", "lerobot"], choices=["gnm", "lerobot"])
    ap.add_argument("--one", nargs=3, metavar=("FORMAT", "LOGS", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(_one(args.one[0], Path(args.one[1]), Path(args.one[2]))))
        return
    with tempfile.TemporaryDirectory(prefix="bench-datasets-") as tmp:
        root = Path(tmp)
        src = args.logs
        if src is None:
            from legnav.sim import make_world
            from legnav.sim.collect import collect_demos

            src = root / "demos"
            collect_demos(make_world("navworld", image_size=64), src, n=max(args.episodes), rig="human", progress=True)
        rows = []
        for n in args.episodes:
            subset = _subset(src, n, root / f"logs{n}")
            for fmt in args.formats:
                out = root / f"{fmt}{n}"
                proc = subprocess.run(
                    [sys.executable, __file__, "--one", fmt, str(subset), str(out)],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                row = json.loads(proc.stdout.strip().splitlines()[-1])
                row["load_avg_1min"] = round(os.getloadavg()[0], 2)
                rows.append(row)
                print(json.dumps(row), flush=True)
                subprocess.run(["rm", "-rf", str(out)], check=True)
        print(
            f"\n{'format':8} {'logs':>5} {'frames':>7} {'frames/s':>9} {'images/s':>9} {'peak RSS MiB':>13} "
            f"{'output MiB':>11}"
        )
        for r in rows:
            print(
                f"{r['format']:8} {r['logs']:>5} {r['frames']:>7} {r['frames_per_s']:>9} {r['images_per_s']:>9} "
                f"{r['peak_rss_mib']:>13} {r['output_mib']:>11}"
            )


if __name__ == "__main__":
    main()
