"""What a policy decides at one step (`PolicyDecision`), and the check of the images it is given.

The layer under every policy: the MPC policy (models/mpc.py) and the map policy (nav/map_policy.py)
import it, and the policy seam (policy.py) exports it. Imports no torch."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import UsageError
from ..schemas import Action


@dataclass
class PolicyDecision:
    """One step's choice."""

    action: Action
    """The action to execute now (the plan's first)."""
    plan: list[Action] = field(default_factory=list)
    """The whole planned sequence (horizon H; one action for scripted policies)."""
    latency_s: float = 0.0
    """Wall time of this decision (encode + replan)."""
    confidence: float = 1.0
    """Softmax probability of the chosen first action (1 for scripted policies)."""
    done: bool = False
    """The policy believes the robot is at the goal: it stops here (action STAY)."""
    arrival: float = 0.0
    """Its belief that the robot is at the goal, 0..1 (0 for policies that cannot tell)."""


def check_image(img: np.ndarray, what: str) -> None:
    """Refuse (UsageError naming `what`) anything but an (H, W, 3) uint8 RGB image."""
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        shape = getattr(img, "shape", None)
        raise UsageError(f"{what} must be an (H, W, 3) uint8 RGB image, got {shape} {getattr(img, 'dtype', type(img))}")
