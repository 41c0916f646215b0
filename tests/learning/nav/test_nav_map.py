"""Place maps from real sim logs, the localisation filter, the map policy, and their errors."""

from __future__ import annotations

import copy
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from legnav.cli import main
from legnav.learning.nav.goal_match import ActionRegistration, GoalLocaliser, GoalMatchConfig, action_warps, masked_ncc
from legnav.learning.nav.mapping.map_frame import world_frame
from legnav.learning.nav.localise import BeliefFilter, FilterConfig, MapGrid
from legnav.learning.nav.map_policy import MOVES, MapPolicy
from legnav.learning.nav.features import PixelFeatures
from legnav.learning.nav.odometry import Odometry
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.view_model import CameraModel
from legnav.schemas import Action
from legnav.sim import NavEnv, make_world
from legnav.sim.collect import collect_demos, collect_walks
from legnav.sim.lattice import State


@pytest.fixture(scope="module")
def sim_logs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """150 human-rig demos of 10 steps (enough to overlap into one map) and 20 robot walks in NavWorld (64 px)."""
    root = tmp_path_factory.mktemp("navmap")
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "render-cache"))
    world = make_world("navworld", image_size=64)
    try:
        collect_demos(world, root / "human", n=150, steps=10, seed=5, progress=False)
        collect_walks(world, root / "walks", n=20, max_steps=12, seed=6, progress=False)
    finally:
        world.close()
        mp.undo()
    return root / "human", root / "walks"


@dataclass
class Build:
    """One `legnav map build` run: its exit code and the map it wrote."""

    code: int
    out: Path


@pytest.fixture(scope="module")
def expert_build(sim_logs, tmp_path_factory: pytest.TempPathFactory) -> Build:
    """`legnav map build` of the demos with their expert labels (and the rig's depth), once for the
    tests that build exactly that map; each asserts its exit code."""
    out = tmp_path_factory.mktemp("expert-map") / "p.map.npz"
    return Build(main(["map", "build", str(sim_logs[0]), "--labels", "expert", "-o", str(out)]), out)


def test_fast_registration_equals_masked_ncc():
    """The precomputed per-move registration gives the plain masked NCC, on the rows asked for."""
    import cv2

    rng = np.random.default_rng(0)
    S = 16
    views = rng.random((30, S, S, 3)).astype(np.float32)
    warps = action_warps(S, CameraModel(0.75, 5.0, 75.0), 30.0, 1.14)
    rows = {a: rng.choice(30, 12, replace=False) for a in warps}
    reg = ActionRegistration(views, warps, rows)
    img = rng.random((S, S, 3)).astype(np.float32)
    for a, H in warps.items():
        w = cv2.warpPerspective(img, H, (S, S), flags=cv2.INTER_LINEAR, borderValue=0)
        m = cv2.warpPerspective(np.ones((S, S), np.float32), H, (S, S), flags=cv2.INTER_NEAREST, borderValue=0) > 0.5
        np.testing.assert_allclose(reg.scores(img, a), masked_ncc(w, m, views[rows[a]]), atol=1e-5)
    # a 90 deg turn keeps nothing of a 75 deg view: that move is left out, not scored as noise
    assert set(ActionRegistration(views, action_warps(S, CameraModel(0.75, 5.0, 75.0), 90.0, 1.14)).warps) == {
        int(Action.FORWARD),
        int(Action.BACKWARD),
    }


def test_goal_with_no_mapped_neighbour_is_a_candidate(expert_build):
    """An unvisited goal none of whose one-move neighbours is mapped is still scored, by its
    two-move neighbours (and not without them)."""
    out = expert_build.out
    assert expert_build.code == 0
    pmap = PlaceMap.load(out)
    odo = pmap.odometry
    mapped = {tuple(c) for c in pmap.coords.tolist()}
    lonely = None
    for q in pmap.coords.tolist():  # two forward steps before a place, with nothing mapped around
        u = tuple(int(v) for v in odo.invert(odo.invert(np.array([q]), Action.FORWARD), Action.FORWARD)[0])
        near = {
            tuple(odo.apply(np.array([u]), m)[0]) for m in (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)
        }
        if u not in mapped and not near & mapped:
            lonely = u
            break
    assert lonely is not None
    world = make_world("navworld", image_size=64)
    try:
        state = State(*world_frame(pmap, world).to_world(lonely))
        feat = PixelFeatures(32).encode(world.render(state, "waist"))[0]
    finally:
        world.close()
    assert lonely in GoalLocaliser(pmap, GoalMatchConfig()).candidate_scores(feat)
    assert lonely not in GoalLocaliser(pmap, GoalMatchConfig(two_step=False)).candidate_scores(feat)


def test_map_builds_from_logs_and_loads_back(sim_logs, expert_build, tmp_path, capsys):
    human, _ = sim_logs
    out = tmp_path / "nav.map.npz"
    assert expert_build.code == 0  # `legnav map build ... -o OUT` (the module's one build of it)
    shutil.copyfile(expert_build.out, out)
    pmap = PlaceMap.load(out)
    assert pmap.world == "navworld" and pmap.cameras == ["head", "chest", "waist"]
    assert 0.5 * pmap.info["places"] < len(pmap) <= 150 * 11  # the largest connected part is most of it
    assert pmap.edges[:, 3].mean() >= 0.97  # the transitions inside the map agree with its poses
    world = make_world("navworld", image_size=64)
    try:
        assert world_frame(pmap, world).right >= 0.97  # dead reckoning put the places where they are
    finally:
        world.close()
    # the features are unit vectors, one per camera of every place
    norms = np.linalg.norm(pmap.features[pmap.has_view], axis=1)
    assert np.allclose(norms, 1.0, atol=1e-4)
    # the view model: every place's depth from the rig's stereo, in the sweep's range, kept through a save
    assert pmap.depth is not None and pmap.colour is not None and pmap.info["view_reference"] == "waist"
    assert pmap.depth.shape[0] == len(pmap) and 0.2 < float(pmap.depth.min()) and float(pmap.depth.max()) <= 25.1
    assert main(["map", "info", str(out)]) == 0
    assert '"places": %d' % len(pmap) in capsys.readouterr().out
    rrd = tmp_path / "map.rrd"
    assert main(["map", "show", str(out), "--save", str(rrd)]) == 0
    from rerun.chunk import RrdReader

    entities = {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}
    assert {"/map/places", "/map/headings", "/map/transitions", "/truth/places"} <= entities
    # no silent overwrite
    assert main(["map", "build", str(human), "--labels", "expert", "-o", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_map_from_walk_trained_idm(sim_logs, tmp_path):
    """Labels from the pixel IDM trained on the robot walks: the map is built and says how."""
    human, walks = sim_logs
    out = tmp_path / "idm.map.npz"
    assert (
        main(
            ["map", "build", str(human), "--walks", str(walks), "--labels", "none", "--idm-steps", "60", "-o", str(out)]
        )
        == 0
    )
    info = PlaceMap.load(out).info
    assert info["idm_walk_transitions"] > 20 and info["labelled"] == 150 * 10
    assert 0.0 <= info["label_accuracy_vs_expert"] <= 1.0 and info["idm_second_round_pairs"] >= 0


@pytest.mark.slow
def test_walk_trained_idm_labels_human_views(sim_logs, tmp_path, monkeypatch):
    """Trained on enough walks, the IDM learnt on robot views labels the human views well above chance."""
    human, _ = sim_logs
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path / "render-cache"))
    world = make_world("navworld", image_size=64)
    try:
        collect_walks(world, tmp_path / "walks", n=150, max_steps=20, seed=7, progress=False)
    finally:
        world.close()
    out = tmp_path / "idm.map.npz"
    assert (
        main(
            [
                "map",
                "build",
                str(human),
                "--walks",
                str(tmp_path / "walks"),
                "--labels",
                "none",
                "--idm-steps",
                "600",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert PlaceMap.load(out).info["label_accuracy_vs_expert"] > 0.6  # chance: 0.25


def test_filter_with_actions_beats_single_frame():
    """A corridor of 12 cells seen through heavy noise: one frame often picks the wrong
    cell, the belief carried through the known moves and reweighted by each view does not."""
    odo = Odometry.for_world("officeworld")  # one cell per move
    coords = np.array([[x, 0, 0] for x in range(12)])
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(12, 16))
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    pmap = PlaceMap(
        "officeworld",
        ["head"],
        coords,
        feats[:, None, :].astype(np.float32),
        np.ones((12, 1), bool),
        np.zeros((0, 4), np.int64),
    )
    grid = MapGrid(pmap, margin=0)
    assert odo.apply(np.array([[0, 0, 0]]), Action.FORWARD).tolist() == [[1, 0, 0]]

    def view(x: int) -> np.ndarray:
        obs = feats[x] + rng.normal(scale=0.6, size=16)
        return feats @ (obs / np.linalg.norm(obs))

    single = filt = 0
    trials = 100
    for _ in range(trials):
        x = int(rng.integers(0, 5))
        f = BeliefFilter(grid, FilterConfig(beta=3.0, unmapped_prior=0.0))
        for _ in range(6):
            f.observe(view(x))
            f.move(Action.FORWARD)
            x += 1
        sim = view(x)
        f.observe(sim)
        filt += f.best() == int(grid.index(np.array([[x, 0, 0]]))[0])
        single += int(np.argmax(sim)) == x
    assert filt >= 0.9 * trials
    assert filt >= single + 0.15 * trials


@pytest.fixture(scope="module")
def expert_map(expert_build: Build) -> Path:
    """`legnav map build` of the demos with their expert labels (and the rig's depth)."""
    assert expert_build.code == 0
    return expert_build.out


@pytest.fixture(scope="module")
def started_expert_policy(expert_map: Path) -> MapPolicy:
    """The map policy on the expert map, started once: its start-up renders every unmapped pose's view."""
    return MapPolicy(PlaceMap.load(expert_map))


@pytest.fixture
def expert_policy(started_expert_policy: MapPolicy) -> MapPolicy:
    """A copy of it for each test, so that one test's goals and beliefs are not another's."""
    return copy.deepcopy(started_expert_policy)


def test_map_policy_reaches_goals_a_demo_passed(sim_logs, expert_policy):
    """Start and goal two steps apart on demonstrated paths: the map policy gets there."""
    human, _ = sim_logs
    policy = expert_policy
    # an unmapped pose is rendered also from the places beside it at its heading, nearest first
    g, pm = policy.grid, policy.map
    assert pm.depth is not None
    place_at = {tuple(c): i for i, c in enumerate(pm.coords.tolist()) if pm.depth[i, 0] > 0}
    beside_found = 0
    renders = policy._renders
    assert renders is not None
    for u, srcs in renders.sources.items():
        x, y, h = g.poses[u].tolist()
        beside = {place_at[p] for p in ((x + 1, y, h), (x - 1, y, h), (x, y + 1, h), (x, y - 1, h)) if p in place_at}
        assert beside <= set(srcs)
        beside_found += bool(beside)
    assert beside_found > 100
    from legnav.log import read_steps

    world = make_world("navworld", image_size=64)
    try:
        env = NavEnv(world)
        wins = tries = 0
        for log in sorted(human.glob("ep_*.mcap"))[:12]:
            states = [world.nearest_state(*v.pose) for v in read_steps(log, with_frames=False)]
            start, goal = states[2], states[4]
            if world.distance(start, goal) != 2:
                continue
            obs = env.reset(start, goal, goal_camera="chest")
            policy.set_goal(env.goal_image)
            while not env.done:
                env.act(policy.act(obs).action)
                obs = env.observe()
            wins += env.success
            tries += 1
        assert tries >= 8
        assert wins >= 0.7 * tries  # random actions reach such goals ~5 % of the time
        assert max(policy.latencies_s) < 1.0
    finally:
        world.close()


def test_a_hypothesis_near_the_goal_decides_the_move(expert_policy):
    """Belief 0.3 on a pose two moves from the goal, 0.7 on a far one whose best move is another:
    the expected cost-to-go follows the far pose, the exp(-cost / tau) utility the near one."""
    policy = expert_policy
    g = policy.grid
    policy._goal_states = [(int(g.place_state[0]), 1.0)]
    policy._plan()
    D = policy._cost_to_go
    assert D is not None
    cost = policy._step_cost()

    def best(s: int) -> set[int]:  # the moves on a shortest way from s
        q = [cost[n] + D[n] if n >= 0 else np.inf for n in g.next[[int(a) for a in MOVES], s]]
        return {i for i, x in enumerate(q) if x == min(q)}

    near = np.flatnonzero(D == 2.0)
    far = np.flatnonzero((D >= 8) & (D < D.max()))
    pair = next(((n, f) for n in near[:50] for f in far[:200] if not best(n) & best(f)), None)
    assert pair is not None
    n, f = pair
    choice = {}
    for tau in (0.0, 1.5):
        policy.cfg.plan_tau = tau
        policy.filter.belief = np.zeros(g.n)
        policy.filter.belief[[n, f]] = 0.3, 0.7
        choice[tau] = MOVES.index(policy._choose())
    assert choice[0.0] in best(f) and choice[0.0] not in best(n)
    assert choice[1.5] in best(n)


def test_the_link_and_eval_take_a_map_as_policy(tmp_path):
    """`legnav drive --policy MAP.npz` and `legnav eval --policy MAP.npz` load the map policy."""
    from legnav.learning.policy import load_policy

    rng = np.random.default_rng(1)
    feats = rng.normal(size=(5, 1, 3 * 32 * 32)).astype(np.float32)
    feats /= np.linalg.norm(feats, axis=2, keepdims=True)
    coords = np.array([[x, 0, 0] for x in range(5)])
    path = PlaceMap(
        "navworld",
        ["head"],
        coords,
        feats,
        np.ones((5, 1), bool),
        np.zeros((0, 4), np.int64),
        feature_spec={"kind": "pixels", "size": 32},
    ).save(tmp_path / "tiny.map.npz")
    policy = load_policy(path)
    assert isinstance(policy, MapPolicy)
    policy.set_goal(np.full((64, 64, 3), 90, np.uint8))
    assert policy.act(np.full((64, 64, 3), 80, np.uint8)).action in tuple(Action)

    class _World:
        name = "navworld"

    assert isinstance(load_policy(str(path), world=_World()), MapPolicy)


def test_bad_maps_and_logs_are_one_line(tmp_path, capsys, sim_logs, expert_build):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a map at all")
    assert main(["map", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.npz" in err and "not a legnav map" in err
    assert main(["map", "info", str(tmp_path / "missing.npz")]) == 2
    assert "no such map file" in capsys.readouterr().err
    notlog = tmp_path / "x.mcap"
    notlog.write_bytes(b"garbage")
    assert main(["map", "build", str(notlog), "--labels", "expert", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "x.mcap" in err
    human, _ = sim_logs
    assert main(["map", "build", str(human), "--labels", "gui", "-o", str(tmp_path / "m.npz")]) == 2
    assert "label them first" in capsys.readouterr().err
    assert main(["map", "build", str(human), "--walks", str(human), "-o", str(tmp_path / "m.npz")]) == 2
    assert "robot" in capsys.readouterr().err
    good = expert_build.out
    assert expert_build.code == 0
    capsys.readouterr()
    assert (
        main(
            [
                "eval",
                "--world",
                "officeworld",
                "--policy",
                str(good),
                "--episodes",
                "1",
                "--no-record",
                "-o",
                str(tmp_path / "ev"),
            ]
        )
        == 2
    )
    assert "a map of navworld, not of officeworld" in capsys.readouterr().err


def test_a_pose_with_every_move_blocked_still_plans():
    """Slips taken for walls can block every move from the poses the robot believes in: the
    planner must still choose a move (their cost-to-go stays finite, no NaN utility)."""
    rng = np.random.default_rng(0)
    feats = PixelFeatures(32)
    images = rng.integers(0, 256, size=(5, 32, 32, 3), dtype=np.uint8)
    pmap = PlaceMap(
        "officeworld",
        ["waist"],
        np.array([[x, 0, 0] for x in range(5)]),
        feats.encode(images)[:, None, :],
        np.ones((5, 1), bool),
        np.zeros((0, 4), np.int64),
        feature_spec=feats.spec(),
    )
    policy = MapPolicy(pmap)
    policy.set_goal(images[4])
    policy.act(images[0])
    for a in MOVES:  # every move from the believed pose found blocked
        policy._learn_blocked(a)
    D = policy._cost_to_go
    assert D is not None and np.isfinite(D).all()
    with np.errstate(invalid="raise"):
        assert policy._choose() in MOVES
