"""The last metre in continuous poses (learning/nav/arrival.py): the stop decision and its one-move
servo, the choice among keyframes' fits, and the goal photo and the robot's view placed against
the same keyframes, on real PyBullet renders under the `real` realism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legnav.learning.nav.arrival import ApproachConfig, GoalFix, GoalOffset, approach_move
from legnav.learning.nav.mapping.stereo import stereo_depth
from legnav.learning.nav.odometry import MOVES, Odometry
from legnav.learning.nav.place_map import PlaceMap
from legnav.learning.nav.view_model import CameraModel
from legnav.schemas import Action
from legnav.sim import NavEnv, State, make_world
from legnav.sim.realism import Offset

CFG = ApproachConfig()
TURN = math.radians(30)
RIG = {
    "waist": CameraModel(0.75, 5.0, 75.0),
    "chest": CameraModel(1.25, 15.0, 75.0),
    "head": CameraModel(1.6, 25.0, 75.0),
}
ROBOT = CameraModel(0.9, 10.0, 75.0)


ODO = Odometry.for_world("navworld")


def _move(goal: tuple[float, float, float], yaw_map: float = 0.0) -> Action | None:
    inside, k = approach_move(goal, odometry=ODO, cfg=CFG, yaw_map=yaw_map)
    assert not inside
    return MOVES[k] if k is not None else None


def test_the_stop_decision_and_the_move_that_gets_there() -> None:
    assert approach_move((0.05, -0.04, 0.1), odometry=ODO, cfg=CFG) == (True, None)
    assert approach_move((0.16, 0.0, 0.0), odometry=ODO, cfg=CFG)[0] is False  # outside 0.15 m
    assert approach_move((0.0, 0.0, 0.25), odometry=ODO, cfg=CFG)[0] is False  # 14 deg: past 0.85 x 15
    assert _move((0.21, 0.02, 0.0)) == Action.FORWARD
    assert _move((-0.19, 0.0, 0.05)) == Action.BACKWARD
    assert _move((0.0, 0.03, TURN)) == Action.LEFT  # the goal faces a turn to the left: LEFT
    assert _move((0.0, 0.0, -TURN)) == Action.RIGHT
    assert _move((0.42, 0.0, 0.0)) == Action.FORWARD  # two steps ahead: the shortest sequence starts forward
    assert _move((5.0, 3.0, 0.0)) is None  # beyond plan_moves: the map's plan goes on
    inside, k = approach_move((0.21, 0.0, 0.0), odometry=ODO, cfg=CFG, blocked={0})
    assert not inside and k != 0  # a move found blocked here does not start the sequence
    # facing 30 deg in the map frame a step moves (2, 1) cells, 26.6 deg: 3.4 deg right of straight ahead,
    # so a goal 0.22 m ahead and 1.3 cm to the right is one FORWARD
    assert _move((0.22, -0.013, 0.0), yaw_map=TURN) == Action.FORWARD
    assert approach_move((0.224, 0.0, 0.0), odometry=ODO, cfg=CFG, yaw_map=TURN)[1] == 0


def _offset(x: float, y: float, yaw: float, place: int, cost: float = 1e-3) -> tuple[float, GoalOffset]:
    return cost, GoalOffset(x, y, yaw, place, cost)


class _Fix(GoalFix):
    def __init__(self) -> None:  # decide() needs only the config
        self.cfg = CFG


def test_fits_are_taken_where_another_agrees() -> None:
    fix = _Fix()
    a, b = _offset(0.10, 0.0, 0.0, 1), _offset(0.12, 0.01, 0.02, 2, 1.2e-3)
    got = fix.decide([a, b])
    assert got is not None and got.keyframe == 1 and got.support == 1
    far = _offset(-0.6, 0.5, 0.0, 3, 0.9e-3)
    assert fix.decide([far, a]) is None  # two keyframes disagree and nothing else speaks: no offset
    got = fix.decide([far, a], track=(0.11, 0.0, 0.0))
    assert got is not None and got.keyframe == 1  # the carried offset agrees with one of them
    assert fix.decide([_offset(0.1, 0.0, 0.0, 1, 1e-3)]) is not None  # alone and a good fit
    assert fix.decide([_offset(0.1, 0.0, 0.0, 1, 5e-3)]) is None  # alone and a poor one
    assert fix.decide([]) is None


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", image_size=64, disk_cache=False)
    yield w
    w.close()


def _keyframe_map(world, goal) -> PlaceMap:
    """A map of the goal's cell and its neighbours at the goal's heading, each a keyframe with depth from
    the human rig's stereo (exact renders: what a map build keeps), in the world's own lattice frame."""
    cells = [State(goal.ix + dx, goal.iy + dy, goal.ih) for dx, dy in ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))]
    states = [s for s in cells if world.is_free(s)]
    coords, depth, colour = [], [], []
    for s in states:
        imgs = {c: world.render(s, c) for c in RIG}
        coords.append((s.ix, s.iy, s.ih))
        depth.append(stereo_depth(imgs, RIG, "waist").astype(np.float16))
        colour.append(imgs["waist"].reshape(-1, 3))
    P = len(coords)
    models = {name: [m.height_m, m.pitch_deg, m.fov_deg] for name, m in RIG.items()}
    return PlaceMap(
        world="navworld",
        cameras=list(RIG),
        coords=np.array(coords, np.int64),
        features=np.zeros((P, len(RIG), 3), np.float32),
        has_view=np.ones((P, len(RIG)), bool),
        edges=np.zeros((0, 4), np.int64),
        info={"camera_models": models, "view_reference": "waist"},
        depth=np.array(depth),
        colour=np.array(colour),
    )


def test_the_goal_photo_and_the_robot_meet_on_the_same_keyframes(world) -> None:
    """Under `real` (another device and light for the goal photo, its person off the lattice), the robot
    standing where the photo was taken is told to stop; one step short, to step forward; half a metre to the
    side, neither."""
    rng = np.random.default_rng(4)
    states = world.states()
    env = NavEnv(world, "real", end_at_goal=False)
    outcomes = []
    for trial in range(4):
        goal = states[int(rng.integers(len(states)))]
        start = goal
        env.reset(start, goal, goal_camera="chest", key=("arrival", trial))
        pmap = _keyframe_map(world, goal)
        fix = GoalFix(pmap, CFG)
        fix.set_goal(env.goal_image, [pmap.coords[0]])
        if not fix.goal:
            outcomes.append("no goal fit")
            continue
        gx, gy, gyaw = env.goal_pose
        lattice = world.pose(goal)  # the map frame here is the world's lattice frame: offset the render by hand
        seen = {}
        for name, (dx, dy) in {"there": (0.0, 0.0), "short": (-0.2, 0.0), "aside": (0.0, 0.5)}.items():
            c, s = math.cos(gyaw), math.sin(gyaw)
            pose = (gx + c * dx - s * dy, gy + s * dx + c * dy, gyaw)
            o = Offset(pose[0] - lattice[0], pose[1] - lattice[1], math.degrees(pose[2] - lattice[2]))
            view = world.render_at(lattice, "robot", offset=o)
            g = fix.goal_pose()
            assert g is not None
            # the policy's guesses: where the belief has the robot (here, the right cell) and the goal itself
            belief = (round(g[0] + c * dx - s * dy, 1), round(g[1] + s * dx + c * dy, 1), g[2])
            found = fix.offsets(view, ROBOT, [belief, g] if name != "there" else [g])
            best = fix.decide(found)
            if best is None:
                seen[name] = None
                continue
            seen[name] = approach_move((best.x_m, best.y_m, best.yaw_rad), odometry=ODO, cfg=CFG, yaw_map=best.yaw_map)
        outcomes.append(seen)
    good = [o for o in outcomes if isinstance(o, dict)]
    assert len(good) >= 3, outcomes
    assert sum(o["there"] == (True, None) for o in good) >= len(good) - 1, outcomes
    for name in ("short", "aside"):  # never a stop a step short or half a metre to the side
        assert all(o[name] is None or o[name][0] is False for o in good), outcomes
    assert sum(o["short"] == (False, 0) for o in good) >= len(good) // 2, outcomes  # MOVES[0] is FORWARD
