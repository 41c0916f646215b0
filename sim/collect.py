"""Collectors: expert demonstrations and robot random walks, one log per episode.

Paper Section V: "In simulation, we automatically generate demonstrations using
a path-planning algorithm [Dijkstra] on randomly sampled start and goal
locations. We collect 500 demonstration trajectories, each of length 20
steps"; the inverse dynamics model is trained on robot random walks.

Episode e draws from its own random stream (seed, collector, e), so episode e
is the same whatever -n and --first-episode are: a run of 500 extends a run of
100, and several processes can collect disjoint ranges in parallel. An episode
is written to `ep_NNNNNN.mcap.partial` and renamed when complete, so an
interrupted run leaves only whole episodes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..errors import UsageError
from ..recorder import exit_on_signals
from ..schemas import Action, Outcome, Source
from .lattice import ACTIONS
from .recording import MAX_EPISODE_STEPS, EpisodeRecorder
from .rig import HUMAN_CAMERAS, ROBOT_CAMERA
from .world import World

RIGS: dict[str, tuple[str, ...]] = {
    "human": HUMAN_CAMERAS,
    "robot": (ROBOT_CAMERA,),
    "all": (ROBOT_CAMERA, *HUMAN_CAMERAS),
}
_STREAMS = {"demos": 1, "walks": 2}


@dataclass
class CollectResult:
    """What a collector wrote."""

    paths: list[Path] = field(default_factory=list)
    steps: int = 0
    """Actions recorded, over all episodes."""
    frames: int = 0
    seconds: float = 0.0
    blocked_endings: int = 0
    """Walks that ended in a collision."""
    cache: dict[str, int] = field(default_factory=dict)

    @property
    def episodes(self) -> int:
        return len(self.paths)


def episode_path(out_dir: Path, index: int) -> Path:
    return out_dir / f"ep_{index:06d}.mcap"


def episode_rng(seed: int, collector: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, _STREAMS[collector], index])


def rig_cameras(rig: str) -> tuple[str, ...]:
    if rig not in RIGS:
        raise UsageError(f"--rig must be one of {', '.join(RIGS)}, got {rig!r}")
    return RIGS[rig]


def _check_output(out_dir: Path, first: int, n: int, force: bool) -> list[Path]:
    if n < 0 or first < 0:
        raise UsageError(f"-n and --first-episode must be >= 0 (got {n} and {first})")
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"-o {out_dir}: exists and is not a folder")
    paths = [episode_path(out_dir, first + k) for k in range(n)]
    clash = [p for p in paths if p.exists()]
    if clash and not force:
        raise UsageError(
            f"-o {out_dir}: already holds {len(clash)} of these episodes (first {clash[0].name}); "
            "pass --force to overwrite them, --first-episode to add new ones, or choose another folder"
        )
    return paths


def _run(world: World, out_dir: str | Path, n: int, first: int, force: bool, progress: bool, desc: str,
         episode: Callable[[EpisodeRecorder, int], tuple[int, bool]], cameras: Sequence[str],
         collector: str, extra: dict[str, str]) -> CollectResult:
    out = Path(out_dir)
    paths = _check_output(out, first, n, force)
    out.mkdir(parents=True, exist_ok=True)
    result = CollectResult()
    t0 = time.perf_counter()
    bar = tqdm(total=n, desc=desc, unit="ep", file=sys.stderr, disable=not progress, dynamic_ncols=True)
    with exit_on_signals(), bar:
        for k, path in enumerate(paths):
            index = first + k
            partial = path.with_name(path.name + ".partial")
            try:
                with EpisodeRecorder(partial, world, cameras, collector=collector, episode_index=index,
                                     extra=extra, overwrite=True) as rec:
                    steps, blocked_end = episode(rec, index)
                    result.frames += rec.frames
                partial.replace(path)
            except BaseException:
                partial.unlink(missing_ok=True)
                raise
            result.paths.append(path)
            result.steps += steps
            result.blocked_endings += int(blocked_end)
            bar.update(1)
            if k % 10 == 0 or k == n - 1:
                stats = world.cache.stats()
                bar.set_postfix(renders=stats["renders"], cached=stats["memory_hits"] + stats["disk_hits"])
    world.cache.flush()
    result.seconds = time.perf_counter() - t0
    result.cache = world.cache.stats()
    return result


def collect_demos(world: World, out_dir: str | Path, *, n: int, steps: int = 20, seed: int = 0,
                  rig: str = "human", first_episode: int = 0, force: bool = False,
                  progress: bool = True) -> CollectResult:
    """`n` expert demonstrations whose optimal path is exactly `steps` long.

    An episode of S steps holds S+1 `/step` messages (the observation before
    each action and the final one), one frame per camera each, S+1 poses, S
    `/action`s with source EXPERT, and `/episode` at the start and end (SUCCESS).
    """
    cameras = rig_cameras(rig)
    if not 1 <= steps <= MAX_EPISODE_STEPS:
        raise UsageError(f"--steps must be in 1..{MAX_EPISODE_STEPS}, got {steps}")

    if n:
        _check_output(Path(out_dir), first_episode, n, force)
        world.sample_task(episode_rng(seed, "demos", first_episode), steps)  # fail before the progress bar

    def episode(rec: EpisodeRecorder, index: int) -> tuple[int, bool]:
        rng = episode_rng(seed, "demos", index)
        start, goal = world.sample_task(rng, steps)
        plan = world.shortest_path(start, goal)
        rec.episode(start, goal, optimal_distance=len(plan), step_limit=len(plan))
        state = start
        for k, action in enumerate(plan):
            rec.observe(k, state)
            nxt, blocked = world.move(state, action)
            if blocked:  # the planner only uses free moves
                raise RuntimeError(f"expert move {action.name} from {state} was blocked")
            rec.act(k, action, source=Source.EXPERT)
            state = nxt
        rec.observe(len(plan), state)
        rec.episode(start, goal, step_index=len(plan), optimal_distance=len(plan), step_limit=len(plan),
                    steps_taken=len(plan), outcome=Outcome.SUCCESS)
        return len(plan), False

    return _run(world, out_dir, n, first_episode, force, progress, f"demos {world.name}", episode, cameras,
                "demos", {"sample_seed": str(seed), "rig_name": rig, "steps": str(steps)})


def collect_walks(world: World, out_dir: str | Path, *, n: int, max_steps: int = 30, seed: int = 0,
                  rig: str = "robot", first_episode: int = 0, force: bool = False,
                  progress: bool = True) -> CollectResult:
    """`n` random walks (uniform over the five actions) from random states,
    until a move is blocked or `max_steps` actions were taken.

    The blocked move is recorded (blocked=True) with the unchanged observation
    after it; the final `/episode` says SUCCESS when the walk ran its full
    length and ABORTED when a collision ended it.
    """
    cameras = rig_cameras(rig)
    if not 1 <= max_steps <= MAX_EPISODE_STEPS:
        raise UsageError(f"--max-steps must be in 1..{MAX_EPISODE_STEPS}, got {max_steps}")
    states = world.states()

    def episode(rec: EpisodeRecorder, index: int) -> tuple[int, bool]:
        rng = episode_rng(seed, "walks", index)
        start = states[int(rng.integers(len(states)))]
        rec.episode(start, start, step_limit=max_steps)
        state, blocked, k = start, False, 0
        while k < max_steps and not blocked:
            rec.observe(k, state)
            action = Action(ACTIONS[int(rng.integers(len(ACTIONS)))])
            state, blocked = world.move(state, action)
            rec.act(k, action, source=Source.EXPERT, blocked=blocked)
            k += 1
        rec.observe(k, state)
        rec.episode(start, start, step_index=k, step_limit=max_steps, steps_taken=k,
                    outcome=Outcome.ABORTED if blocked else Outcome.SUCCESS)
        return k, blocked

    return _run(world, out_dir, n, first_episode, force, progress, f"walks {world.name}", episode, cameras,
                "walks", {"sample_seed": str(seed), "rig_name": rig, "max_steps": str(max_steps)})
