"""The policy seam of the controller.

`legnav.learning.policy` (Learning II) provides `MPCPolicy`, `PolicyDecision`
and `load_policy`; any object with `set_goal(rgb)` and `act(rgb)` is a Policy.
Until that module is importable, the same Protocol and decision type are
defined here so scripted policies plug in unchanged.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..errors import UsageError
from ..schemas import Action

try:  # the real policy API, when Learning II has landed
    from ..learning.policy import PolicyDecision  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - depends on the other package

    @dataclasses.dataclass(frozen=True)
    class PolicyDecision:  # type: ignore[no-redef]
        """The API contract's decision: first action, whole plan, timing, confidence."""

        action: Action
        plan: list[Action]
        latency_s: float
        confidence: float


class Policy(Protocol):
    def set_goal(self, goal_rgb: np.ndarray) -> None: ...
    def act(self, obs_rgb: np.ndarray) -> Any: ...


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


def load_policy(fdn_path: str | Path, upn_path: str | Path, device: str | None = None) -> Policy:
    """The MPC policy from checkpoints (flags named in the errors)."""
    for flag, path in (("--fdn", fdn_path), ("--policy", upn_path)):
        if not Path(path).is_file():
            raise UsageError(f"{flag} {path}: no such checkpoint file")
    try:
        from ..learning.policy import load_policy as real_load  # type: ignore[import-not-found]
    except ImportError as e:
        raise UsageError(f"--policy {upn_path}: the MPC policy module is not available ({e})") from None
    return real_load(fdn_path=str(fdn_path), upn_path=str(upn_path), device=device)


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
