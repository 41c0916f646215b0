"""Bridges checked by views (learning/nav/mapping/map_verify.py), on real OfficeWorld renders: a dead-end
stretch placed facing backwards by one wrong turn label is put back where its pictures fit."""

from __future__ import annotations

import numpy as np
import pytest

from legnav.learning.nav.features import PixelFeatures
from legnav.learning.nav.mapping.map_build import _place
from legnav.learning.nav.mapping.map_verify import BridgeVerifier, bridges
from legnav.learning.nav.odometry import Odometry
from legnav.learning.nav.mapping.stereo import stereo_depth
from legnav.learning.nav.view_model import CameraModel
from legnav.schemas import Action
from legnav.sim import make_world

RIG = {"waist": CameraModel(0.75, 5.0), "chest": CameraModel(1.25, 15.0), "head": CameraModel(1.60, 25.0)}


def test_bridges_of_a_multigraph():
    # 0-1-2 a triangle, 2-3 walked twice (one link), 3-4 once
    e = np.array([[0, 0, 1], [1, 0, 2], [2, 0, 0], [2, 0, 3], [3, 1, 2], [3, 0, 4]])
    links = {tuple(sorted((int(e[k, 0]), int(e[k, 2])))) for k in bridges(5, e)}
    assert links == {(2, 3), (3, 4)}


@pytest.fixture(scope="module")
def office():
    w = make_world("officeworld", image_size=64)
    yield w
    w.close()


def _walks(world):
    """A 3x3-cell block walked at all four headings (turns and steps: no bridges inside), and a
    dead end off it: a step out, a LEFT turn, two steps. Transitions (state, action, state)."""
    states = set(world.states())
    by_cell = {(s.ix, s.iy, s.ih): s for s in states}
    for s0 in sorted(states, key=lambda s: (s.ix, s.iy, s.ih)):
        if s0.ih != 0:
            continue
        cx, cy = s0.ix, s0.iy
        core = [by_cell.get((cx + dx, cy + dy, h)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) for h in range(4)]
        if any(c is None for c in core):
            continue
        moves = []
        for s in core:
            for a in (Action.LEFT, Action.FORWARD):
                t, blocked = world.move(s, a)
                if not blocked and t in core:
                    moves.append((s, a, t))
        chain, ok = [], True
        s = by_cell[(cx + 1, cy, 0)]
        for a in (Action.FORWARD, Action.LEFT, Action.FORWARD, Action.FORWARD):
            t, blocked = world.move(s, a)
            if blocked or t in core or any(t == c for _, _, c in chain):
                ok = False
                break
            chain.append((s, a, t))
            s = t
        if ok and len(moves) == 60:  # 36 turns, 24 steps: nothing blocked
            return core, moves, chain
    raise AssertionError("no open 3x3 block in OfficeWorld")


def test_a_wrong_turn_on_a_bridge_is_put_right_by_the_views(office):
    core, moves, chain = _walks(office)
    places = sorted(
        {s for s, _, _ in moves + chain} | {t for _, _, t in moves + chain}, key=lambda s: (s.ix, s.iy, s.ih)
    )
    idx = {s: i for i, s in enumerate(places)}
    fe, odo = PixelFeatures(32), Odometry.for_world("officeworld")
    imgs = [{c: office.render(s, c) for c in RIG} for s in places]
    depth = np.stack([stereo_depth(im, RIG, "waist") for im in imgs])
    colour = np.stack([im["waist"].reshape(-1, 3) for im in imgs])
    F = fe.encode(np.stack([im["waist"] for im in imgs]))
    true = np.array([(idx[s], int(a), idx[t]) for s, a, t in moves + chain])
    wrong = true.copy()
    turn = len(moves) + 1  # the dead end's LEFT, labelled RIGHT
    assert wrong[turn, 1] == int(Action.LEFT)
    wrong[turn, 1] = int(Action.RIGHT)

    def fits(coords, edges):  # how many transitions the poses agree with
        return sum(bool((odo.apply(coords[p][None], a)[0] == coords[q]).all()) for p, a, q in edges)

    def verified(labels):
        coords, placed, ok = _place(len(places), [(int(p), int(a), int(q), 1.0) for p, a, q in labels], odo)
        assert placed.all()
        edges = np.column_stack([labels, np.array(ok, np.int64)])
        v = BridgeVerifier(coords, edges, depth, colour, RIG["waist"], F, odo)
        return coords.copy(), v.run(), v

    before, after, v = verified(wrong)
    assert fits(before, true) == len(true) - 1  # the turn: the steps after it follow it
    assert fits(after, true) == len(true)
    assert [(int(k), a, b) for k, a, b in v.changed] == [(turn, int(Action.RIGHT), int(Action.LEFT))]
    # right labels stay as they are
    before, after, v = verified(true)
    assert np.array_equal(before, after) and not v.changed and v.checked >= 3
