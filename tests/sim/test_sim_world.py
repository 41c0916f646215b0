"""Worlds, collisions, rigs and renders: real PyBullet scenes at 64 x 64."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legnav.errors import UsageError
from legnav.schemas import Action, Role
from legnav.sim import State, make_world
from legnav.sim.collision import Footprint, free_mask
from legnav.sim.render import decode_jpeg
from legnav.sim.robot import laikago_footprint


@pytest.fixture(scope="module")
def nav():
    w = make_world("navworld", image_size=64, disk_cache=False)
    yield w
    w.close()


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def test_rig_brackets_the_robot_camera(nav) -> None:
    robot = nav.camera(nav.robot_camera)
    humans = [nav.camera(c) for c in nav.human_cameras]
    assert robot.role == Role.ROBOT and all(h.role == Role.HUMAN for h in humans)
    assert robot.height_m == pytest.approx(0.9)  # 30 cm above a 60 cm body
    heights, pitches = [h.height_m for h in humans], [h.pitch_deg for h in humans]
    assert min(heights) < robot.height_m < max(heights) and robot.height_m not in heights
    assert min(pitches) < robot.pitch_deg < max(pitches) and robot.pitch_deg not in pitches
    assert {c.width for c in nav.rig} == {64} and [c.name for c in nav.rig] == ["robot", "head", "chest", "waist"]
    with pytest.raises(UsageError, match="unknown camera 'nose'"):
        nav.camera("nose")


def test_robot_footprint_comes_from_the_laikago_urdf() -> None:
    f = laikago_footprint()
    assert 0.7 < f.front_m + f.back_m < 1.0 and 0.2 < f.half_width_m < 0.3


def test_moving_into_a_wall_is_blocked(nav) -> None:
    start = nav.states()[len(nav.states()) // 2]
    state, moves = start, 0
    while True:
        nxt, blocked = nav.move(state, Action.FORWARD)
        if blocked:
            break
        state, moves = nxt, moves + 1
        assert moves < 40, "walked 8 m forward in a 4 m room"
    assert nxt == state
    # Geometric check: one more 0.2 m step along the heading overlaps a solid.
    x, y, yaw = nav.pose(state)
    step = (x + 0.2 * math.cos(yaw), y + 0.2 * math.sin(yaw))
    assert not free_mask(np.array([step[0]]), np.array([step[1]]), yaw, laikago_footprint(), nav.layout.solids)[0]
    # Blocked moves in other directions exist as well (turning in a corner, backing into furniture).
    assert nav.lattice.blocked[:, 1].sum() > 0


def test_furniture_is_not_free_space(nav) -> None:
    solid = next(s for s in nav.layout.solids if s.blocks and s.name != "floor" and "wall" not in s.name)
    inside = nav.nearest_state(solid.center[0], solid.center[1], 0.0)
    assert not nav.is_free(inside)
    with pytest.raises(UsageError, match="not a free state"):
        nav.move(inside, Action.FORWARD)
    point = Footprint(0.01, 0.01, 0.01)
    assert not free_mask(np.array([solid.center[0]]), np.array([solid.center[1]]), 0.0, point, (solid,))[0]


def test_frames_differ_across_cameras_and_steps(nav) -> None:
    start, goal = nav.sample_task(np.random.default_rng(0), 3)
    views = {c: nav.render(start, c) for c in (nav.robot_camera, *nav.human_cameras)}
    for img in views.values():
        assert img.shape == (64, 64, 3) and img.dtype == np.uint8 and not img.flags.writeable
        assert img.std() > 5  # not a blank frame
    names = list(views)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            assert _diff(views[a], views[b]) > 2, (a, b)
    nxt, _ = nav.move(start, nav.shortest_path(start, goal)[0])
    assert _diff(nav.render(nxt, "chest"), views["chest"]) > 2


def test_render_is_the_cached_jpeg_and_renders_once(nav) -> None:
    s = nav.states()[7]
    before = nav.cache.stats()
    jpeg = nav.jpeg(s, "head")
    assert jpeg[:3] == b"\xff\xd8\xff"
    assert np.array_equal(nav.render(s, "head"), decode_jpeg(jpeg))
    assert nav.jpeg(s, "head") is jpeg
    after = nav.cache.stats()
    assert after["renders"] == before["renders"] + 1 and after["memory_hits"] >= before["memory_hits"] + 1
    raw = nav.render_raw(s, "head")
    jpeg_error = _diff(raw, nav.render(s, "head"))
    assert jpeg_error < 6 and jpeg_error < _diff(raw, nav.render(s, "chest")) / 2


def test_views_are_deterministic_and_the_disk_cache_serves_them(tmp_path) -> None:
    states = None
    first = make_world("navworld", image_size=64, cache_dir=tmp_path)
    try:
        states = first.states()[::997][:4]
        bytes1 = [first.jpeg(s, c) for s in states for c in ("robot", "waist")]
        assert first.cache.path is not None and first.cache.path.parent == tmp_path / "sim"
    finally:
        first.close()
    fresh = make_world("navworld", image_size=64, disk_cache=False)  # renders again, no cache
    cached = make_world("navworld", image_size=64, cache_dir=tmp_path)
    try:
        assert [fresh.jpeg(s, c) for s in states for c in ("robot", "waist")] == bytes1
        assert [cached.jpeg(s, c) for s in states for c in ("robot", "waist")] == bytes1
        assert cached.cache.stats()["disk_hits"] == len(bytes1) and cached.cache.stats()["renders"] == 0
        assert cached._ego is None  # no PyBullet scene was even built
    finally:
        fresh.close()
        cached.close()


def test_a_seed_changes_layout_and_textures() -> None:
    a, b, a2 = (make_world("navworld", seed=s, image_size=64, disk_cache=False) for s in (0, 1, 0))
    try:
        assert a.layout.digest() == a2.layout.digest() and a.fingerprint == a2.fingerprint
        assert a.layout.digest() != b.layout.digest()
        assert dict(a.layout.textures) != dict(b.layout.textures)
        common = [s for s in a.states()[::50] if b.is_free(s)][:6]
        assert common
        assert max(_diff(a.render(s, "chest"), b.render(s, "chest")) for s in common) > 5
        assert a.states() != b.states()
    finally:
        for w in (a, b, a2):
            w.close()


def test_officeworld_is_larger_richer_and_turns_90() -> None:
    nav, office = (make_world(n, image_size=64, disk_cache=False) for n in ("navworld", "officeworld"))
    try:
        assert office.turn_deg == 90 and office.lattice.n_headings == 4

        def area(w):
            return (w.layout.bounds[2] - w.layout.bounds[0]) * (w.layout.bounds[3] - w.layout.bounds[1])

        assert area(office) > 3 * area(nav)
        assert len(office.layout.textures) > len(nav.layout.textures)
        assert len(office.layout.solids) > 3 * len(nav.layout.solids)
        kinds = {spec.kind for _, spec in office.layout.textures}
        assert {"books", "carpet", "brick", "poster", "wood"} <= kinds
        positions = {(s.ix, s.iy) for s in office.states()}
        xs = [office.pose(State(ix, iy, 0))[0] for ix, iy in positions]
        ys = [office.pose(State(ix, iy, 0))[1] for ix, iy in positions]
        assert max(xs) - min(xs) > 8 and max(ys) - min(ys) > 5  # the rooms are reachable, not just the corridor
        s = office.states()[0]
        assert office.render(s, "robot").std() > 5
    finally:
        nav.close()
        office.close()


def test_the_laikago_is_visible_to_other_cameras_only(nav) -> None:
    from legnav.sim.snapshot import overview_view

    s = nav.states()[len(nav.states()) // 2]
    view = overview_view(nav, s)
    with_robot = nav.render_external(view, 96, robot=s)
    without = nav.render_external(view, 96, robot=None)
    assert _diff(with_robot, without) > 0.5
    # Both scenes draw the same layout: the robot camera's view from the overview
    # scene (robot hidden) equals the ego scene's below the ceiling (left out there).
    for t in nav.states()[::1300]:
        ego = nav.render_raw(t, "robot")
        hidden = nav.render_external(nav.view(t, "robot"), 64, robot=None)
        assert np.array_equal(ego[40:], hidden[40:])
    top, to_px = nav.top_down(128, robot=s)
    empty, _ = nav.top_down(128, robot=None)
    col, row = to_px(*nav.pose(s)[:2])
    patch = (slice(max(0, row - 6), row + 6), slice(max(0, col - 6), col + 6))
    assert _diff(top[patch], empty[patch]) > 10  # the robot is drawn where the state is
    assert nav.overview_scene().robot is not None and nav._ego is not None and nav._ego.robot is None


def test_bad_arguments_raise_usage_errors() -> None:
    with pytest.raises(UsageError, match="--world must be one of navworld, officeworld"):
        make_world("moonbase")
    with pytest.raises(UsageError, match="--image-size"):
        make_world("navworld", image_size=3)
    with pytest.raises(UsageError, match="--renderer"):
        make_world("navworld", renderer="raytrace")
    with pytest.raises(UsageError, match="--world-seed"):
        make_world("navworld", seed=-1)


@pytest.mark.slow
def test_egl_renderer_draws_the_same_world(tmp_path) -> None:
    """The EGL (hardware GL) path, in a subprocess since a GL driver can crash the process."""
    import importlib.util
    import json
    import subprocess
    import sys

    if importlib.util.find_spec("eglRenderer") is None:  # as `pybullet_session.load_egl` looks it up
        pytest.skip("this pybullet build has no EGL plugin")
    code = (
        "import json, numpy as np\n"
        "from legnav.sim import make_world\n"
        "t = make_world('navworld', image_size=64, disk_cache=False)\n"
        "e = make_world('navworld', image_size=64, disk_cache=False, renderer='egl')\n"
        "s = t.states()[::900]\n"
        "a = [t.render_raw(x, 'chest').astype(int) for x in s]\n"
        "b = [e.render_raw(x, 'chest').astype(int) for x in s]\n"
        "same = [float(np.abs(x - y).mean()) for x, y in zip(a, b)]\n"
        "other = [float(np.abs(a[0] - y).mean()) for y in b[1:]]\n"
        "print(json.dumps({'same': same, 'other': other, 'fp': t.fingerprint != e.fingerprint}))\n"
        "t.close(); e.close()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    if out.returncode != 0 and ("EGL" in out.stderr or out.returncode < 0):
        pytest.skip(f"no usable EGL driver here (exit {out.returncode})")
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("\n") == 1, out.stdout  # the plugin's chatter stays off stdout
    r = json.loads(out.stdout)
    assert r["fp"]  # cached apart from TinyRenderer's views
    # Different shading, same world: each EGL view is closer to its TinyRenderer twin than to other views.
    assert max(r["same"]) < min(r["other"])
