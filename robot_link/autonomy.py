"""The policy seam of the controller.

`legnav.learning.policy` provides `Policy` (any object with `set_goal(rgb)` and
`act(rgb) -> PolicyDecision`), `MPCPolicy` and `load_policy`. Importing it pulls
in torch, so the controller imports it only when a policy is loaded; teleop-only
drives and the benchmark's fixed policy stay light. `PolicyDecision` here is the
same shape (action, plan, latency_s, confidence, done, arrival).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import UsageError
from ..schemas import Action

if TYPE_CHECKING:
    from ..learning.policy import Policy
else:

    class Policy(Protocol):
        def set_goal(self, goal_rgb: np.ndarray) -> None: ...
        def act(self, obs_rgb: np.ndarray) -> Any: ...


@dataclasses.dataclass(frozen=True)
class PolicyDecision:
    """learning.policy.PolicyDecision's fields, without importing torch."""

    action: Action
    plan: list[Action]
    latency_s: float
    confidence: float
    done: bool = False
    """The policy believes the robot is at the goal: it stops here (action STAY)."""
    arrival: float = 0.0
    """Its belief that the robot is at the goal, 0..1 (0 for policies that cannot tell)."""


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


def load_policy(upn_path: str | Path, fdn_path: str | Path | None = None, device: str | None = None) -> Policy:
    """The map policy of a place map (.npz), or the MPC policy from checkpoints (errors name the flags)."""
    for flag, path in (("--policy", upn_path), ("--fdn", fdn_path)):
        if path is not None and not Path(path).is_file():
            raise UsageError(f"{flag} {path}: no such checkpoint file")
    if str(upn_path).endswith(".npz"):
        from ..learning.nav.map_policy import load_map_policy

        return load_map_policy(upn_path)
    from ..learning.policy import load_policy as real_load

    return real_load(fdn_path=fdn_path, upn_path=upn_path, device=device)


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
