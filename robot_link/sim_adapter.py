"""The simulated robot: a legnav.sim world stepped one lattice move per command.

The move happens when the command arrives; the agent then counts the robot as
moving for `action_period_s`, as a real robot walking for 1 s would be.
Frames are the world's cached JPEG renders of the current state.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from ..schemas import Action, CameraSpec, Role
from .adapter import CapturedFrame, Observation, RobotAdapter


class SimAdapter(RobotAdapter):
    """Wraps any object with the sim world API (`move`, `pose`, `jpeg`, `rig`,
    `robot_camera`): `legnav.sim.make_world(...)`, or a test world."""

    def __init__(
        self, world: Any, start: Any, *, cameras: tuple[str, ...] | None = None, action_period_s: float = 1.0,
    ) -> None:
        self.world = world
        self.state = start
        self.action_period_s = action_period_s
        rig = {c.name: c for c in world.rig}
        names = cameras or tuple(c.name for c in world.rig if c.role == Role.ROBOT) or (world.robot_camera,)
        missing = [n for n in names if n not in rig]
        if missing:
            raise ValueError(f"camera(s) {', '.join(missing)} not in the world's rig ({', '.join(rig)})")
        self._rig = tuple(rig[n] for n in names)
        self._lock = threading.Lock()
        self.moves = 0

    def rig(self) -> tuple[CameraSpec, ...]:
        return self._rig

    def capture(self) -> Observation:
        with self._lock:
            state = self.state
        t = time.time_ns()
        frames = [CapturedFrame(c.name, t, self.world.jpeg(state, c.name)) for c in self._rig]
        x, y, yaw = self.world.pose(state)
        return Observation(t, frames, (float(x), float(y), float(yaw)))

    def execute(self, action: Action) -> bool:
        with self._lock:
            self.state, blocked = self.world.move(self.state, Action(action))
            self.moves += 1
        return bool(blocked)

    def stop(self) -> None:
        """A lattice robot is still between moves."""

    def pose(self) -> tuple[float, float, float]:
        with self._lock:
            state = self.state
        x, y, yaw = self.world.pose(state)
        return float(x), float(y), float(yaw)

    def describe(self) -> dict[str, str]:
        facts = {"world": str(getattr(self.world, "name", "")), "seed": str(getattr(self.world, "seed", ""))}
        for name in ("step_m", "turn_deg"):  # what one move does, for a client's odometry (PROTOCOL.md §3.5)
            if hasattr(self.world, name):
                facts[name] = f"{getattr(self.world, name):g}"
        return facts


def make_sim_adapter(
    world_name: str, *, seed: int = 0, image_size: int = 128, start: tuple[int, int, int] | None = None,
    action_period_s: float = 1.0,
) -> SimAdapter:
    """`legnav robot serve --sim NAME`: the named world, starting at `start`
    (ix, iy, ih) or at its first free state."""
    from ..errors import UsageError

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
    return SimAdapter(world, state, action_period_s=action_period_s)
