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


def _wall_place(depth_m: float, colour: int) -> tuple[np.ndarray, np.ndarray]:
    """A place whose reference camera sees a flat wall `depth_m` ahead, all one grey."""
    return np.full((1, 64 * 64), depth_m, np.float16), np.full((1, 64 * 64, 3), colour, np.uint8)


def test_the_nearest_of_two_places_hides_the_farther():
    """Two places at one pose, a wall at 2 m (grey 200) and one at 6 m (grey 50): rendered from that
    pose the near wall covers the far one, whichever place comes first in the cloud."""
    odo = Odometry.for_world("navworld")
    (d1, c1), (d2, c2) = _wall_place(2.0, 200), _wall_place(6.0, 50)
    coords = np.zeros((2, 3), np.int64)
    vm = ViewModel(coords, np.concatenate([d1, d2]), np.concatenate([c1, c2]), RIG["waist"], odo)
    for order in ([0, 1], [1, 0]):
        img, mask = vm.render(coords[0], vm.cloud(order), RIG["waist"], 64)
        assert mask.mean() > 0.9
        assert np.allclose(img[mask], 200.0)


def test_a_moved_place_renders_from_its_new_pose():
    """The bridge check moves places in the coordinates a ViewModel reads: the points it keeps
    for a place follow it, so the render equals a fresh model's at the new pose."""
    odo = Odometry.for_world("navworld")
    rng = np.random.default_rng(0)
    depth = rng.uniform(1.0, 8.0, (1, 64 * 64)).astype(np.float16)
    colour = rng.integers(0, 255, (1, 64 * 64, 3), dtype=np.uint8)
    coords = np.array([[0, 0, 0]], np.int64)
    vm = ViewModel(coords, depth, colour, RIG["waist"], odo)
    view = np.array([1, 0, 0])
    before, _ = vm.render(view, vm.cloud([0]), RIG["waist"], 64)
    coords[0] = [0, 1, 1]  # moved in place, as map_verify moves a part
    after, _ = vm.render(view, vm.cloud([0]), RIG["waist"], 64)
    fresh = ViewModel(coords.copy(), depth, colour, RIG["waist"], odo)
    expected, _ = fresh.render(view, fresh.cloud([0]), RIG["waist"], 64)
    assert not np.array_equal(before, after)
    assert np.array_equal(after, expected)
