"""Collectors: expert demonstrations and robot random walks, one log per episode.

Paper Section V: "In simulation, we automatically generate demonstrations using
a path-planning algorithm [Dijkstra] on randomly sampled start and goal
locations. We collect 500 demonstration trajectories, each of length 20
steps"; the inverse dynamics model is trained on robot random walks.

Episode e draws from its own random stream (seed, collector, e), so episode e
is the same whatever -n, --first-episode and --workers are: a run of 500
extends a run of 100, and workers (processes, each with its own world and the
shared disk render cache) collect disjoint episodes. An episode is written to
`ep_NNNNNN.mcap.partial` and renamed when complete, so an interrupted run
leaves only whole episodes.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_mod
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from ..progress import progress_bar
from ..errors import LegnavError, LogError, UsageError
from ..log import exit_on_signals
from ..schemas import Action, Outcome, Source
from .body import PersonPath, RobotBody
from .lattice import ACTIONS
from .realism import PROFILES, Realism
from .recording import MAX_EPISODE_STEPS, EpisodeRecorder
from .rig import HUMAN_CAMERAS, ROBOT_CAMERA
from .world import World, WorldSpec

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
    workers: int = 1

    @property
    def episodes(self) -> int:
        return len(self.paths)


@dataclass(frozen=True)
class _Job:
    """One collector run's parameters (picklable, for worker processes)."""

    collector: str
    out_dir: Path
    cameras: tuple[str, ...]
    seed: int
    length: int
    """--steps for demos, --max-steps for walks."""
    extra: tuple[tuple[str, str], ...]
    realism: Realism = PROFILES["exact"]


def episode_path(out_dir: Path, index: int) -> Path:
    return out_dir / f"ep_{index:06d}.mcap"


def episode_rng(seed: int, collector: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, _STREAMS[collector], index])


def rig_cameras(rig: str) -> tuple[str, ...]:
    if rig not in RIGS:
        raise UsageError(f"--rig must be one of {', '.join(RIGS)}, got {rig!r}")
    return RIGS[rig]


def _check_output(out_dir: Path, first: int, n: int, force: bool) -> list[int]:
    if n < 0 or first < 0:
        raise UsageError(f"-n and --first-episode must be >= 0 (got {n} and {first})")
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"-o {out_dir}: exists and is not a folder")
    clash = [p for p in (episode_path(out_dir, first + k) for k in range(n)) if p.exists()]
    if clash and not force:
        raise UsageError(
            f"-o {out_dir}: already holds {len(clash)} of these episodes (first {clash[0].name}); "
            "pass --force to overwrite them, --first-episode to add new ones, or choose another folder"
        )
    return list(range(first, first + n))


# -- one episode -------------------------------------------------------------


def _demo(world: World, rec: EpisodeRecorder, job: _Job, index: int) -> tuple[int, bool]:
    start, goal = world.sample_task(episode_rng(job.seed, "demos", index), job.length)
    plan = world.shortest_path(start, goal)
    d = len(plan)
    rec.episode(start, goal, optimal_distance=d, step_limit=d)
    person = PersonPath(world, job.realism, d + 1, ("demos", job.seed, index))
    frames = None if job.realism.person_exact else person.frames
    state = start
    for k, action in enumerate(plan):
        rec.observe(k, state, frames=frames and frames(k, state), pose=person.pose(k, state))
        nxt, blocked = world.move(state, action)
        if blocked:  # the planner only uses free moves
            raise RuntimeError(f"expert move {action.name} from {state} was blocked")
        rec.act(k, action, source=Source.EXPERT)
        state = nxt
    rec.observe(d, state, frames=frames and frames(d, state), pose=person.pose(d, state))
    rec.episode(start, goal, step_index=d, optimal_distance=d, step_limit=d, steps_taken=d, outcome=Outcome.SUCCESS)
    return d, False


def _walk(world: World, rec: EpisodeRecorder, job: _Job, index: int) -> tuple[int, bool]:
    rng = episode_rng(job.seed, "walks", index)
    states = world.lattice.states
    start = states[int(rng.integers(len(states)))]
    rec.episode(start, start, step_limit=job.length)
    body = RobotBody(world, job.realism, ("walks", job.seed, index))
    body.reset(start)
    exact = body.exact
    blocked, k = False, 0
    while k < job.length and not blocked:
        rec.observe(k, body.state, frames=None if exact else body.jpeg, pose=body.pose)
        action = Action(ACTIONS[int(rng.integers(len(ACTIONS)))])
        blocked = body.move(action)
        rec.act(k, action, source=Source.EXPERT, blocked=blocked)
        k += 1
    rec.observe(k, body.state, frames=None if exact else body.jpeg, pose=body.pose)
    rec.episode(
        start,
        start,
        step_index=k,
        step_limit=job.length,
        steps_taken=k,
        outcome=Outcome.ABORTED if blocked else Outcome.SUCCESS,
    )
    return k, blocked


_EPISODES = {"demos": _demo, "walks": _walk}


def _write_episode(world: World, job: _Job, index: int) -> tuple[Path, int, int, bool]:
    """Record episode `index`; returns (path, steps, frames, ended blocked)."""
    path = episode_path(job.out_dir, index)
    partial = path.with_name(path.name + ".partial")
    try:
        with EpisodeRecorder(
            partial,
            world,
            job.cameras,
            collector=job.collector,
            episode_index=index,
            extra=dict(job.extra),
            overwrite=True,
            realism=job.realism,
        ) as rec:
            steps, blocked = _EPISODES[job.collector](world, rec, job, index)
            frames = rec.frames
        partial.replace(path)
    except LogError as e:  # a full disk: named as the episode, whose partial file goes
        partial.unlink(missing_ok=True)
        raise LogError(path, e.problem) from None
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return path, steps, frames, blocked


# -- running: in this process, or in workers ------------------------------------


def _worker(spec: WorldSpec, job: _Job, indices: list[int], out: Any) -> None:
    """A worker process: its own world, a share of the episodes, results on `out`."""
    try:
        with exit_on_signals(), spec.build() as world:
            for index in indices:
                out.put(("episode", *_write_episode(world, job, index)))
            world.cache.flush()
            out.put(("stats", world.cache.stats()))
    except LegnavError as e:
        out.put(("error", f"{e}", True))
    except BaseException as e:  # reported to the parent, which raises it
        out.put(("error", f"{type(e).__name__}: {e}", False))


def _add(result: CollectResult, path: Path, steps: int, frames: int, blocked: bool) -> None:
    result.paths.append(Path(path))
    result.steps += steps
    result.frames += frames
    result.blocked_endings += int(blocked)


def _run(world: World, job: _Job, indices: list[int], workers: int, progress: bool) -> CollectResult:
    job.out_dir.mkdir(parents=True, exist_ok=True)
    result = CollectResult(workers=workers)
    t0 = time.perf_counter()
    bar = progress_bar(
        total=len(indices),
        desc=f"{job.collector} {world.name}",
        unit="ep",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )
    with bar:
        if workers <= 1:
            with exit_on_signals():
                for k, index in enumerate(indices):
                    _add(result, *_write_episode(world, job, index))
                    bar.update(1)
                    if k % 10 == 0:
                        st = world.cache.stats()
                        bar.set_postfix(renders=st["renders"], cached=st["memory_hits"] + st["disk_hits"])
            world.cache.flush()
            result.cache = world.cache.stats()
        else:
            _run_workers(world, job, indices, workers, result, bar)
    result.paths.sort()
    result.seconds = time.perf_counter() - t0
    return result


def _run_workers(world: World, job: _Job, indices: list[int], workers: int, result: CollectResult, bar: tqdm) -> None:
    if world.spec is None:
        raise UsageError("--workers > 1 needs a world made by make_world (a named world)")
    world.cache.flush()  # what this process rendered already is theirs too
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    procs = [
        ctx.Process(target=_worker, args=(world.spec, job, indices[w::workers], out), daemon=True)
        for w in range(workers)
    ]
    for proc in procs:
        proc.start()
    totals: dict[str, int] = {}
    finished = 0
    try:
        with exit_on_signals():
            while finished < len(procs):
                try:
                    msg = out.get(timeout=1.0)
                except queue_mod.Empty:
                    dead = [p for p in procs if p.exitcode not in (None, 0)]
                    if dead:
                        raise RuntimeError(f"a collector worker died (exit code {dead[0].exitcode})")
                    continue
                if msg[0] == "episode":
                    _add(result, *msg[1:])
                    bar.update(1)
                elif msg[0] == "stats":
                    finished += 1
                    for k, v in msg[1].items():
                        totals[k] = totals.get(k, 0) + v
                else:
                    finished += 1
                    raise (UsageError if msg[2] else RuntimeError)(msg[1])
    finally:
        for proc in procs:
            if proc.is_alive():
                proc.terminate()  # SIGTERM: the worker removes its partial episode
            proc.join(timeout=10)
    result.cache = totals


# -- the collectors ------------------------------------------------------------


def collect_demos(
    world: World,
    out_dir: str | Path,
    *,
    n: int,
    steps: int = 20,
    seed: int = 0,
    rig: str = "human",
    first_episode: int = 0,
    force: bool = False,
    workers: int = 1,
    progress: bool = True,
    realism: Realism | None = None,
) -> CollectResult:
    """`n` expert demonstrations whose optimal path is exactly `steps` long.

    An episode of S steps holds S+1 `/step` messages (the observation before
    each action and the final one), one frame per camera each, S+1 poses, S
    `/action`s with source EXPERT, and `/episode` at the start and end (SUCCESS).
    """
    cameras = rig_cameras(rig)
    if not 1 <= steps <= MAX_EPISODE_STEPS:
        raise UsageError(f"--steps must be in 1..{MAX_EPISODE_STEPS}, got {steps}")
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    indices = _check_output(Path(out_dir), first_episode, n, force)
    if indices:  # fail before the progress bar
        try:
            world.sample_task(episode_rng(seed, "demos", indices[0]), steps)
        except UsageError as e:
            raise UsageError(f"--steps {steps}: {e}") from None
    job = _Job(
        "demos",
        Path(out_dir),
        cameras,
        seed,
        steps,
        (("sample_seed", str(seed)), ("rig_name", rig), ("steps", str(steps))),
        realism or PROFILES["exact"],
    )
    return _run(world, job, indices, min(workers, max(1, len(indices))), progress)


def collect_walks(
    world: World,
    out_dir: str | Path,
    *,
    n: int,
    max_steps: int = 30,
    seed: int = 0,
    rig: str = "robot",
    first_episode: int = 0,
    force: bool = False,
    workers: int = 1,
    progress: bool = True,
    realism: Realism | None = None,
) -> CollectResult:
    """`n` random walks (uniform over the five actions) from random states,
    until a move is blocked or `max_steps` actions were taken.

    The blocked move is recorded (blocked=True) with the unchanged observation
    after it; the final `/episode` says SUCCESS when the walk ran its full
    length and ABORTED when a collision ended it.
    """
    cameras = rig_cameras(rig)
    if not 1 <= max_steps <= MAX_EPISODE_STEPS:
        raise UsageError(f"--max-steps must be in 1..{MAX_EPISODE_STEPS}, got {max_steps}")
    if workers < 1:
        raise UsageError(f"--workers must be >= 1, got {workers}")
    indices = _check_output(Path(out_dir), first_episode, n, force)
    job = _Job(
        "walks",
        Path(out_dir),
        cameras,
        seed,
        max_steps,
        (("sample_seed", str(seed)), ("rig_name", rig), ("max_steps", str(max_steps))),
        realism or PROFILES["exact"],
    )
    return _run(world, job, indices, min(workers, max(1, len(indices))), progress)
