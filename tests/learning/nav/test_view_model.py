"""The view model (learning/nav/view_model.py) on real PyBullet renders: depth from the human
rig's three cameras predicts what the robot's own camera sees, at the place and one move away."""

from __future__ import annotations

import numpy as np
import pytest

from legnav.learning.nav.features import PixelFeatures
from legnav.learning.nav.odometry import Odometry
from legnav.learning.nav.mapping.stereo import stereo_depth
from legnav.learning.nav.view_model import CameraModel, ViewModel
from legnav.schemas import Action
from legnav.sim import make_world

RIG = {"waist": CameraModel(0.75, 5.0), "chest": CameraModel(1.25, 15.0), "head": CameraModel(1.60, 25.0)}
ROBOT = CameraModel(0.90, 10.0)


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", image_size=64)
    yield w
    w.close()


def _lattice(world, state) -> np.ndarray:
    return np.array([state.ix, state.iy, state.ih])


def _place(world, state) -> tuple[np.ndarray, np.ndarray]:
    imgs = {c: world.render(state, c) for c in RIG}
    return stereo_depth(imgs, RIG, "waist"), imgs["waist"].reshape(-1, 3)


def test_depth_renders_the_robot_view_better_than_the_human_view_and_one_move_away(world):
    fe = PixelFeatures(32)
    odo = Odometry.for_world("navworld")
    rng = np.random.default_rng(0)
    states = world.states()
    own, plain, moved, other = [], [], [], []
    for _ in range(12):
        s = states[int(rng.integers(len(states)))]
        q, blocked = world.move(s, Action.LEFT)  # q: the place the robot's pose s turns into
        depth, colour = _place(world, q)
        assert depth.shape == (64 * 64,) and 0.2 < depth.min() and depth.max() <= 25.1
        # the lattice pose is the map frame here (cells of the world's own grid)
        vm = ViewModel(np.stack([_lattice(world, q)]), depth[None], colour[None], RIG["waist"], odo)
        robot_q = fe.encode(world.render(q, "robot"))[0]
        robot_s = fe.encode(world.render(s, "robot"))[0]
        f_q = vm.feature(_lattice(world, q), vm.cloud([0]), ROBOT, 32)
        f_s = vm.feature(_lattice(world, s), vm.cloud([0]), ROBOT, 32)
        assert f_q is not None and f_s is not None
        own.append(float(f_q @ robot_q))
        plain.append(float(fe.encode(world.render(q, "waist"))[0] @ robot_q))
        moved.append(float(f_s @ robot_s))
        far = states[int(rng.integers(len(states)))]
        other.append(float(f_s @ fe.encode(world.render(far, "robot"))[0]))
    assert np.mean(own) > np.mean(plain) + 0.05  # the robot's camera sits lower and pitched: rendering it helps
    assert np.mean(moved) > 0.6 and np.mean(moved) > np.mean(other) + 0.3  # a pose no view was taken at
