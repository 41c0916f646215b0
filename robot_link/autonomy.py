"""The controller's side of the policy seam: a fixed-action policy, and the goal and frame images.

Policies come from `legnav.learning.policy` (`Policy`, `PolicyDecision`, `load_policy`), which
imports no torch; a learnt policy pulls torch in only when it is loaded, so teleop-only drives and
the benchmark's fixed policy stay light.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..learning.policy import Policy, PolicyDecision
from ..schemas import Action

__all__ = ["FixedPolicy", "Policy", "PolicyDecision", "decode_rgb", "read_goal"]


class FixedPolicy:
    """Always the same action: the benchmark's controller, and a test policy."""

    def __init__(self, action: Action = Action.FORWARD, horizon: int = 1) -> None:
        self.action = Action(action)
        self.horizon = horizon
        self.goal: np.ndarray | None = None
        self.calls = 0

    def set_goal(self, goal_rgb: np.ndarray) -> None:
        self.goal = goal_rgb

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision:
        t = time.perf_counter()
        self.calls += 1
        return PolicyDecision(self.action, [self.action] * self.horizon, time.perf_counter() - t, 1.0)


def read_goal(path: str | Path) -> np.ndarray:
    """A goal image file as (H, W, 3) uint8 RGB."""
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise UsageError(f"--goal {path}: not a readable image file")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def decode_rgb(jpeg: bytes) -> np.ndarray:
    import cv2

    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError("frame is not a decodable JPEG")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
