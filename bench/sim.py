"""Demonstration collection speed with a cold and a warm render cache.

Target: 500 NavWorld demonstrations of 20 steps, three human cameras
at 128 x 128, in <= 5 minutes on the 2-core machine. Runs, side by side in one
process, each writing real MCAP logs into a temporary folder:

  cold         empty render cache (memory and disk): every new view is rendered
  cold_workers the same with --workers processes (default 2), each its own world, one shared disk cache
  warm_disk    a new World on the now-filled disk cache (a second `legnav sim demos` run)
  warm_memory  the same World again: every view from memory
  new_seed     the warm World with another --seed: new episodes, views mostly cached

Prints one JSON line: episodes/s and frames/s of each, their ratios to cold,
and the bare render cost per frame.

    python bench/sim.py                      # the target: 500 x 20 steps, 128 px
    python bench/sim.py -n 50 --image-size 64
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from legnav.sim import make_world
from legnav.sim.collect import collect_demos

TARGET_S = 300.0


def _run(world, out: Path, n: int, steps: int, seed: int, workers: int = 1) -> dict:
    before = world.cache.stats() if workers == 1 else {"renders": 0, "disk_hits": 0, "memory_hits": 0}
    r = collect_demos(world, out, n=n, steps=steps, seed=seed, workers=workers, progress=False)
    after = r.cache
    return {
        "seconds": round(r.seconds, 2),
        "episodes_per_s": round(r.episodes / r.seconds, 2),
        "frames_per_s": round(r.frames / r.seconds, 1),
        "frames": r.frames,
        "renders": after["renders"] - before["renders"],
        "disk_hits": after["disk_hits"] - before["disk_hits"],
        "memory_hits": after["memory_hits"] - before["memory_hits"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", default="navworld")
    ap.add_argument("-n", type=int, default=500)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--image-size", type=int, default=128)
    ap.add_argument("--workers", type=int, default=2, help="processes of the cold_workers run (default 2)")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="legnav-bench-sim-") as tmp:
        root = Path(tmp)
        cache = root / "cache"
        cold_world = make_world(args.world, image_size=args.image_size, cache_dir=cache)
        s0 = cold_world.states()[::97][:40]
        t = time.perf_counter()
        for s in s0:
            cold_world.render_raw(s, "head")
        render_ms = (time.perf_counter() - t) / len(s0) * 1e3
        cold = _run(cold_world, root / "cold", args.n, args.steps, 0)
        cold_world.close()
        par_world = make_world(args.world, image_size=args.image_size, cache_dir=root / "cache_workers")
        cold_workers = _run(par_world, root / "cold_workers", args.n, args.steps, 0, workers=args.workers)
        par_world.close()

        t = time.perf_counter()
        warm_world = make_world(args.world, image_size=args.image_size, cache_dir=cache)
        build_s = time.perf_counter() - t
        warm_disk = _run(warm_world, root / "warm_disk", args.n, args.steps, 0)
        warm_memory = _run(warm_world, root / "warm_memory", args.n, args.steps, 0)
        new_seed = _run(warm_world, root / "new_seed", args.n, args.steps, 1)
        size_mb = sum(p.stat().st_size for p in (root / "cold").glob("*.mcap")) / 2**20
        warm_world.close()

    out = {
        "bench": "sim_demos",
        "world": args.world,
        "episodes": args.n,
        "steps": args.steps,
        "cameras": 3,
        "image_size": args.image_size,
        "states": len(warm_world.lattice),
        "render_ms_per_frame": round(render_ms, 2),
        "world_build_s": round(build_s, 2),
        "cold": cold,
        "cold_workers": {"workers": args.workers, **cold_workers},
        "warm_disk": warm_disk,
        "warm_memory": warm_memory,
        "new_seed": new_seed,
        "cold_workers_vs_cold": round(cold["seconds"] / cold_workers["seconds"], 2),
        "warm_disk_vs_cold": round(cold["seconds"] / warm_disk["seconds"], 2),
        "warm_memory_vs_cold": round(cold["seconds"] / warm_memory["seconds"], 2),
        "new_seed_vs_cold": round(cold["seconds"] / new_seed["seconds"], 2),
        "log_mib": round(size_mb, 1),
        "target_s": TARGET_S,
        "cold_meets_target": cold["seconds"] <= TARGET_S * args.n / 500,
        "cold_workers_meets_target": cold_workers["seconds"] <= TARGET_S * args.n / 500,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
