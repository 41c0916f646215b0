"""Direct alignment against a keyframe with stereo depth (learning/nav/registration.py), on real
PyBullet renders: a view taken a few centimetres and degrees off a keyframe is placed back to
about a centimetre, by the same camera, by another human camera, and by the robot's own."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legnav.learning.nav.mapping.stereo import stereo_depth
from legnav.learning.nav.registration import Keyframe, compose, register, relative
from legnav.learning.nav.view_model import CameraModel
from legnav.sim import make_world
from legnav.sim.realism import Offset

RIG = {"waist": CameraModel(0.75, 5.0), "chest": CameraModel(1.25, 15.0), "head": CameraModel(1.60, 25.0)}
ROBOT = CameraModel(0.90, 10.0)


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", image_size=64, disk_cache=False)
    yield w
    w.close()


def test_compose_and_relative_are_inverse() -> None:
    base, rel = (1.0, -2.0, 2.5), (0.3, -0.1, 0.4)
    back = relative(base, compose(base, rel))
    assert np.allclose(back, rel)


@pytest.mark.parametrize("camera", ["waist", "chest", "robot"])
def test_a_known_offset_is_recovered(world, camera: str) -> None:
    rng = np.random.default_rng(1)
    states = world.states()
    errors = []
    for _ in range(8):
        s = states[int(rng.integers(len(states)))]
        pose = world.pose(s)
        imgs = {c: world.render_at(pose, c) for c in RIG}
        kf = Keyframe(imgs["waist"], stereo_depth(imgs, RIG, "waist"), RIG["waist"])
        o = Offset(0.04, -0.03, 3.0)
        view = world.render_at(pose, camera, offset=o)
        truth = relative(pose, (pose[0] + o.dx_m, pose[1] + o.dy_m, pose[2] + math.radians(o.dyaw_deg)))
        r = register(kf, view, ROBOT if camera == "robot" else RIG[camera])
        assert r is not None
        errors.append(
            (math.hypot(r.dx_m - truth[0], r.dy_m - truth[1]), abs(math.degrees(r.dyaw_rad - truth[2])), r.cost)
        )
    e = np.array(errors)
    good = (e[:, 0] < 0.03) & (e[:, 1] < 2.0)
    assert good.sum() >= 4, e  # 60-80 % within 3 cm and 2 deg from stereo depth (studies/RESULTS.md)
    assert ((e[:, 0] < 0.1) & (e[:, 1] < 3.0)).sum() >= 6, e  # and few far off: a step's radius is 0.2 m
    assert np.median(e[:, 0]) < 0.03


def test_a_view_of_somewhere_else_fits_worse(world) -> None:
    """The cost says no: a view one step and a turn away (from the keyframe's own pose) fits worse
    than the right one, so a caller can tell them apart."""
    s = world.states()[123]
    pose = world.pose(s)
    imgs = {c: world.render_at(pose, c) for c in RIG}
    kf = Keyframe(imgs["waist"], stereo_depth(imgs, RIG, "waist"), RIG["waist"])
    right = register(kf, world.render_at(pose, "robot", offset=Offset(0.02, 0.01, 1.0)), ROBOT)
    away = register(kf, world.render_at(pose, "robot", offset=Offset(0.0, 0.0, 60.0)), ROBOT)
    assert right is not None
    assert away is None or away.cost > right.cost or away.coverage < right.coverage
