"""RobotAdapter: what the agent needs from a robot, and nothing more.

A robot gives camera frames, executes one discrete action at a time, and
reports its pose. The agent owns timing and safety (when an action ends, when
to stop); an adapter only does what it is told. Adapters are called from two
threads (frames, commands) and must be safe for that.
"""

from __future__ import annotations

import abc
import dataclasses

from ..schemas import Action, CameraSpec


@dataclasses.dataclass(frozen=True)
class CapturedFrame:
    camera: str
    stamp_ns: int
    """Capture time, wall clock (time.time_ns)."""
    jpeg: bytes


@dataclasses.dataclass(frozen=True)
class Observation:
    """Frames of every camera and the pose, taken together (one robot state)."""

    stamp_ns: int
    frames: list[CapturedFrame]
    pose: tuple[float, float, float]


class RobotAdapter(abc.ABC):
    """One robot (simulated or real) behind the agent."""

    #: Seconds one action lasts (the paper: a constant velocity for 1 s).
    action_period_s: float = 1.0

    @abc.abstractmethod
    def rig(self) -> tuple[CameraSpec, ...]:
        """The cameras the agent publishes, with their mounting."""

    @abc.abstractmethod
    def capture(self) -> Observation:
        """One frame per camera of `rig()` and the pose they were taken at, now."""

    @abc.abstractmethod
    def execute(self, action: Action) -> bool:
        """Start `action`; returns True when the move was blocked (collision)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stand still now (STAY). Must be safe to call at any time, repeatedly."""

    @abc.abstractmethod
    def pose(self) -> tuple[float, float, float]:
        """(x_m, y_m, yaw_rad) in the robot's world or odometry frame."""

    def describe(self) -> dict[str, str]:
        """World/seed and other facts for the log metadata."""
        return {}

    def close(self) -> None:
        """Release devices; the agent calls it once, last."""
