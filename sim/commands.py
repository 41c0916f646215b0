"""Sub-commands of the sim package: `legnav sim demos|walks|snapshot|info`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..flags import command_group
from ..flags import SEED, Int, output_file, output_folder
from .env import SUCCESS_RADII_M, success_definition
from .realism import PROFILES, REALISM_HELP, realism_flag

#: Episode numbers fit the six digits of ep_NNNNNN.mcap.
_EPISODE = Int(0, 999_999)
#: Actions in one episode: an episode's clock spans an hour of 1 s steps.
_EPISODE_STEPS = Int(1, 3599)

_FMT = argparse.RawDescriptionHelpFormatter


def _world_args(p: argparse.ArgumentParser, default_size: int = 128) -> None:
    g = p.add_argument_group("world")
    g.add_argument(
        "--world",
        default="navworld",
        help="navworld (4x4 m, 30 deg turns) or officeworld (10x7.6 m, 90 deg turns); default navworld",
    )
    g.add_argument(
        "--world-seed",
        type=SEED,
        default=0,
        metavar="N",
        help="layout and textures; 0 (default) is the canonical world",
    )
    g.add_argument(
        "--image-size",
        type=Int(16, 1024),
        default=default_size,
        metavar="PX",
        help=f"square image size (default {default_size}; 64 is the fast one)",
    )
    g.add_argument(
        "--renderer",
        default="tiny",
        choices=["tiny", "egl"],
        help="tiny: PyBullet's CPU TinyRenderer, deterministic (default); egl: hardware GL "
        "where an EGL driver exists (different pixels, cached separately)",
    )
    g.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="render cache folder (default $LEGNAV_CACHE_DIR or ~/.cache/legnav)",
    )
    g.add_argument(
        "--no-disk-cache", action="store_true", help="keep rendered views in memory only (each run renders them again)"
    )
    g.add_argument(
        "--realism", type=realism_flag, default=PROFILES["exact"], metavar="SPEC", help=REALISM_HELP + "; default exact"
    )


def _collect_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("-n", "--episodes", type=Int(1, 1_000_000), required=True, metavar="N", help="number of episodes")
    p.add_argument("--seed", type=SEED, default=0, help="sampling seed: episode k draws from (seed, k); default 0")
    p.add_argument(
        "-o",
        "--output",
        type=output_folder,
        required=True,
        metavar="DIR",
        help="folder for ep_NNNNNN.mcap, one log per episode",
    )
    p.add_argument(
        "--first-episode",
        type=_EPISODE,
        default=0,
        metavar="K",
        help="number the episodes K, K+1, ... (extend a set, or split one over processes)",
    )
    p.add_argument("--force", action="store_true", help="overwrite episodes that already exist")
    p.add_argument(
        "--workers",
        type=Int(1, 256),
        default=1,
        metavar="W",
        help="collector processes (default 1); episodes and their bytes are the same for any W",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line")


def register(sub: Any) -> None:
    _, group = command_group(sub, "sim", "simulated worlds: expert demos, random walks, snapshots")

    p = group.add_parser(
        "demos",
        formatter_class=_FMT,
        help="record expert (Dijkstra) demonstrations, one log per episode",
        description="Expert demonstrations: start and goal sampled so the shortest path is exactly --steps "
        "long, the planner's actions\nrecorded with every camera of the rig at every step (/step, frames, "
        "/pose, /action EXPERT, /episode).\n\nExample:\n"
        "  legnav sim demos --world navworld -n 500 --steps 20 --seed 0 -o logs/navworld/human\n"
        "  legnav sim demos --world navworld -n 500 --steps 20 --seed 0 --rig robot -o logs/navworld/robot_demos",
    )
    _collect_args(p)
    p.add_argument("--steps", type=_EPISODE_STEPS, default=20, help="optimal path length of every demo (default 20)")
    p.add_argument(
        "--rig",
        default="human",
        choices=["human", "robot", "all"],
        help="human: head, chest, waist (default); robot: the robot camera (same-perspective "
        "upper bound); all: the four",
    )
    _world_args(p)
    p.set_defaults(func=_demos)

    p = group.add_parser(
        "walks",
        formatter_class=_FMT,
        help="record robot random walks (for the inverse dynamics model)",
        description="Random walks from random states, uniform over the five actions, until a move is blocked "
        "or --max-steps\nactions; the blocked move is recorded (blocked=True). Robot camera by default.\n\n"
        "Example:\n  legnav sim walks --world navworld -n 200 --max-steps 30 --seed 0 -o logs/navworld/robot",
    )
    _collect_args(p)
    p.add_argument("--max-steps", type=_EPISODE_STEPS, default=30, help="longest walk in actions (default 30)")
    p.add_argument(
        "--rig", default="robot", choices=["human", "robot", "all"], help="cameras to record (default robot)"
    )
    _world_args(p)
    p.set_defaults(func=_walks)

    p = group.add_parser(
        "snapshot",
        formatter_class=_FMT,
        help="a picture of a world: every camera at a few states + a map",
        description="One image: rows of robot/head/chest/waist views and a third-person view of the Laikago "
        "at a few states,\nand a top-down map marking them.\n\nExample:\n"
        "  legnav sim snapshot --world officeworld -o rig.png",
    )
    p.add_argument("-o", "--output", type=output_file, required=True, metavar="PNG")
    p.add_argument("--states", type=Int(1, 8), default=3, help="sample states, one row each (default 3)")
    p.add_argument("--seed", type=SEED, default=0, help="which states are sampled (default 0)")
    p.add_argument(
        "--tile", type=Int(32, 512), default=176, metavar="PX", help="tile size in the picture (default 176)"
    )
    _world_args(p)
    p.set_defaults(func=_snapshot)

    p = group.add_parser(
        "info",
        formatter_class=_FMT,
        help="a world's lattice, rig and render cache, as JSON",
        description="Print one JSON object: states, headings, cell size, longest shortest path from a few "
        "starts, the rig,\nthe render-cache file.\n\nExample:\n  legnav sim info --world officeworld",
    )
    _world_args(p)
    p.set_defaults(func=_info)


def _make_world(args: argparse.Namespace) -> Any:
    from .world import make_world

    return make_world(
        args.world,
        seed=args.world_seed,
        image_size=args.image_size,
        renderer=args.renderer,
        disk_cache=not args.no_disk_cache,
        cache_dir=args.cache_dir,
    )


def _summary(kind: str, args: argparse.Namespace, result: Any) -> int:
    info = {
        "collector": kind,
        "world": args.world,
        "world_seed": args.world_seed,
        "output": str(args.output),
        "episodes": result.episodes,
        "steps": result.steps,
        "frames": result.frames,
        "seconds": round(result.seconds, 3),
        "episodes_per_s": round(result.episodes / max(result.seconds, 1e-9), 3),
        "frames_per_s": round(result.frames / max(result.seconds, 1e-9), 1),
        "cache": result.cache,
        "workers": result.workers,
        "realism": args.realism.spec(),
    }
    if kind == "walks":
        info["ended_by_collision"] = result.blocked_endings
    if args.json:
        print(json.dumps(info))
    else:
        print(
            f"wrote {result.episodes} {kind} ({result.steps} steps, {result.frames} frames) to {args.output} "
            f"in {result.seconds:.1f} s; renders {result.cache.get('renders', 0)}, "
            f"cache hits {result.cache.get('memory_hits', 0) + result.cache.get('disk_hits', 0)}"
        )
    return 0


def _collect_options(args: argparse.Namespace) -> dict[str, Any]:
    """The flags `sim demos` and `sim walks` share, as the collectors' keyword arguments."""
    return dict(
        n=args.episodes,
        seed=args.seed,
        rig=args.rig,
        first_episode=args.first_episode,
        force=args.force,
        workers=args.workers,
        progress=not args.quiet,
        realism=args.realism,
    )


def _demos(args: argparse.Namespace) -> int:
    from .collect import collect_demos

    with _make_world(args) as world:
        result = collect_demos(world, args.output, steps=args.steps, **_collect_options(args))
        return _summary("demos", args, result)


def _walks(args: argparse.Namespace) -> int:
    from .collect import collect_walks

    with _make_world(args) as world:
        result = collect_walks(world, args.output, max_steps=args.max_steps, **_collect_options(args))
        return _summary("walks", args, result)


def _snapshot(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from .snapshot import save_snapshot

    if args.output.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise UsageError(f"-o {args.output}: use a .png or .jpg file name")
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with _make_world(args) as world:
        try:
            w, h = save_snapshot(world, str(args.output), count=args.states, tile=args.tile, seed=args.seed)
        except OSError as e:
            raise UsageError(f"-o {args.output}: {e}") from None
    print(f"wrote {args.output} ({w}x{h})")
    return 0


def _info(args: argparse.Namespace) -> int:
    import numpy as np

    with _make_world(args) as world:
        lat = world.lattice
        rng = np.random.default_rng(0)
        longest = max(int(world.planner.distances_from(int(i)).max()) for i in rng.integers(len(lat), size=8))
        info = {
            "world": world.name,
            "world_seed": world.seed,
            "description": world.layout.description,
            "states": len(lat),
            "free_poses": lat.free_poses,
            "headings": lat.n_headings,
            "turn_deg": world.turn_deg,
            "step_m": world.step_m,
            "cell_m": lat.cell_m,
            "bounds_m": list(world.layout.bounds),
            "solids": len(world.layout.solids),
            "textures": len(world.layout.textures),
            "longest_path_from_8_starts": longest,
            "rig": [c.to_json() for c in world.rig],
            "fingerprint": world.fingerprint,
            "cache_file": str(world.cache.path) if world.cache.path else None,
            "realism": args.realism.to_json(),
            "success": success_definition(args.realism),
            "success_radii_m": list(SUCCESS_RADII_M),
        }
    json.dump(info, sys.stdout)
    print()
    return 0
