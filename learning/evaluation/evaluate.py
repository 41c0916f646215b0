"""The evaluation harness (paper Section V-VI): goal-image navigation episodes in the sim.

For each distance d, `episodes` tasks with start and goal at *exactly* optimal
distance d (`world.sample_task`), the goal image from a human camera, the robot's
own camera as observation, a limit of ceil(1.5 d) steps. Tasks depend only on (seed, d),
so every policy evaluated with the same seed faces the same tasks. Success follows sim/env.py:
in the exact sim the robot's state equals the goal state; under a realism the goal is where the
goal photo was taken, and the robot is there within one step (0.2 m, strictly) and half a turn
(the photo-pose protocol), with the strict verdict (within half a step of the goal state) beside it
and both re-scored at 0.1, 0.15, 0.2 and 0.3 m in `report.json`.

Two verdicts per episode: **reached** (the paper's protocol: the state was the goal at some
step within the limit) and **stopped at the goal** (the policy itself said it had arrived,
`PolicyDecision.done`, and the state was the goal then). The episode runs until the policy
stops or the limit, so one run gives both; a policy that never stops can only reach.
Under a realism (sim/realism.py) the world's frames, moves and goal photos are the
realism's.

Every episode is recorded as a log of kind `eval` (robot frames, poses, the
policy's actions with their confidence, the goal image on the goal camera's topic,
the episode's outcome), so `legnav replay eval/` shows them. The report gives the
success rate per distance with a 95 % Wilson interval, in `report.md` and
`report.json`, and Figure-7 strips (the robot's frames through an episode, then
the goal image) as PNG.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ...progress import progress_bar
from ...errors import UsageError
from ...log import LogWriter
from ...schemas import Action, LogKind, LogMetadata, Outcome, Source, messages, topics
from ...sim.env import SUCCESS_RADII_M, success_definition
from ...sim.realism import Realism, realism_metadata
from ..policy import Policy

T0_NS = 1_700_000_000 * 1_000_000_000
NS_PER_STEP = 1_000_000_000


@dataclass
class EvalConfig:
    """What to evaluate: distances, episodes per distance, the task seed."""

    distances: tuple[int, ...] = (2, 5, 10)
    episodes: int = 100
    seed: int = 1000
    goal_cameras: tuple[str, ...] = ()
    """Cameras the goal image may come from; empty = every human camera of the world."""
    step_limit_factor: float = 1.5
    record: bool = True
    """Write one eval log per episode."""
    strips: int = 2
    """Figure-7 strips per distance (the first success and the first failure)."""
    realism: Realism = field(default_factory=Realism)
    """The sim's realism (sim/realism.py): exact by default."""

    def __post_init__(self) -> None:
        self.distances = tuple(int(d) for d in self.distances)
        if not self.distances or min(self.distances) < 1:
            raise UsageError(f"--distance must be positive step counts, got {self.distances}")
        if self.episodes < 1:
            raise UsageError(f"--episodes must be >= 1, got {self.episodes}")


@dataclass
class EpisodeResult:
    distance: int
    index: int
    goal_camera: str
    success: bool
    """Reached: the state was the goal at some step (the paper's protocol)."""
    steps: int
    step_limit: int
    actions: list[str]
    latency_s: list[float]
    log: str | None = None
    stopped: bool = False
    """The policy declared arrival."""
    stopped_at_goal: bool = False
    """... and the state was the goal then."""
    slips: int = 0
    reached_state: bool = False
    """The strict verdict held at some step: within half a step of the goal state (exact: the goal state)."""
    stopped_at_goal_state: bool = False
    """The policy declared arrival while the strict verdict held."""
    goal_pose: tuple[float, float, float] | None = None
    """Where the goal photo was taken (x_m, y_m, yaw_rad): the goal under the photo-pose protocol."""
    final_pose: tuple[float, float, float] | None = None
    """The robot's true pose when the episode ended."""
    verdicts: dict[str, dict[str, bool]] = field(default_factory=dict)
    """Both verdicts re-scored at each radius of SUCCESS_RADII_M ("0.2" -> {"reached", "stopped"})."""


@dataclass
class DistanceSummary:
    distance: int
    episodes: int
    successes: int
    success_rate: float
    ci95: tuple[float, float]
    mean_steps_success: float | None
    latency_p50_ms: float | None
    latency_p99_ms: float | None
    stopped_at_goal: int = 0
    stopped_rate: float = 0.0
    stopped_ci95: tuple[float, float] = (0.0, 1.0)
    stopped_elsewhere: int = 0
    reached_state: int = 0
    stopped_at_goal_state: int = 0
    stopped_state_rate: float = 0.0
    stopped_state_ci95: tuple[float, float] = (0.0, 1.0)
    by_radius: dict[str, dict[str, int]] = field(default_factory=dict)
    """Episodes reached / stopped within each radius ("0.2" -> {"reached": n, "stopped": n})."""


@dataclass
class PolicyReport:
    name: str
    world: str
    summaries: list[DistanceSummary]
    episodes: list[EpisodeResult] = field(default_factory=list)
    strips: list[str] = field(default_factory=list)
    wall_s: float = 0.0

    def rate(self, distance: int) -> float:
        return next(s.success_rate for s in self.summaries if s.distance == distance)

    def stopped_rate(self, distance: int) -> float:
        return next(s.stopped_rate for s in self.summaries if s.distance == distance)


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion (sound at 0 % and 100 %)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def task_rng(seed: int, distance: int) -> np.random.Generator:
    """The task stream of one distance: the same for every policy and run order."""
    return np.random.default_rng([seed, distance])


# -- one episode ---------------------------------------------------------------------------


def _episode_metadata(world: Any, cfg: EvalConfig, name: str, d: int, i: int, goal_camera: str) -> LogMetadata:
    rig = tuple(c for c in world.rig if c.name in (world.robot_camera, goal_camera))
    return LogMetadata(
        kind=LogKind.EVAL,
        rig=rig,
        world=world.name,
        seed=cfg.seed,
        extra={
            "policy": name,
            "distance": str(d),
            "episode": str(i),
            "goal_camera": goal_camera,
            **realism_metadata(cfg.realism),
        },
    )


def run_episode(
    world: Any,
    env: Any,
    policy: Policy,
    *,
    start: Any,
    goal: Any,
    distance: int,
    index: int,
    goal_camera: str,
    cfg: EvalConfig,
    name: str,
    log_path: Path | None,
    keep_frames: bool = False,
) -> tuple[EpisodeResult, list[np.ndarray]]:
    """Drive `policy` through one task; record it to `log_path` if given."""
    limit = int(math.ceil(cfg.step_limit_factor * distance))
    env.reset(start, goal, goal_camera=goal_camera, step_limit=limit, key=("eval", cfg.seed, distance, index))
    begin = getattr(policy, "begin_episode", None)
    if callable(begin):
        begin(start, goal)
    follow = getattr(policy, "follow", None)
    if callable(follow):
        follow(lambda: env.state)
    goal_img = env.goal_image
    policy.set_goal(goal_img)
    robot = world.robot_camera
    log = (
        LogWriter(log_path, _episode_metadata(world, cfg, name, distance, index, goal_camera), overwrite=True)
        if log_path
        else None
    )
    actions: list[str] = []
    latencies: list[float] = []
    frames: list[np.ndarray] = []
    try:
        ep = dict(
            start=world.pose(start),
            goal=world.pose(goal),
            goal_camera=goal_camera,
            optimal_distance=distance,
            step_limit=limit,
        )
        if log:
            log.write(topics.EPISODE, messages.episode(T0_NS, index, **ep), log_time_ns=T0_NS)
            log.write_image(goal_camera, T0_NS, env.goal_jpeg)
        k = 0
        while True:
            t = T0_NS + k * NS_PER_STEP
            if log:
                log.write(topics.STEP, messages.step(t, k), log_time_ns=t)
                log.write(topics.POSE, messages.pose_stamped(t, *env.pose), log_time_ns=t)
                log.write_image(robot, t, env.observe_jpeg(robot))
            # at the step limit an env that does not end at the goal still takes the arrival decision
            last_call = env.steps >= limit and not env.stopped and not getattr(env, "end_at_goal", True)
            if env.done and not last_call:
                break
            obs = env.observe(camera=robot)
            if keep_frames:
                frames.append(obs)
            decision = policy.act(obs)
            latencies.append(float(decision.latency_s))
            if getattr(decision, "done", False):  # the robot's own "I am there": STAY, and the episode ends
                env.declare_arrival()
                actions.append(Action.STAY.name)
                if log:
                    msg = messages.nav_action(
                        t, k, Action.STAY, Source.POLICY, confidence=float(getattr(decision, "arrival", 1.0))
                    )
                    log.write(topics.ACTION, msg, log_time_ns=t + 1)
                break
            if env.done:  # the last observation was only for the arrival decision
                break
            result = env.act(decision.action)
            actions.append(Action(decision.action).name)
            if log:
                msg = messages.nav_action(
                    t,
                    k,
                    decision.action,
                    Source.POLICY,
                    confidence=float(decision.confidence),
                    blocked=bool(result.blocked),
                )
                log.write(topics.ACTION, msg, log_time_ns=t + 1)
            k += 1
            if k > limit + 1:  # a misbehaving env must not loop forever
                break
        if keep_frames:
            frames.append(env.observe(camera=robot))
            frames.append(goal_img)
        success = bool(env.reached)
        if log:
            t_end = T0_NS + k * NS_PER_STEP + 2
            log.write(
                topics.EPISODE,
                messages.episode(
                    t_end,
                    index,
                    **ep,
                    steps_taken=len(actions),
                    outcome=Outcome.SUCCESS if success else Outcome.FAILURE,
                ),
                log_time_ns=t_end,
            )
    finally:
        if log:
            log.close()
    res = EpisodeResult(
        distance,
        index,
        goal_camera,
        success,
        env.steps,
        limit,
        actions,
        latencies,
        str(log_path) if log_path else None,
        stopped=bool(env.stopped),
        stopped_at_goal=bool(env.stopped_at_goal),
        slips=int(env.body.slips),
        reached_state=bool(env.reached_state),
        stopped_at_goal_state=bool(env.stopped_at_goal_state),
        goal_pose=tuple(round(float(v), 4) for v in env.goal_pose),  # type: ignore[arg-type]
        final_pose=tuple(round(float(v), 4) for v in env.pose),  # type: ignore[arg-type]
        verdicts=env.verdicts(),
    )
    return res, frames


# -- a whole evaluation ------------------------------------------------------------------------


def evaluate_policy(
    world: Any,
    policy: Policy,
    cfg: EvalConfig,
    out_dir: str | Path,
    *,
    name: str = "policy",
    env_factory: Callable[[Any], Any] | None = None,
    progress: bool = True,
) -> PolicyReport:
    """Every task of `cfg` with `policy`; logs under `out_dir/logs/<name>/`, strips under
    `out_dir/strips/`. Returns the per-distance summaries and every episode."""
    if env_factory is None:
        from ...sim import NavEnv

        def env_factory(w: Any) -> Any:
            return NavEnv(w, cfg.realism, end_at_goal=False)

    out = Path(out_dir)
    cams = cfg.goal_cameras or tuple(world.human_cameras)
    unknown = [c for c in cams if c not in {s.name for s in world.rig}]
    if unknown:
        raise UsageError(f"--goal-camera {', '.join(unknown)} is not a camera of {world.name}")
    env = env_factory(world)
    t0 = time.perf_counter()
    episodes: list[EpisodeResult] = []
    strips: list[str] = []
    total = len(cfg.distances) * cfg.episodes
    for d in cfg.distances:  # an impossible distance fails before any episode runs
        try:
            world.sample_task(task_rng(cfg.seed, d), d)
        except UsageError as e:
            raise UsageError(f"--distance {d}: {e}") from None
    bar = progress_bar(total=total, desc=f"eval {name}", unit="ep", disable=not progress)
    for d in cfg.distances:
        rng = task_rng(cfg.seed, d)
        wanted = {True: 1 if cfg.strips > 0 else 0, False: cfg.strips - 1 if cfg.strips > 1 else 0}
        wins = stops = 0
        for i in range(cfg.episodes):
            start, goal = world.sample_task(rng, d)
            cam = cams[int(rng.integers(len(cams)))]
            log_path = out / "logs" / name / f"d{d:02d}" / f"ep_{i:04d}.mcap" if cfg.record else None
            keep = any(wanted.values())
            res, frames = run_episode(
                world,
                env,
                policy,
                start=start,
                goal=goal,
                distance=d,
                index=i,
                goal_camera=cam,
                cfg=cfg,
                name=name,
                log_path=log_path,
                keep_frames=keep,
            )
            episodes.append(res)
            wins += res.success
            if keep and wanted[res.success] > 0:
                wanted[res.success] -= 1
                tag = "success" if res.success else "failure"
                strips.append(str(write_strip(out / "strips" / f"{name}_d{d:02d}_ep{i:04d}_{tag}.png", frames)))
            bar.update(1)
            stops += res.stopped_at_goal
            bar.set_postfix(d=d, reached=f"{wins}/{i + 1}", stopped=f"{stops}/{i + 1}")
    bar.close()
    report = PolicyReport(
        name, world.name, summarise(episodes, cfg.distances), episodes, strips, round(time.perf_counter() - t0, 2)
    )
    return report


def summarise(episodes: Sequence[EpisodeResult], distances: Sequence[int]) -> list[DistanceSummary]:
    out = []
    for d in distances:
        eps = [e for e in episodes if e.distance == d]
        wins = [e for e in eps if e.success]
        stops = sum(e.stopped_at_goal for e in eps)
        lat = np.array([x for e in eps for x in e.latency_s], float)
        out.append(
            DistanceSummary(
                distance=d,
                episodes=len(eps),
                successes=len(wins),
                success_rate=len(wins) / len(eps) if eps else 0.0,
                ci95=wilson_interval(len(wins), len(eps)),
                mean_steps_success=float(np.mean([e.steps for e in wins])) if wins else None,
                latency_p50_ms=float(np.percentile(lat, 50) * 1e3) if lat.size else None,
                latency_p99_ms=float(np.percentile(lat, 99) * 1e3) if lat.size else None,
                stopped_at_goal=stops,
                stopped_rate=stops / len(eps) if eps else 0.0,
                stopped_ci95=wilson_interval(stops, len(eps)),
                stopped_elsewhere=sum(e.stopped and not e.stopped_at_goal for e in eps),
                reached_state=sum(e.reached_state for e in eps),
                stopped_at_goal_state=sum(e.stopped_at_goal_state for e in eps),
                stopped_state_rate=sum(e.stopped_at_goal_state for e in eps) / len(eps) if eps else 0.0,
                stopped_state_ci95=wilson_interval(sum(e.stopped_at_goal_state for e in eps), len(eps)),
                by_radius={
                    r: {v: sum(bool(e.verdicts.get(r, {}).get(v)) for e in eps) for v in ("reached", "stopped")}
                    for r in sorted({r for e in eps for r in e.verdicts}, key=float)
                },
            )
        )
    return out


def write_strip(path: Path, frames: Sequence[np.ndarray], *, size: int = 96, gap: int = 4) -> Path:
    """Figure 7: the robot's frames through an episode, a gap, then the goal image (last)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tiles = [
        cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA if f.shape[0] > size else cv2.INTER_NEAREST)
        for f in frames
    ]
    sep = np.full((size, gap, 3), 255, np.uint8)
    row: list[np.ndarray] = []
    for k, t in enumerate(tiles):
        if k == len(tiles) - 1:
            row.append(np.full((size, gap * 4, 3), 255, np.uint8))  # wider gap before the goal
        row += [t, sep]
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(row[:-1], axis=1), cv2.COLOR_RGB2BGR))
    return path


# -- reports ---------------------------------------------------------------------------------------


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def report_markdown(
    reports: Sequence[PolicyReport], *, title: str = "Evaluation", cfg: EvalConfig | None = None
) -> str:
    """One success-rate table (policies x distances, with 95 % intervals), then the strips."""
    distances = sorted({s.distance for r in reports for s in r.summaries})
    lines = [f"# {title}", ""]
    if cfg is not None:
        lines += [
            f"World `{reports[0].world if reports else '?'}`, {cfg.episodes} episodes per distance, "
            f"task seed {cfg.seed}, realism `{cfg.realism.spec()}`, step limit ceil({cfg.step_limit_factor}·d), "
            f"success = {success_definition(cfg.realism)}; goal image from a human camera, observations from "
            "the robot camera.",
            "",
        ]
    lines.append("| policy | verdict | " + " | ".join(f"d = {d}" for d in distances) + " | act p50 / p99 (ms) |")
    lines.append("|---" * (len(distances) + 3) + "|")
    for r in reports:
        lat = [x for x in r.summaries if x.latency_p99_ms is not None]
        lat_cell = (
            f"{np.median([x.latency_p50_ms for x in lat]):.1f} / "
            f"{max(x.latency_p99_ms for x in lat if x.latency_p99_ms is not None):.1f}"
            if lat
            else ""
        )
        for verdict in ("reached", "stopped at goal", "stopped at goal state (strict)"):
            cells = []
            for d in distances:
                s = next((x for x in r.summaries if x.distance == d), None)
                if s is None:
                    cells.append("")
                    continue
                n, rate, ci = {
                    "reached": (s.successes, s.success_rate, s.ci95),
                    "stopped at goal": (s.stopped_at_goal, s.stopped_rate, s.stopped_ci95),
                }.get(verdict, (s.stopped_at_goal_state, s.stopped_state_rate, s.stopped_state_ci95))
                cells.append(f"{_pct(rate)} [{100 * ci[0]:.0f}–{100 * ci[1]:.0f}] ({n}/{s.episodes})")
            lines.append(
                f"| {r.name} | {verdict} | " + " | ".join(cells) + f" | {lat_cell if verdict == 'reached' else ''} |"
            )
    lines += [
        "",
        "Success rate [95 % Wilson interval] (successes/episodes). *reached*: at the goal at some step (the "
        "paper's protocol); *stopped at goal*: the policy itself declared arrival there; *strict*: it declared "
        "arrival within half a step of the goal state. `report.json` re-scores both verdicts at "
        + ", ".join(f"{r:g}" for r in SUCCESS_RADII_M)
        + " m (`by_radius`).",
        "",
    ]
    strips = [(r.name, s) for r in reports for s in r.strips]
    if strips:
        lines += ["## Episodes (robot frames, then the goal image)", ""]
        for name, strip in strips:
            lines.append(f"![{name} {Path(strip).stem}](strips/{Path(strip).name})")
        lines.append("")
    return "\n".join(lines)


def write_reports(
    out_dir: str | Path,
    reports: Sequence[PolicyReport],
    *,
    cfg: EvalConfig,
    title: str = "Evaluation",
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """`report.md` and `report.json` under `out_dir`; returns the markdown path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "config": {**asdict(cfg), "realism": cfg.realism.to_json()},
        "policies": {
            r.name: {
                "world": r.world,
                "wall_s": r.wall_s,
                "strips": r.strips,
                "summaries": [asdict(s) for s in r.summaries],
                "episodes": [asdict(e) for e in r.episodes],
            }
            for r in reports
        },
        **(extra or {}),
    }
    (out / "report.json").write_text(json.dumps(data, indent=1))
    md = out / "report.md"
    md.write_text(report_markdown(reports, title=title, cfg=cfg))
    return md
