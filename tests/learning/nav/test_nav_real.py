"""The map chain under the realism layer: a map builds from `real` logs and the robot localises on it."""

from __future__ import annotations

import numpy as np
import pytest

from legnav.learning.data.datasets import StepTable
from legnav.learning.nav.mapping.map_build import MAP_FRAME_SIZE, build_place_map
from legnav.learning.nav.map_policy import MapPolicy, MapPolicyConfig
from legnav.schemas import Source
from legnav.sim import NavEnv, make_world
from legnav.sim.collect import collect_demos
from legnav.sim.realism import PROFILES


@pytest.fixture(scope="module")
def real_map(tmp_path_factory: pytest.TempPathFactory):
    """A map of 120 `real` demonstrations of 20 steps in NavWorld (expert labels: this tests the
    places and the localisation, not the IDM)."""
    root = tmp_path_factory.mktemp("navreal")
    world = make_world("navworld", image_size=64, disk_cache=False)
    try:
        collect_demos(world, root / "human", n=120, steps=20, seed=5, progress=False, realism=PROFILES["real"])
    finally:
        world.close()
    table = StepTable.load([root / "human"], size=MAP_FRAME_SIZE, progress=False)
    return build_place_map(table, world="navworld", labels=(Source.EXPERT,), view_model=False)


def _frame_errors(pmap, world) -> np.ndarray:
    """Per place, the Chebyshev cell error of its pose against the person's nearest lattice state
    under the transform most places agree on (diagnostics: the build read no pose)."""
    true = np.array([[s.ix, s.iy, s.ih] for s in (world.nearest_state(*p) for p in pmap.true_poses)])
    n = world.lattice.n_headings
    best = None
    for k in range(0, n, n // 4):  # the lattice's rigid rotations
        a = 2 * np.pi * k / n
        R = np.array([[round(np.cos(a)), -round(np.sin(a))], [round(np.sin(a)), round(np.cos(a))]])
        d = pmap.coords[:, :2] - true[:, :2] @ R.T
        same_heading = (pmap.coords[:, 2] - true[:, 2]) % n == k
        if not same_heading.any():
            continue
        vals, counts = np.unique(d[same_heading], axis=0, return_counts=True)
        off = vals[np.argmax(counts)]
        err = np.where(same_heading, np.abs(d - off).max(axis=1), 99)
        if best is None or (err <= 1).sum() > (best <= 1).sum():
            best = err
    assert best is not None
    return best


def test_a_map_builds_from_real_logs_by_appearance(real_map) -> None:
    pmap = real_map
    assert pmap.info["places_by"] == "appearance"  # no two real views are identical
    assert pmap.info["links"] > 0 and pmap.info["steps_placed"] >= 0.9 * pmap.info["steps"]
    world = make_world("navworld", image_size=64, disk_cache=False)
    try:
        err = _frame_errors(pmap, world)
    finally:
        world.close()
    # one rigid frame for most of the map, places within a cell of where the person stood (72 % on
    # 2026-12-23; a random placement puts almost none there)
    assert (err <= 1).mean() >= 0.6, np.bincount(np.minimum(err, 5))


def test_the_robot_localises_on_a_real_map(real_map) -> None:
    """Step 0 under `real`: the goal photo and the robot's first view put the belief's best pose within
    a cell of the truth far more often than chance among the map's poses."""
    pmap = real_map
    policy = MapPolicy(pmap, MapPolicyConfig(use_view_model=False))
    world = make_world("navworld", image_size=64, disk_cache=False)
    env = NavEnv(world, "real", end_at_goal=False)
    try:
        from legnav.learning.nav.mapping.map_frame import world_frame

        frame = world_frame(pmap, world)
        mapped = [tuple(c) for c in pmap.coords.tolist()]
        rng = np.random.default_rng(3)
        near = 0
        tasks = 12
        for i in range(tasks):
            q = mapped[int(rng.integers(len(mapped)))]
            start = world.nearest_state(*world.pose(type(world.states()[0])(*frame.to_world(q))))
            if not world.is_free(start):
                continue
            goal = world.states()[int(rng.integers(len(world.states())))]
            obs = env.reset(start, goal, key=("loc", i))
            policy.set_goal(env.goal_image)
            policy.act(obs)
            best = policy.grid.poses[policy.filter.best()]
            truth = np.array(frame.to_map(start))
            near += int(best[2] == truth[2] and np.abs(best[:2] - truth[:2]).max() <= 1)
    finally:
        world.close()
    # a random pose is within a cell at the right heading ~0.05 % of the time; 3 of 12 on
    # 2026-12-23 (this small map, no view model; the 500-demonstration map with one: 8 of 12)
    assert near >= 2, f"{near} of {tasks} starts localised within a cell"
