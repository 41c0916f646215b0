"""NavEnv: one goal-image navigation episode, step by step (the paper's task).

"Given a goal image from another perspective, the robot needs to navigate
towards the goal within limited number of steps (slightly longer than the
optimal path). An episode terminates when the robot reaches the goal or when
the maximum allowed steps are taken." Success means the robot's state equals
the goal state, position and heading, within the step limit (default
ceil(1.5 x optimal distance)). The evaluation harness and the robot link's sim
adapter drive the world through this class.

    >>> env = NavEnv(world)
    >>> env.reset(start, goal, goal_camera="chest")
    >>> while not env.done:
    ...     env.act(policy(env.observe(), env.goal_image))
    >>> env.success
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import UsageError
from ..schemas import Action
from .lattice import State
from .rig import ROBOT_CAMERA
from .world import World

DEFAULT_GOAL_CAMERA = "chest"
STEP_LIMIT_FACTOR = 1.5


@dataclass(frozen=True)
class StepResult:
    """What one action did."""

    state: State
    blocked: bool
    done: bool
    success: bool


def default_step_limit(optimal_distance: int) -> int:
    return int(math.ceil(STEP_LIMIT_FACTOR * optimal_distance))


class NavEnv:
    """A world plus the state of one episode."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.start: State | None = None
        self.goal: State | None = None
        self.goal_camera = DEFAULT_GOAL_CAMERA
        self.state: State | None = None
        self.steps = 0
        self.step_limit = 0
        self.optimal_distance = 0
        self.done = False
        self.success = False
        self.trajectory: list[State] = []
        """Every state of the episode so far, start first."""
        self.actions: list[tuple[Action, bool]] = []
        """(action, blocked) of every step taken."""

    def reset(self, start: State, goal: State, goal_camera: str = DEFAULT_GOAL_CAMERA,
              step_limit: int | None = None) -> np.ndarray:
        """Start an episode; returns the first robot observation."""
        w = self.world
        w.camera(goal_camera)
        for name, s in (("start", start), ("goal", goal)):
            if not w.is_free(s):
                raise UsageError(f"{name} {s} is not a free state of {w.name} (seed {w.seed})")
        d = w.distance(start, goal)
        if step_limit is None:
            step_limit = default_step_limit(d)
        if step_limit < 0:
            raise UsageError(f"step_limit must be >= 0, got {step_limit}")
        self.start, self.goal, self.goal_camera = start, goal, goal_camera
        self.state, self.steps, self.step_limit, self.optimal_distance = start, 0, int(step_limit), d
        self.trajectory, self.actions = [start], []
        self.success = start == goal
        self.done = self.success or self.step_limit == 0
        return self.observe()

    def _require_episode(self) -> State:
        if self.state is None:
            raise UsageError("NavEnv: call reset(start, goal) before observing or acting")
        return self.state

    def observe(self, camera: str = ROBOT_CAMERA) -> np.ndarray:
        """The current view from `camera` (default: the robot's), (H, W, 3) uint8."""
        return self.world.render(self._require_episode(), camera)

    @property
    def goal_image(self) -> np.ndarray:
        """The goal state seen from the goal camera (a human perspective by default)."""
        self._require_episode()
        assert self.goal is not None
        return self.world.render(self.goal, self.goal_camera)

    def act(self, action: Action | int) -> StepResult:
        """Take one action; the episode ends at the goal or at the step limit."""
        state = self._require_episode()
        if self.done:
            raise UsageError("NavEnv: the episode is over (done); call reset() to start another")
        try:
            action = Action(action)
        except ValueError:
            raise UsageError(f"NavEnv: {action!r} is not an Action (0..4)") from None
        nxt, blocked = self.world.move(state, action)
        self.state = nxt
        self.steps += 1
        self.trajectory.append(nxt)
        self.actions.append((action, blocked))
        self.success = nxt == self.goal
        self.done = self.success or self.steps >= self.step_limit
        return StepResult(nxt, blocked, self.done, self.success)
