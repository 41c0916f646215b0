"""NavEnv: one goal-image navigation episode, step by step (the paper's task).

"Given a goal image from another perspective, the robot needs to navigate
towards the goal within limited number of steps (slightly longer than the
optimal path). An episode terminates when the robot reaches the goal or when
the maximum allowed steps are taken." Success means the robot's state equals
the goal state, position and heading, within the step limit (default
ceil(1.5 x optimal distance)). The evaluation harness and the robot link's sim
adapter drive the world through this class.

Under a realism other than `exact` (realism.py) the robot has a true continuous pose (body.py)
and success follows the photo-pose protocol, the field's habit (a distance threshold plus the
agent's own STOP, as Habitat's PointNav and ImageNav do):

* **the goal is where the goal photo was taken**: the person's true position and heading, off the
  lattice by the person knobs (`goal_pose`);
* **at the goal**: the robot's true position within one step (`world.step_m`, 0.2 m, strictly) of
  the photo's position and its heading within half a turn (15 deg in NavWorld, 45 deg in
  OfficeWorld) of the photo's heading (`at_goal`, any radius for re-scoring: `pose_at_goal`);
* **the strict verdict** (`at_goal_state`): within half a step (0.1 m) of the goal *state*'s pose
  and half a turn of its heading, the protocol before the photo-pose one, kept as a second row.

Under `exact` (every knob off) success is the goal state, by state equality.
The goal image is a photo taken at the goal by a person with another device and at another time of
day than the robot's. The robot's own decision that it has arrived (`declare_arrival`) is recorded
beside the harness's verdict: `reached` (the paper's protocol: at the goal at some step) and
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
from .body import RobotBody, goal_photo, goal_photo_pose
from .lattice import State
from .realism import Realism, parse_realism
from .render import decode_jpeg
from .rig import ROBOT_CAMERA
from .world import World

DEFAULT_GOAL_CAMERA = "chest"
STEP_LIMIT_FACTOR = 1.5
SUCCESS_RADII_M = (0.1, 0.15, 0.2, 0.3)
"""The radii every report re-scores both verdicts at (the protocol's own is one step, 0.2 m)."""


def success_definition(realism: Realism) -> str:
    """What success means under `realism`, in words (every report and `legnav sim info` say it)."""
    if realism.is_exact:
        return "the robot's state equals the goal state (position and heading)"
    return (
        "the robot stopped within one step (0.2 m, strictly) of where the goal photo was taken and half a turn "
        "of its heading (the photo-pose protocol)"
    )


def pose_at_goal(
    pose: tuple[float, float, float], goal: tuple[float, float, float], *, radius_m: float, half_turn_rad: float
) -> bool:
    """`pose` is within `radius_m` of `goal`'s position and `half_turn_rad` of its heading (both strictly)."""
    return bool(
        math.hypot(pose[0] - goal[0], pose[1] - goal[1]) < radius_m
        and abs(math.remainder(pose[2] - goal[2], 2 * math.pi)) < half_turn_rad
    )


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
        self.poses: list[tuple[float, float, float]] = []
        """The robot's true pose at every step so far, start first (for metrics, never for a policy)."""
        self.goal_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """Where the goal photo was taken (the goal under the photo-pose protocol)."""
        self.reached_state = False
        """The strict verdict held at some step: within half a step of the goal state."""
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
        self.poses = [self.body.pose]
        self.goal_pose = goal_photo_pose(w, self.realism, goal, self.key)
        self.success = self.reached = self.at_goal()
        self.reached_state = self.at_goal_state()
        self.stopped = False
        self.done = (self.success and self.end_at_goal) or self.step_limit == 0
        return self.observe()

    @property
    def pose(self) -> tuple[float, float, float]:
        """The robot's true pose (x_m, y_m, yaw_rad): for metrics, never for a policy."""
        return self.body.pose

    @property
    def half_turn_rad(self) -> float:
        return math.radians(self.world.turn_deg) / 2

    def at_goal(self, radius_m: float | None = None) -> bool:
        """The robot is at the goal: its state is the goal state (exact sim), or its true pose is within
        `radius_m` (default one step) of where the goal photo was taken and half a turn of its heading."""
        if self.goal is None:
            return False
        if self.realism.is_exact:
            return self.state == self.goal
        r = self.world.step_m if radius_m is None else radius_m
        return pose_at_goal(self.body.pose, self.goal_pose, radius_m=r, half_turn_rad=self.half_turn_rad)

    def at_goal_state(self) -> bool:
        """The strict verdict: the state is the goal state (exact sim), or the true pose is within half a
        step of the goal *state*'s pose and half a turn of its heading."""
        if self.goal is None:
            return False
        if self.realism.is_exact:
            return self.state == self.goal
        return pose_at_goal(
            self.body.pose, self.world.pose(self.goal), radius_m=self.world.step_m / 2, half_turn_rad=self.half_turn_rad
        )

    @property
    def stopped_at_goal(self) -> bool:
        """The robot declared arrival while it was at the goal (`at_goal`)."""
        return self.stopped and self.success

    @property
    def stopped_at_goal_state(self) -> bool:
        """The robot declared arrival while the strict verdict held (`at_goal_state`)."""
        return self.stopped and self.at_goal_state()

    def verdicts(self, radii_m: tuple[float, ...] = SUCCESS_RADII_M) -> dict[str, dict[str, bool]]:
        """Both verdicts of this episode so far re-scored at each radius (heading within half a turn):
        {"0.2": {"reached": ..., "stopped": ...}, ...}. Under `exact` every radius is the goal state."""
        out: dict[str, dict[str, bool]] = {}
        for r in radii_m:
            if self.realism.is_exact:
                reached, here = self.reached, self.success
            else:
                half = self.half_turn_rad
                hits = [pose_at_goal(p, self.goal_pose, radius_m=r, half_turn_rad=half) for p in self.poses]
                reached, here = any(hits), bool(hits and hits[-1])
            out[f"{r:g}"] = {"reached": reached, "stopped": self.stopped and here}
        return out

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
        self.poses.append(self.body.pose)
        self.actions.append((action, blocked))
        self.success = self.at_goal()
        self.reached |= self.success
        self.reached_state |= self.at_goal_state()
        self.done = (self.success and self.end_at_goal) or self.steps >= self.step_limit
        return StepResult(nxt, blocked, self.done, self.success)
