"""The simulated robot: a legnav.sim world stepped one lattice move per command.

The move happens when the command arrives; the agent then counts the robot as
moving for `action_period_s`, as a real robot walking for 1 s would be.
The robot is the sim's `RobotBody` under a realism (sim/realism.py): under
`exact` its frames are the world's cached JPEG renders of the current lattice
state and its moves the lattice's; under any other realism it has a true
continuous pose, moves slip and turn wrong, and each frame is rendered at the
true pose with the realism's light, noise, blur and JPEG. The published pose is
that true pose (the lattice pose under `exact`).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from ..errors import UsageError
from ..schemas import Action, CameraSpec, Role
from .adapter import CapturedFrame, Observation, RobotAdapter

if TYPE_CHECKING:
    from ..sim.realism import Realism

#: The realism's key of a served robot: its moves, light and frames come from streams of it.
SERVE_KEY = ("serve",)


class _LatticeBody:
    """A world without the sim's lattice (a test world): its own move, jpeg and pose
    functions, as `RobotBody` drives a sim world under the exact realism."""

    def __init__(self, world: Any, start: Any) -> None:
        self.world = world
        self.reset(start)

    def reset(self, state: Any, key: Any = None) -> None:
        self.state = state
        self.slips = 0

    @property
    def pose(self) -> tuple[float, float, float]:
        x, y, yaw = self.world.pose(self.state)
        return float(x), float(y), float(yaw)

    def move(self, action: Action) -> bool:
        self.state, blocked = self.world.move(self.state, Action(action))
        return bool(blocked)

    def jpeg(self, camera: str | None = None) -> bytes:
        return bytes(self.world.jpeg(self.state, camera or self.world.robot_camera))


class SimAdapter(RobotAdapter):
    """Wraps any object with the sim world API (`move`, `pose`, `jpeg`, `rig`,
    `robot_camera`): `legnav.sim.make_world(...)` (driven through `RobotBody` under
    `realism`, exact by default), or a test world (exact only)."""

    def __init__(
        self,
        world: Any,
        start: Any,
        *,
        cameras: tuple[str, ...] | None = None,
        action_period_s: float = 1.0,
        realism: Realism | str | None = None,
    ) -> None:
        from ..sim.realism import parse_realism

        self.world = world
        self.realism = parse_realism(realism)
        self.action_period_s = action_period_s
        rig = {c.name: c for c in world.rig}
        names = cameras or tuple(c.name for c in world.rig if c.role == Role.ROBOT) or (world.robot_camera,)
        missing = [n for n in names if n not in rig]
        if missing:
            raise ValueError(f"camera(s) {', '.join(missing)} not in the world's rig ({', '.join(rig)})")
        self._rig = tuple(rig[n] for n in names)
        self._lock = threading.Lock()
        self.moves = 0
        self.body: Any
        if hasattr(world, "lattice"):
            from ..sim.body import RobotBody

            self.body = RobotBody(world, self.realism, SERVE_KEY)
            self.body.reset(start, SERVE_KEY)
        elif self.realism.is_exact:
            self.body = _LatticeBody(world, start)
        else:
            raise UsageError(f"--realism {self.realism.spec()}: {type(world).__name__} is not a legnav.sim world")

    @property
    def state(self) -> Any:
        """The robot's lattice state (nearest its true pose off the lattice)."""
        with self._lock:
            return self.body.state

    def reset(self, state: Any, key: tuple[int | str, ...] = SERVE_KEY) -> None:
        """Put the robot at lattice state `state` (a new episode; `key` seeds its realism)."""
        with self._lock:
            self.body.reset(state, key)

    def rig(self) -> tuple[CameraSpec, ...]:
        return self._rig

    def capture(self) -> Observation:
        with self._lock:  # the body renders a step's frame once; a move must not fall between
            jpegs = [(c.name, self.body.jpeg(c.name)) for c in self._rig]
            x, y, yaw = self.body.pose
        t = time.time_ns()
        frames = [CapturedFrame(name, t, data) for name, data in jpegs]
        return Observation(t, frames, (float(x), float(y), float(yaw)))

    def execute(self, action: Action) -> bool:
        with self._lock:
            blocked = self.body.move(Action(action))
            self.moves += 1
        return bool(blocked)

    def stop(self) -> None:
        """A lattice robot is still between moves."""

    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            x, y, yaw = self.body.pose
        return float(x), float(y), float(yaw)

    def describe(self) -> dict[str, str]:
        from ..sim.realism import realism_metadata

        facts = {
            "world": str(getattr(self.world, "name", "")),
            "seed": str(getattr(self.world, "seed", "")),
            **realism_metadata(self.realism),
        }
        for name in ("step_m", "turn_deg"):  # what one move does, for a client's odometry (PROTOCOL.md §3.5)
            if hasattr(self.world, name):
                facts[name] = f"{getattr(self.world, name):g}"
        return facts


def make_sim_adapter(
    world_name: str,
    *,
    seed: int = 0,
    image_size: int = 128,
    start: tuple[int, int, int] | None = None,
    action_period_s: float = 1.0,
    realism: Realism | str | None = None,
) -> SimAdapter:
    """`legnav robot serve --sim NAME`: the named world, starting at `start`
    (ix, iy, ih) or at its first free state, under `realism` (exact by default)."""
    try:
        from ..sim import make_world  # type: ignore[attr-defined]
    except ImportError as e:
        raise UsageError(f"--sim {world_name}: the simulator is not available ({e})") from None
    try:
        world = make_world(world_name, seed=seed, image_size=image_size)
    except (KeyError, ValueError) as e:
        raise UsageError(f"--sim {world_name}: {e}") from None
    states = list(world.states())
    if start is None:
        state = states[0]
    else:
        state = next((s for s in states if (s.ix, s.iy, s.ih) == tuple(start)), None)
        if state is None:
            raise UsageError(f"--start {','.join(map(str, start))}: not a free state of {world_name}")
    return SimAdapter(world, state, action_period_s=action_period_s, realism=realism)
