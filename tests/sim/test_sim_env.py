"""NavEnv: success is reaching the goal state (position and heading) within the step limit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from legnav.errors import UsageError
from legnav.schemas import Action
from legnav.sim import NavEnv, State, StepResult, make_world


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", image_size=64, disk_cache=False)
    yield w
    w.close()


def test_following_the_expert_succeeds_in_exactly_d_steps(world) -> None:
    env = NavEnv(world)
    start, goal = world.sample_task(np.random.default_rng(2), 6)
    obs = env.reset(start, goal, goal_camera="head")
    assert np.array_equal(obs, world.render(start, "robot"))
    assert np.array_equal(env.goal_image, world.render(goal, "head"))
    assert env.step_limit == math.ceil(1.5 * 6) and env.optimal_distance == 6 and not env.done
    results = [env.act(a) for a in world.shortest_path(start, goal)]
    assert all(isinstance(r, StepResult) and not r.blocked for r in results)
    assert [r.done for r in results] == [False] * 5 + [True]
    assert results[-1].success and env.success and env.state == goal and env.steps == 6
    assert env.trajectory[0] == start and env.trajectory[-1] == goal and len(env.trajectory) == 7
    assert np.array_equal(env.observe(), world.render(goal, "robot"))
    with pytest.raises(UsageError, match="episode is over"):
        env.act(Action.STAY)


def test_position_without_heading_is_not_success(world) -> None:
    env = NavEnv(world)
    start = next(
        s for s in world.states()[500:] if not world.move(s, Action.LEFT)[1] and not world.move(s, Action.RIGHT)[1]
    )
    goal, _ = world.move(start, Action.LEFT)
    env.reset(start, goal, step_limit=3)
    r = env.act(Action.RIGHT)  # turning away: right position, wrong heading
    assert not r.success and not r.done
    env.act(Action.LEFT)
    r = env.act(Action.LEFT)
    assert r.success and r.done and env.steps == 3


def test_the_step_limit_ends_a_failed_episode(world) -> None:
    env = NavEnv(world)
    start, goal = world.sample_task(np.random.default_rng(3), 4)
    env.reset(start, goal)
    assert env.step_limit == 6
    for k in range(6):
        r = env.act(Action.STAY)
        assert r.state == start and r.done == (k == 5)
    assert env.done and not env.success


def test_blocked_moves_are_reported_and_change_nothing(world) -> None:
    env = NavEnv(world)
    s = next(s for s in world.states() if world.move(s, Action.FORWARD)[1])
    far = world.states()[-1]
    env.reset(s, far, step_limit=5)
    r = env.act(Action.FORWARD)
    assert r.blocked and r.state == s and env.steps == 1 and env.actions == [(Action.FORWARD, True)]


def test_start_at_goal_is_immediate_success_and_bad_input_is_refused(world) -> None:
    env = NavEnv(world)
    s = world.states()[0]
    env.reset(s, s)
    assert env.done and env.success and env.step_limit == 0
    with pytest.raises(UsageError, match="call reset"):
        NavEnv(world).act(Action.FORWARD)
    with pytest.raises(UsageError, match="not a free state"):
        env.reset(State(-5, -5, 0), s)
    with pytest.raises(UsageError, match="unknown camera"):
        env.reset(s, s, goal_camera="belly")
    env.reset(s, world.states()[1])
    with pytest.raises(UsageError, match="not an Action"):
        env.act(9)
