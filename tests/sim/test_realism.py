"""The realism layer: knobs are seeded, recorded in each log and shown by `sim info`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from legnav.cli import main
from legnav.errors import UsageError
from legnav.schemas import Action
from legnav.log import LogReader, read_steps
from legnav.sim import NavEnv, make_world
from legnav.sim.body import PersonPath, RobotBody, goal_photo, goal_photo_pose
from legnav.sim.env import pose_at_goal
from legnav.sim.realism import PROFILES, Realism, parse_realism, realism_of
from legnav.sim.render import decode_jpeg


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", seed=0, image_size=32, disk_cache=False)
    yield w
    w.close()


def test_specs_parse_round_trip_and_bad_ones_are_one_line_errors(capsys) -> None:
    assert parse_realism("exact").is_exact and parse_realism(None).is_exact
    real = parse_realism("real")
    assert real == PROFILES["real"] and not real.is_exact and real.spec() == "real"
    r = parse_realism("exact,slip=0.2,seed=3")
    assert r.slip == 0.2 and r.seed == 3 and r.noise == 0 and parse_realism(r.spec()) == r
    assert parse_realism("real,noise=6").spec() == "real,noise=6"
    assert parse_realism("slip=0.1") == Realism(slip=0.1)
    for bad in ("bogus", "real,noise=-1", "exact,slip=2", "exact,wobble=1", "exact,noise=abc", "exact,jpeg_min=90"):
        with pytest.raises(UsageError):
            parse_realism(bad)
    assert main(["sim", "info", "--realism", "exact,wobble=1"]) == 2
    err = capsys.readouterr().err
    assert "wobble" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_exact_bodies_are_the_sim_byte_for_byte(world) -> None:
    exact = PROFILES["exact"]
    s = world.states()[50]
    body = RobotBody(world, exact, ("t", 1))
    body.reset(s)
    assert body.jpeg() == world.jpeg(s, "robot")
    for a in (Action.LEFT, Action.FORWARD, Action.RIGHT):
        nxt, _ = world.move(body.state, a)
        body.move(a)
        assert body.state == nxt and body.pose == world.pose(nxt)
    assert PersonPath(world, exact, 3, ("d", 0)).jpeg(1, s, "head") == world.jpeg(s, "head")
    assert goal_photo(world, exact, s, "chest", (1,)) == world.jpeg(s, "chest")


def test_realistic_frames_are_seeded_and_differ_from_the_exact_ones(world) -> None:
    real = PROFILES["real"]
    s = world.states()[50]
    a = PersonPath(world, real, 4, ("demos", 0, 7))
    b = PersonPath(world, real, 4, ("demos", 0, 7))
    c = PersonPath(world, real, 4, ("demos", 0, 8))
    assert a.jpeg(2, s, "waist") == b.jpeg(2, s, "waist")  # same key, same bytes
    assert a.jpeg(2, s, "waist") != c.jpeg(2, s, "waist")  # another episode, another frame
    assert a.jpeg(2, s, "waist") != a.jpeg(3, s, "waist")  # another step, new noise and offset
    other_seed = PersonPath(world, dataclasses.replace(real, seed=1), 4, ("demos", 0, 7))
    assert other_seed.jpeg(2, s, "waist") != a.jpeg(2, s, "waist")
    exact = world.render(s, "waist").astype(float)
    got = decode_jpeg(a.jpeg(2, s, "waist")).astype(float)
    assert 1.0 < np.abs(got - exact).mean() < 60.0  # changed, but still the same place
    assert a.pose(2, s) != world.pose(s)  # the person is off the lattice


def test_each_knob_alone_changes_what_it_names(world) -> None:
    s = world.states()[200]
    base = world.render(s, "robot").astype(float)

    def robot_frame(r: Realism) -> np.ndarray:
        body = RobotBody(world, r, ("k",))
        body.reset(s)
        return decode_jpeg(body.jpeg()).astype(float)

    for knob in (
        "noise=8",
        "gain=0.3",
        "white_balance=0.2",
        "jpeg_min=70,jpeg_max=70",
        "light_azimuth=60",
        "light_level=0.4",
    ):
        assert np.abs(robot_frame(parse_realism("exact," + knob)) - base).mean() > 0.3, knob
    # slips: about the knob's share of moves do nothing, and a slipped move is not reported blocked
    free = {(q.ix, q.iy, q.ih) for q in world.states()}
    spin = next(q for q in world.states() if all((q.ix, q.iy, h) in free for h in range(world.lattice.n_headings)))
    body = RobotBody(world, parse_realism("exact,slip=0.3"), ("slips",))
    body.reset(spin)
    blocked = [body.move(Action.LEFT) for _ in range(200)]
    assert not any(blocked) and 35 <= body.slips <= 85
    # turn errors leave the heading off the lattice, the state the nearest lattice state
    body = RobotBody(world, parse_realism("exact,turn_error=5"), ("turns",))
    body.reset(s)
    body.move(Action.LEFT)
    assert abs(body.pose[2] - world.pose(body.state)[2]) > 1e-4
    assert world.nearest_state(*body.pose) == body.state


def test_a_knob_touches_only_what_it_names(world) -> None:
    s = world.states()[80]
    goal_only = parse_realism("exact,goal_jpeg=75")
    assert goal_only.robot_exact and goal_only.person_exact and not goal_only.is_exact
    body = RobotBody(world, goal_only, ("g",))
    body.reset(s)
    assert body.jpeg() == world.jpeg(s, "robot")  # the robot is the sim's
    photo = goal_photo(world, goal_only, s, "chest", (1,))
    assert photo != world.jpeg(s, "chest")  # the goal photo is re-saved ...
    exact = world.render(s, "chest").astype(float)
    assert 0.5 < np.abs(decode_jpeg(photo).astype(float) - exact).mean() < 10  # ... a few grey levels off
    person_only = parse_realism("exact,person_offset=0.05")
    assert person_only.robot_exact and not person_only.person_exact


def test_collectors_record_the_realism_and_eval_reports_both_verdicts(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demos"
    assert (
        main(
            [
                "sim",
                "demos",
                "--world",
                "navworld",
                "-n",
                "2",
                "--steps",
                "4",
                "--image-size",
                "32",
                "--no-disk-cache",
                "--realism",
                "real,seed=5",
                "-o",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    logs = sorted(out.glob("*.mcap"))
    with LogReader(logs[0]) as r:
        meta = r.metadata
    assert meta is not None and meta.extra["realism"] == "real,seed=5"
    assert realism_of(meta.extra) == parse_realism("real,seed=5")
    steps = read_steps(logs[0])
    poses = np.array([s.pose for s in steps])
    w = make_world("navworld", seed=0, image_size=32, disk_cache=False)
    lattice = np.array([w.pose(w.nearest_state(*p)) for p in poses])
    assert np.abs(poses[:, :2] - lattice[:, :2]).max() > 1e-3  # recorded where the person stood
    capsys.readouterr()
    assert main(["sim", "info", "--world", "navworld", "--realism", "real", "--no-disk-cache"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["realism"]["spec"] == "real" and info["realism"]["slip"] == PROFILES["real"].slip
    assert "0.2 m" in info["success"] and "goal photo was taken" in info["success"]
    assert info["success_radii_m"] == [0.1, 0.15, 0.2, 0.3]
    env = NavEnv(w, "real", end_at_goal=False)
    start, goal = w.sample_task(np.random.default_rng(0), 2)
    env.reset(start, goal, key=(1,))
    assert env.goal_jpeg == env.goal_jpeg and env.goal_jpeg != w.jpeg(goal, "chest")
    w.close()


def test_the_goal_is_where_the_photo_was_taken_and_the_radius_is_strict(world) -> None:
    """The photo-pose protocol: the goal is the person's true pose; a pose just inside one step and half
    a turn of it is at the goal, one just outside is not; `exact` keeps the goal state."""
    start, goal = world.sample_task(np.random.default_rng(3), 2)
    real = parse_realism("real")
    photo = goal_photo_pose(world, real, goal, (7,))
    gx, gy, gyaw = world.pose(goal)
    assert 1e-4 < np.hypot(photo[0] - gx, photo[1] - gy) < 0.2  # the person stood off the cell
    assert goal_photo_pose(world, parse_realism("exact"), goal, (7,)) == world.pose(goal)
    half = np.radians(world.turn_deg) / 2
    cases = ((0.199, 0.0, True), (0.201, 0.0, False), (0.0, half - 1e-3, True), (0.0, half + 1e-6, False))
    for dist, dyaw, inside in cases:
        pose = (photo[0] + dist, photo[1], photo[2] + dyaw)
        assert pose_at_goal(pose, photo, radius_m=world.step_m, half_turn_rad=half) is inside, (dist, dyaw)
    env = NavEnv(world, "real", end_at_goal=False)
    env.reset(start, goal, key=(7,))
    assert env.goal_pose == photo  # the env's goal is the same photo's pose
    env.body.pose = (photo[0] + 0.15, photo[1], photo[2])  # place the robot by hand: inside 0.2, outside 0.1
    assert env.at_goal() and not env.at_goal(radius_m=0.1)
    env.body.pose = (photo[0], photo[1] - 0.25, photo[2])
    assert not env.at_goal() and env.at_goal(radius_m=0.3)
    env.body.pose = (photo[0], photo[1], photo[2] + half + 0.01)
    assert not env.at_goal(radius_m=0.3)  # heading half a turn off fails at any radius
    ex = NavEnv(world, "exact", end_at_goal=False)
    ex.reset(start, goal)
    assert not ex.at_goal() and ex.goal_pose == world.pose(goal)
