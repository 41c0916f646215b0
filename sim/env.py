"""NavEnv: one goal-image navigation episode, step by step (the paper's task).

"Given a goal image from another perspective, the robot needs to navigate
towards the goal within limited number of steps (slightly longer than the
optimal path). An episode terminates when the robot reaches the goal or when
the maximum allowed steps are taken." Success means the robot's state equals
the goal state, position and heading, within the step limit (default
ceil(1.5 x optimal distance)). The evaluation harness and the robot link's sim
adapter drive the world through this class.

Under a realism other than `exact` (realism.py) the robot has a true continuous pose
(body.py), its state is the lattice state nearest it, and success is judged on the pose:
within half a step (0.1 m) of the goal's position and half a turn of its heading (strictly;
on the lattice that is the goal state and nothing else, so the exact sim's verdicts stand).
The goal image is a photo taken at the goal by a person with another device and at another
time of day than the robot's.
The robot's own decision that it has arrived (`declare_arrival`) is recorded beside the
harness's verdict: `reached` (the paper's protocol: the state was the goal at some step) and
`stopped_at_goal` (the robot said it was there, and it was).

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
from .body import RobotBody, goal_photo
from .lattice import State
from .realism import Realism, parse_realism
from .render import decode_jpeg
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

    def __init__(self, world: World, realism: Realism | str | None = None, *, end_at_goal: bool = True) -> None:
        self.world = world
        self.realism = parse_realism(realism)
        self.end_at_goal = end_at_goal
        """End the episode when the state is the goal (the paper's harness); False: only the
        robot's own `declare_arrival` or the step limit ends it."""
        self.body = RobotBody(world, self.realism)
        self.key: tuple[int | str, ...] = ()
        self.reached = False
        """The state was the goal at some step of this episode."""
        self.stopped = False
        """The robot declared it had arrived."""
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

    def reset(
        self,
        start: State,
        goal: State,
        goal_camera: str = DEFAULT_GOAL_CAMERA,
        step_limit: int | None = None,
        key: tuple[int | str, ...] = (),
    ) -> np.ndarray:
        """Start an episode; returns the first robot observation. `key` names the episode for
        the realism's random streams (the same key, the same frames and moves)."""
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
        self.key = tuple(key)
        self.body.reset(start, ("episode", *self.key))
        self._goal_jpeg: bytes | None = None
        self.state, self.steps, self.step_limit, self.optimal_distance = start, 0, int(step_limit), d
        self.trajectory, self.actions = [start], []
        self.success = self.reached = start == goal
        self.stopped = False
        self.done = (self.success and self.end_at_goal) or self.step_limit == 0
        return self.observe()

    @property
    def pose(self) -> tuple[float, float, float]:
        """The robot's true pose (x_m, y_m, yaw_rad): for metrics, never for a policy."""
        return self.body.pose

    def at_goal(self) -> bool:
        """The robot is at the goal: its state is the goal state (exact sim), or its true pose is
        within half a step of the goal's position and half a turn of its heading."""
        if self.goal is None:
            return False
        if self.body.exact:
            return self.state == self.goal
        x, y, yaw = self.body.pose
        gx, gy, gyaw = self.world.pose(self.goal)
        turn = math.radians(self.world.turn_deg)
        return (
            math.hypot(x - gx, y - gy) < self.world.step_m / 2
            and abs(math.remainder(yaw - gyaw, 2 * math.pi)) < turn / 2
        )

    @property
    def stopped_at_goal(self) -> bool:
        """The robot declared arrival while it was at the goal (`at_goal`)."""
        return self.stopped and self.success

    def declare_arrival(self) -> None:
        """The robot says it is at the goal: the episode ends here."""
        self._require_episode()
        self.stopped = True
        self.done = True

    def _require_episode(self) -> State:
        if self.state is None:
            raise UsageError("NavEnv: call reset(start, goal) before observing or acting")
        return self.state

    def observe(self, camera: str = ROBOT_CAMERA) -> np.ndarray:
        """The current view from `camera` (default: the robot's), (H, W, 3) uint8."""
        self._require_episode()
        return self.body.image(camera)

    def observe_jpeg(self, camera: str = ROBOT_CAMERA) -> bytes:
        """The current frame of `camera` as its device wrote it (what a log records)."""
        self._require_episode()
        return self.body.jpeg(camera)

    @property
    def goal_jpeg(self) -> bytes:
        """The goal photo as its device wrote it."""
        self._require_episode()
        assert self.goal is not None
        if self._goal_jpeg is None:
            self._goal_jpeg = goal_photo(self.world, self.realism, self.goal, self.goal_camera, self.key)
        return self._goal_jpeg

    @property
    def goal_image(self) -> np.ndarray:
        """The goal state seen from the goal camera (a human perspective by default)."""
        self._require_episode()
        assert self.goal is not None
        if self.realism.person_exact and not self.realism.goal_jpeg:
            return self.world.render(self.goal, self.goal_camera)
        return decode_jpeg(self.goal_jpeg)

    def act(self, action: Action | int) -> StepResult:
        """Take one action; the episode ends at the goal or at the step limit."""
        state = self._require_episode()
        if self.done:
            raise UsageError("NavEnv: the episode is over (done); call reset() to start another")
        try:
            action = Action(action)
        except ValueError:
            raise UsageError(f"NavEnv: {action!r} is not an Action (0..4)") from None
        del state
        blocked = self.body.move(action)
        nxt = self.body.state
        self.state = nxt
        self.steps += 1
        self.trajectory.append(nxt)
        self.actions.append((action, blocked))
        self.success = self.at_goal()
        self.reached |= self.success
        self.done = (self.success and self.end_at_goal) or self.steps >= self.step_limit
        return StepResult(nxt, blocked, self.done, self.success)
