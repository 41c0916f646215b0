"""The robot's lattice odometry: `neighbours`, the loop-friendly form, is `apply` of each move."""

from __future__ import annotations

import numpy as np
import pytest

from legnav.learning.nav.odometry import KINEMATICS, MOVES, Odometry


@pytest.mark.parametrize("world", sorted(KINEMATICS))
def test_neighbours_are_apply_of_each_move(world: str) -> None:
    odo = Odometry.for_world(world)
    for h in range(odo.n_headings):
        pose = np.array([[3, -2, h]])
        assert odo.neighbours(3, -2, h) == tuple(tuple(odo.apply(pose, m)[0].tolist()) for m in MOVES)
