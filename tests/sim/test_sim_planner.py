"""The planner against searches that share none of its code: exhaustive action
sequences (brute force) and a textbook heap Dijkstra over `world.move`."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from legnav.errors import UsageError
from legnav.schemas import Action
from legnav.sim import State, World, make_world
from legnav.sim.scene import Layout, box, on_floor
from legnav.sim.textures import TextureSpec

MOVES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT, Action.STAY)


def tiny_layout(turn_deg: float = 30.0, cell_m: float = 0.1) -> Layout:
    """A 2.2 x 1.8 m room with a pillar: a few hundred states."""
    hx, hy, z = 1.1, 0.9, 1.5
    tex = (
        ("wall", TextureSpec("checker", ((200, 60, 60), (240, 240, 240)), count=4)),
        ("floor", TextureSpec("solid", ((120, 120, 120),))),
    )
    solids = (
        box("floor", (0, 0, -0.01), (hx, hy, 0.01), "floor", blocks=False),
        box("e", (hx + 0.05, 0, z / 2), (0.05, hy + 0.1, z / 2), "wall"),
        box("w", (-hx - 0.05, 0, z / 2), (0.05, hy + 0.1, z / 2), "wall"),
        box("n", (0, hy + 0.05, z / 2), (hx + 0.1, 0.05, z / 2), "wall"),
        box("s", (0, -hy - 0.05, z / 2), (hx + 0.1, 0.05, z / 2), "wall"),
        on_floor("pillar", 0.35, 0.2, 0.1, 0.1, z, "wall"),
    )
    return Layout("tiny", 0, (-hx, -hy, hx, hy), cell_m, turn_deg, solids, tex)


@pytest.fixture(scope="module")
def tiny() -> World:
    w = World(tiny_layout(), image_size=32, disk_cache=False)
    yield w
    w.close()


@pytest.fixture(scope="module")
def nav() -> World:
    w = make_world("navworld", image_size=64, disk_cache=False)
    yield w
    w.close()


def brute_force(world: World, start: State, depth: int) -> dict[State, int]:
    """Shortest length of any action sequence (up to `depth`) reaching each state."""
    best: dict[State, int] = {start: 0}

    def walk(state: State, k: int) -> None:
        if k == depth:
            return
        for a in MOVES:
            nxt, _ = world.move(state, a)
            if best.get(nxt, math.inf) > k + 1:
                best[nxt] = k + 1
            walk(nxt, k + 1)

    walk(start, 0)
    return best


def heap_dijkstra(world: World, start: State) -> dict[State, int]:
    dist = {start: 0}
    heap = [(0, start)]
    while heap:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        for a in MOVES:
            t, _ = world.move(s, a)
            if d + 1 < dist.get(t, math.inf):
                dist[t] = d + 1
                heapq.heappush(heap, (d + 1, t))
    return dist


def test_distances_match_brute_force_on_a_small_world(tiny: World) -> None:
    assert 100 < len(tiny.states()) < 2000
    rng = np.random.default_rng(0)
    for i in rng.choice(len(tiny.states()), size=2, replace=False):
        start = tiny.states()[int(i)]
        planned = tiny.distances_from(start)
        exhaustive = brute_force(tiny, start, depth=6)
        assert exhaustive == {s: d for s, d in planned.items() if d <= 6}
        assert planned == heap_dijkstra(tiny, start)  # every distance, not just the near ones
        assert max(planned.values()) > 6  # the exhaustive search did not see everything


def test_distances_match_brute_force_on_navworld_and_officeworld(nav: World) -> None:
    start = nav.states()[len(nav.states()) // 3]
    planned = nav.distances_from(start)
    assert brute_force(nav, start, depth=5) == {s: d for s, d in planned.items() if d <= 5}
    assert planned == heap_dijkstra(nav, start)
    assert len(planned) == len(nav.states())  # one connected component
    office = make_world("officeworld", image_size=64, disk_cache=False)
    try:
        s = office.states()[100]
        assert office.distances_from(s) == heap_dijkstra(office, s)
    finally:
        office.close()


def test_shortest_paths_are_optimal_and_free(nav: World) -> None:
    rng = np.random.default_rng(1)
    for distance in (1, 4, 10, 20):
        start, goal = nav.sample_task(rng, distance)
        assert nav.distance(start, goal) == distance
        assert nav.distances_from(start)[goal] == distance
        path = nav.shortest_path(start, goal)
        assert len(path) == distance and Action.STAY not in path
        state = start
        for a in path:
            state, blocked = nav.move(state, a)
            assert not blocked
        assert state == goal
    assert nav.shortest_path(start, start) == []


def test_sample_task_is_seeded_and_rejects_impossible_distances(nav: World) -> None:
    a = [nav.sample_task(np.random.default_rng(5), 7) for _ in range(2)]
    assert a[0] == a[1]
    assert nav.sample_task(np.random.default_rng(6), 7) != a[0]
    with pytest.raises(UsageError, match="no start and goal 500 steps apart") as e:
        nav.sample_task(np.random.default_rng(0), 500)
    assert "--steps" not in str(e.value)  # the caller names its own flag (sim demos --steps, eval --distance)


def test_moves_are_reversible_and_stay_stays(nav: World) -> None:
    lat = nav.lattice
    fwd, back, left, right, stay = (lat.next[:, k] for k in range(5))
    ok = ~lat.blocked[:, 0]
    assert (back[fwd[ok]] == np.flatnonzero(ok)).all()  # FORWARD then BACKWARD comes back
    ok = ~lat.blocked[:, 2]
    assert (right[left[ok]] == np.flatnonzero(ok)).all()  # LEFT then RIGHT too
    assert lat.blocked[:, 2].any() and lat.blocked[:, 0].any()  # some turns and moves hit something
    assert (stay == np.arange(len(lat))).all() and not lat.blocked[:, 4].any()
    s = nav.states()[0]
    assert nav.move(s, Action.STAY) == (s, False)


def test_lattice_geometry(nav: World) -> None:
    assert nav.turn_deg == 30 and nav.step_m == 0.2 and nav.lattice.n_headings == 12
    s = next(
        s for s in nav.states() if s.ih == 1 and not nav.move(s, Action.FORWARD)[1] and not nav.move(s, Action.LEFT)[1]
    )
    (x0, y0, yaw0), (x1, y1, yaw1) = nav.pose(s), nav.pose(nav.move(s, Action.FORWARD)[0])
    assert yaw0 == yaw1 == pytest.approx(math.radians(30))
    assert 0.2 <= math.hypot(x1 - x0, y1 - y0) <= 0.23  # diagonal snapped to the 0.1 m lattice
    left, _ = nav.move(s, Action.LEFT)
    assert nav.pose(left)[2] == pytest.approx(math.radians(60))
    assert nav.nearest_state(*nav.pose(s)) == s
