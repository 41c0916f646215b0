"""The map policy driven live over the robot link equals the eval harness.

A real zenoh robot agent serves the sim (SimAdapter) on 127.0.0.1; a controller drives it
with the map policy toward a goal image written by OpenCV, one episode per task; each live
episode's outcome (stopped at the goal or not) is compared with the harness's on the same task
(the sim's own renders), and its actions with the harness's fed the link's bytes (the robot's
JPEG frames, the goal file). The live run must stop by itself when the policy says it has
arrived, and its record say so. The default suite uses a tiny map (70 demonstrations, no view
model) and tasks on demonstrated paths; the slow case a 150-demonstration `legnav map build`
and evaluate_policy's own tasks. Every wait is bounded.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from legnav.cli import main
from legnav.learning.data.datasets import StepTable
from legnav.learning.evaluation.evaluate import EpisodeResult, EvalConfig, evaluate_policy, run_episode, task_rng
from legnav.learning.nav.mapping.map_build import MAP_FRAME_SIZE, build_place_map
from legnav.learning.nav.map_policy import MapPolicy
from legnav.learning.nav.place_map import PlaceMap
from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.autonomy import decode_rgb, read_goal
from legnav.robot_link.controller import Controller, DriveConfig
from legnav.robot_link.session import SessionConfig
from legnav.robot_link.sim_adapter import SimAdapter, make_sim_adapter
from legnav.schemas import Action, Outcome, Source, topics
from legnav.log.reader import LogReader
from legnav.log.steps import read_steps
from legnav.sim import NavEnv, make_world
from legnav.sim.collect import collect_demos
from linkrig import free_endpoint

DISTANCE = 2
EPISODES = 4
TASK_SEED = 2000
PERIOD_S = 0.3
"""The robot's action period: the controller decides on a frame taken this long after its
last command, so a loaded machine still executes each move before the next frame is judged."""
EPISODE_TIME_LIMIT_S = 30.0


@pytest.fixture(scope="module")
def world() -> Any:
    w = make_world("navworld", seed=0, image_size=64)
    yield w
    w.close()


@dataclass(frozen=True)
class Task:
    start: Any
    goal: Any
    camera: str


class LinkBytesEnv(NavEnv):
    """The harness's env fed what the link feeds the controller: each robot frame's JPEG as
    the robot sent it, decoded as the controller decodes it, and the goal image as the
    JPEG file OpenCV writes (`goal_file`) reads back."""

    def observe(self, camera: str = "robot") -> np.ndarray:
        return decode_rgb(self.observe_jpeg(camera))

    @property
    def goal_image(self) -> np.ndarray:
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(super().goal_image, cv2.COLOR_RGB2BGR))
        assert ok
        return decode_rgb(buf.tobytes())  # as read_goal reads the file: OpenCV's decoder, to RGB


def goal_file(world: Any, task: Task, path: Path) -> Path:
    """The goal image as a photo file: the harness's goal render, written by OpenCV."""
    env = NavEnv(world)
    env.reset(task.goal, task.goal, goal_camera=task.camera)
    assert cv2.imwrite(str(path), cv2.cvtColor(env.goal_image, cv2.COLOR_RGB2BGR))
    return path


def harness(world: Any, policy: MapPolicy, tasks: list[Task], env: NavEnv, name: str) -> list[EpisodeResult]:
    """The eval harness's episode (`run_episode`, what evaluate_policy runs per task) on each task."""
    cfg = EvalConfig(distances=(DISTANCE,), episodes=len(tasks), seed=TASK_SEED, record=False, strips=0)
    return [
        run_episode(
            world,
            env,
            policy,
            start=t.start,
            goal=t.goal,
            distance=DISTANCE,
            index=i,
            goal_camera=t.camera,
            cfg=cfg,
            name=name,
            log_path=None,
        )[0]
        for i, t in enumerate(tasks)
    ]


@dataclass
class Live:
    stopped: bool
    """The policy said it had arrived (the controller sent its STAY)."""
    at_goal: bool
    actions: list[str]
    elapsed_s: float
    ended: bool
    arrival: float | None


def serve(world: Any) -> tuple[Agent, str]:
    ep = free_endpoint()
    agent = Agent(
        SimAdapter(world, world.states()[0], action_period_s=PERIOD_S),
        AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=20),
    ).start()
    return agent, ep


def drive_live(
    agent: Agent, ep: str, policy: MapPolicy, world: Any, task: Task, goal: Path, limit: int, record: Path
) -> Live:
    """One episode over the link: the robot put at the start, a controller with the policy and
    the goal file, autonomy on until it ends by itself (bounded); checks its record."""
    adapter = agent.adapter
    assert isinstance(adapter, SimAdapter)
    adapter.reset(task.start)
    executed = agent.status.executed  # the agent counts across controllers
    cfg = DriveConfig(
        session=SessionConfig(connect=(ep,), lease_s=0.5),
        connect_timeout_s=10.0,
        step_limit=limit,
        record=record,
        goal_pose=world.pose(task.goal),
    )
    ctl = Controller(cfg, policy=policy, goal_rgb=read_goal(goal), goal_jpeg=goal.read_bytes())
    ctl.start()
    try:
        t0 = time.monotonic()
        ctl.set_autonomy(True)
        ended = ctl.ended.wait(EPISODE_TIME_LIMIT_S)
        elapsed = time.monotonic() - t0
        # everything sent was executed, and nothing more is sent once autonomy has ended
        assert ctl.wait_status(lambda s: s.executed >= executed + len(ctl.sent), 5.0) is not None
        sent = len(ctl.sent)
        time.sleep(2 * PERIOD_S)
        assert len(ctl.sent) == sent and not ctl.autonomy
        actions = [a for _, a, _ in ctl.sent]
        assert all(src == Source.POLICY for _, _, src in ctl.sent)
        live = Live(
            ctl.arrival is not None, adapter.state == task.goal, [a.name for a in actions], elapsed, ended, ctl.arrival
        )
    finally:
        ctl.close()
    # the run ended by itself (the policy's arrival or its step limit), not at the time limit
    assert live.ended and live.elapsed_s < EPISODE_TIME_LIMIT_S
    assert sum(a != Action.STAY for a in actions) <= limit
    if live.stopped:
        assert actions[-1] == Action.STAY and Action.STAY not in actions[:-1]
        assert live.arrival is not None and live.arrival >= policy.cfg.arrive_belief - 1e-9
        assert ctl.outcome == Outcome.SUCCESS
    else:
        assert Action.STAY not in actions and ctl.outcome == Outcome.ABORTED
    check_record(record, live, len(actions))
    return live


def check_record(log: Path, live: Live, n_commands: int) -> None:
    """The recorded run: every command; when the policy stopped, its STAY last with its belief
    and the episode SUCCESS (its claim), else ABORTED (no verdict)."""
    with LogReader(log) as r:
        actions = [msg for _, msg in r.decoded([topics.ACTION])]
        episodes = [msg for _, msg in r.decoded([topics.EPISODE])]
    assert len(actions) == n_commands
    assert [e.outcome for e in episodes] == [Outcome.RUNNING, Outcome.SUCCESS if live.stopped else Outcome.ABORTED]
    assert episodes[-1].steps_taken == n_commands
    if live.stopped:
        last = actions[-1]
        assert last.action == int(Action.STAY) and last.source == int(Source.POLICY)
        assert last.confidence == pytest.approx(live.arrival, abs=1e-6)


def check_live_matches_harness(
    world: Any,
    policy: MapPolicy,
    tasks: list[Task],
    plain: list[EpisodeResult],
    same_bytes: list[EpisodeResult],
    tmp_path: Path,
    *,
    plain_agrees: bool,
) -> list[Live]:
    """Drive every task live. Assert the live runs agree with the harness fed the link's bytes
    (`same_bytes`) on most episodes' outcome and actions; with `plain_agrees`, also with the
    harness on the sim's own renders (`plain`) on most episodes' outcome."""
    limit = int(math.ceil(EvalConfig().step_limit_factor * DISTANCE))
    assert all(e.step_limit == limit for e in plain + same_bytes)
    assert any(e.stopped for e in same_bytes), "the policy never said it had arrived: nothing to compare"
    agent, ep = serve(world)
    try:
        lives = [
            drive_live(
                agent,
                ep,
                policy,
                world,
                t,
                goal_file(world, t, tmp_path / f"goal_{i}.jpg"),
                limit,
                tmp_path / f"run_{i}.mcap",
            )
            for i, t in enumerate(tasks)
        ]
    finally:
        agent.close()

    def outcomes(results: list[EpisodeResult]) -> list[tuple[bool, bool]]:
        return [(h.stopped_at_goal, lv.stopped and lv.at_goal) for h, lv in zip(results, lives)]

    on_bytes, on_renders = outcomes(same_bytes), outcomes(plain)
    agree = sum(a == b for a, b in on_bytes)
    same = sum(h.actions == lv.actions for h, lv in zip(same_bytes, lives))
    agree_plain = sum(a == b for a, b in on_renders)
    print(
        f"stopped at goal (harness on the link's bytes, live): {on_bytes}, agree {agree}/{len(tasks)}, "
        f"same actions {same}/{len(tasks)}; (harness on the sim's renders, live): {on_renders}, "
        f"agree {agree_plain}/{len(tasks)}"
    )
    assert agree >= len(tasks) - 1 and same >= len(tasks) - 1
    if plain_agrees:
        assert agree_plain >= len(tasks) - 1
    assert any(lv.stopped for lv in lives)
    return lives


def demo_tasks(world: Any, logs: Path, n: int) -> list[Task]:
    """Start and goal two steps apart on demonstrated paths (steps 2 and 4 of a demonstration)."""
    out: list[Task] = []
    for log in sorted(logs.glob("ep_*.mcap")):
        states = [world.nearest_state(*v.pose) for v in read_steps(log, with_frames=False)]
        if world.distance(states[2], states[4]) == DISTANCE:
            out.append(Task(states[2], states[4], world.human_cameras[len(out) % len(world.human_cameras)]))
        if len(out) == n:
            return out
    raise AssertionError(f"fewer than {n} demonstrations with two steps {DISTANCE} apart")


# -- a tiny map: the default suite ----------------------------------------------------------


@pytest.fixture(scope="module")
def tiny(world: Any, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """70 ten-step demonstrations and their map (expert labels, no view model: seconds to build)."""
    root = tmp_path_factory.mktemp("livenav-tiny")
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "render-cache"))
    try:
        collect_demos(world, root / "human", n=70, steps=10, seed=5, progress=False)
        pmap = build_place_map(
            StepTable.load([root / "human"], size=MAP_FRAME_SIZE, progress=False),
            world="navworld",
            labels=(Source.EXPERT,),
            view_model=False,
        )
    finally:
        mp.undo()
    return root / "human", pmap.save(root / "tiny.map.npz")


@pytest.fixture(scope="module")
def tiny_policy(tiny: tuple[Path, Path]) -> MapPolicy:
    return MapPolicy(PlaceMap.load(tiny[1]))


@pytest.fixture(scope="module")
def tiny_tasks(world: Any, tiny: tuple[Path, Path], tiny_policy: MapPolicy) -> tuple[list[Task], list[EpisodeResult]]:
    """Tasks on demonstrated paths, and the harness's episodes of them on the link's bytes."""
    tasks = demo_tasks(world, tiny[0], EPISODES)
    return tasks, harness(world, tiny_policy, tasks, LinkBytesEnv(world, end_at_goal=False), "link-bytes")


def test_live_drive_stops_where_the_harness_does(
    world: Any, tiny_policy: MapPolicy, tiny_tasks: tuple[list[Task], list[EpisodeResult]], tmp_path: Path
) -> None:
    tasks, same_bytes = tiny_tasks
    plain = harness(world, tiny_policy, tasks, NavEnv(world, end_at_goal=False), "map")
    # this map places a goal image that is a demonstration's own render exactly, and a JPEG of it
    # (the goal file) only approximately: the harness on the sim's renders is not the comparison
    check_live_matches_harness(world, tiny_policy, tasks, plain, same_bytes, tmp_path, plain_agrees=False)


def test_drive_command_exits_at_the_goal(
    world: Any,
    tiny: tuple[Path, Path],
    tiny_tasks: tuple[list[Task], list[EpisodeResult]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """`legnav drive --autonomy` with the map, on a task where the harness stops at the goal:
    drive stops there by itself, says so and exits 0 long before --duration-s."""
    tasks, results = tiny_tasks
    task = next((t for t, r in zip(tasks, results) if r.stopped_at_goal), None)
    assert task is not None, "the harness stopped at no goal of these tasks: nothing to drive to"
    goal = goal_file(world, task, tmp_path / "goal.jpg")
    agent, ep = serve(world)
    adapter = agent.adapter
    assert isinstance(adapter, SimAdapter)
    adapter.reset(task.start)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}  # drive sets its own
    log = tmp_path / "drive.mcap"
    try:
        t0 = time.monotonic()
        rc = main(
            [
                "drive",
                "--connect",
                ep,
                "--goal",
                str(goal),
                "--policy",
                str(tiny[1]),
                "--autonomy",
                "--keys",
                "",
                "--duration-s",
                "60",
                "--connect-timeout-s",
                "10",
                "--record",
                str(log),
            ]
        )
        elapsed = time.monotonic() - t0
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        agent.close()
    out = capsys.readouterr().out
    assert rc == 0
    assert elapsed < 40, f"drive ran {elapsed:.0f} s: it did not stop by itself"
    assert "the policy believes the robot is at the goal (belief " in out, out
    assert adapter.state == task.goal
    with LogReader(log) as r:
        actions = [msg for _, msg in r.decoded([topics.ACTION])]
        outcome = [msg.outcome for _, msg in r.decoded([topics.EPISODE])]
    assert actions[-1].action == int(Action.STAY) and outcome == [Outcome.RUNNING, Outcome.SUCCESS]


# -- the demo-sized map: evaluate_policy's own tasks (slow) ------------------------------------


@pytest.mark.slow
def test_live_drive_stops_where_evaluate_policy_does(
    world: Any, tmp_path_factory: pytest.TempPathFactory, tmp_path: Path
) -> None:
    """`legnav map build` of 150 demonstrations (view model, bridges checked: ~2 min), and
    evaluate_policy's tasks of (TASK_SEED, DISTANCE) anywhere in the world."""
    root = tmp_path_factory.mktemp("livenav")
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "render-cache"))
    try:
        collect_demos(world, root / "human", n=150, steps=10, seed=5, progress=False)
        path = root / "small.map.npz"
        assert main(["map", "build", str(root / "human"), "--labels", "expert", "-o", str(path)]) == 0
    finally:
        mp.undo()
    policy = MapPolicy(PlaceMap.load(path))
    cfg = EvalConfig(distances=(DISTANCE,), episodes=EPISODES, seed=TASK_SEED, record=False, strips=0)
    plain = evaluate_policy(world, policy, cfg, tmp_path / "eval", name="map", progress=False).episodes
    same_bytes = evaluate_policy(
        world,
        policy,
        cfg,
        tmp_path / "eval-bytes",
        name="map",
        progress=False,
        env_factory=lambda w: LinkBytesEnv(w, end_at_goal=False),
    ).episodes
    rng = task_rng(TASK_SEED, DISTANCE)
    tasks = []
    for e in plain:  # evaluate_policy's tasks, drawn as it draws them
        start, goal = world.sample_task(rng, DISTANCE)
        tasks.append(Task(start, goal, world.human_cameras[int(rng.integers(len(world.human_cameras)))]))
        assert tasks[-1].camera == e.goal_camera
    check_live_matches_harness(world, policy, tasks, plain, same_bytes, tmp_path, plain_agrees=True)


def test_arrival_is_the_goal_hypotheses_belief(world: Any, tiny_policy: MapPolicy) -> None:
    policy = tiny_policy
    env = NavEnv(world)
    start, goal = world.sample_task(np.random.default_rng(7), 2)
    env.reset(start, goal, goal_camera="chest")
    policy.set_goal(env.goal_image)
    hyps = policy._goal_states
    assert hyps and sum(w for _, w in hyps) == pytest.approx(1.0)
    g = policy.grid
    policy.filter.belief = np.zeros(g.n)
    policy.filter.belief[hyps[0][0]] = 1.0
    assert policy.arrival_probability() == pytest.approx(sum(w for i, w in hyps if i == hyps[0][0]))
    policy.filter.belief = np.full(g.n, 1.0 / g.n)
    assert policy.arrival_probability() == pytest.approx(1.0 / g.n)
    d = policy.act(env.observe())
    assert 0.0 <= d.arrival <= 1.0 and d.done == (d.arrival >= policy.cfg.arrive_belief - 1e-9)
    assert (d.action == Action.STAY) == d.done


# -- the sim robot under a realism ------------------------------------------------------------


def test_sim_adapter_exact_is_the_world_and_real_is_not(world: Any) -> None:
    start = world.states()[0]
    exact = SimAdapter(world, start)
    real = SimAdapter(world, start, realism="real,seed=4")
    slips = SimAdapter(world, start, realism="exact,slip=1")
    assert [f.jpeg for f in exact.capture().frames] == [world.jpeg(start, "robot")]
    assert exact.pose() == pytest.approx(world.pose(start))
    assert exact.describe()["realism"] == "exact"
    assert real.describe()["realism"].startswith("real") and real.describe()["realism_seed"] == "4"
    assert real.capture().frames[0].jpeg != world.jpeg(start, "robot")  # noise, light, its own JPEG
    path = world.shortest_path(start, world.sample_task(np.random.default_rng(1), 3)[1])
    nxt, _ = world.move(start, path[0])
    exact.execute(path[0])
    slips.execute(path[0])
    assert exact.state == nxt and exact.capture().frames[0].jpeg == world.jpeg(nxt, "robot")
    assert slips.state == start and slips.body.slips == 1  # every move slips: the robot stays


def test_serve_realism_flag_is_checked(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, message in (
        (["robot", "serve", "--sim", "navworld", "--realism", "real,slip=2"], "slip=2"),
        (["robot", "serve", "--sim", "navworld", "--realism", "fancy"], "unknown profile 'fancy'"),
        (["robot", "serve", "--camera", "0", "--realism", "real"], "only a simulated robot (--sim) has a realism"),
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and message in err, err
    adapter = make_sim_adapter("navworld", image_size=64, realism="real")
    assert adapter.describe()["realism"].startswith("real")
