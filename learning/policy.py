"""Policies: what chooses the next action from the robot's image and a goal image.

`Policy` is a protocol (`set_goal(goal_rgb)`, `act(obs_rgb) -> PolicyDecision`), so
the evaluation harness and the robot link take any of:

* `MPCPolicy`, the paper's: encode the goal once, then at every step encode the
  robot's image, replan the whole action sequence by gradient descent in the
  latent space (`UPN.replan`) and execute only the first action (Section IV-B);
* `OraclePolicy`, the shortest path on the world's lattice (a scripted upper bound,
  and the check that the success criterion can be met);
* `RandomPolicy`, uniformly random actions (the chance level).

>>> policy = load_policy(fdn_path="fdn.pt", upn_path="upn.pt")
>>> policy.set_goal(goal_rgb)
>>> decision = policy.act(obs_rgb)   # decision.action, .plan, .latency_s, .confidence
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import cv2
import numpy as np
import torch

from ..errors import CheckpointError, UsageError
from ..schemas import Action
from .models.fdn import FDN
from .models.imitation import UPN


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


@runtime_checkable
class Policy(Protocol):
    """Anything the harness and the robot link can drive."""

    def set_goal(self, goal_rgb: np.ndarray) -> None: ...

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision: ...


# -- the learnt policy -------------------------------------------------------------------


def check_image(img: np.ndarray, what: str) -> None:
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        shape = getattr(img, "shape", None)
        raise UsageError(f"{what} must be an (H, W, 3) uint8 RGB image, got {shape} {getattr(img, 'dtype', type(img))}")


class MPCPolicy:
    """Replan every step from the current robot image to the goal; execute the first action.

    `fdn`: the frozen FDN whose state encoder gives the latent (None for the pixel
    UPN baselines, which encode images themselves). Torch uses `threads` intra-op
    threads (measured ~34 ms per replan with 2: docs/ARCHITECTURE.md, "Learning").
    """

    def __init__(
        self,
        upn: UPN,
        fdn: FDN | None = None,
        *,
        device: torch.device | str = "cpu",
        inner_steps: int | None = None,
        threads: int | None = None,
    ) -> None:
        if upn.config.encoder == "features" and fdn is None:
            raise UsageError("this UPN plans in FDN features: give --fdn")
        self.upn = upn.eval()
        self.fdn = fdn.eval() if fdn is not None else None
        self.device = torch.device(device)
        self.inner_steps = inner_steps
        self.size = upn.config.image_size
        if threads is not None:
            torch.set_num_threads(threads)
        self._z_goal: torch.Tensor | None = None
        self.latencies_s: list[float] = []

    @torch.no_grad()
    def _encode(self, rgb: np.ndarray) -> torch.Tensor:
        if rgb.shape[0] != self.size or rgb.shape[1] != self.size:
            interp = cv2.INTER_AREA if rgb.shape[0] > self.size else cv2.INTER_LINEAR
            rgb = cv2.resize(rgb, (self.size, self.size), interpolation=interp)
        if not rgb.flags.writeable or not rgb.flags.c_contiguous:
            rgb = np.array(rgb)  # a frame decoded from a log is read-only; torch wants its own copy
        x = torch.from_numpy(rgb)[None].to(self.device)
        if self.fdn is not None:
            from .models.fdn import to_input

            return self.upn.encode(self.fdn.state(to_input(x, self.device)).float())
        return self.upn.encode(x.permute(0, 3, 1, 2).float().div_(255.0))

    def set_goal(self, goal_rgb: np.ndarray) -> None:
        """Encode the goal image (from a human camera) once for the episode."""
        check_image(goal_rgb, "the goal image")
        self._z_goal = self._encode(goal_rgb)

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision:
        """Replan from the robot's current image; the decision's action is the plan's first."""
        if self._z_goal is None:
            raise UsageError("MPCPolicy.act called before set_goal")
        check_image(obs_rgb, "the observation")
        t0 = time.perf_counter()
        z0 = self._encode(obs_rgb)
        plan, confidence, _ = self.upn.replan(z0, self._z_goal, steps=self.inner_steps)
        latency = time.perf_counter() - t0
        self.latencies_s.append(latency)
        return PolicyDecision(action=plan[0], plan=plan, latency_s=latency, confidence=confidence)


# -- scripted policies ----------------------------------------------------------------------


class OraclePolicy:
    """The shortest path from the true state: knows the world, the start and the goal
    (`begin_episode`), and tracks its state through the world's own move function, or reads
    it from the harness (`follow`) where moves do not come out exactly. It stops at the goal."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.state: Any = None
        self.goal: Any = None
        self._true_state: Any = None

    def begin_episode(self, start: Any, goal: Any) -> None:
        self.state, self.goal = start, goal
        self._true_state = None

    def follow(self, true_state: Any) -> None:
        """Read the true state from `true_state()` before every step (slips, turn errors)."""
        self._true_state = true_state

    def set_goal(self, goal_rgb: np.ndarray) -> None:
        pass  # the oracle knows the goal state itself

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision:
        t0 = time.perf_counter()
        if self.state is None:
            raise UsageError("OraclePolicy needs begin_episode(start, goal) before act")
        if self._true_state is not None:
            self.state = self._true_state()
        path = self.world.shortest_path(self.state, self.goal) if self.state != self.goal else []
        action = path[0] if path else Action.STAY
        self.state, _ = self.world.move(self.state, action)
        return PolicyDecision(
            action=action,
            plan=list(path) or [Action.STAY],
            latency_s=time.perf_counter() - t0,
            done=not path,
            arrival=float(not path),
        )


class RandomPolicy:
    """Uniformly random actions from a seeded generator: the chance level."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def set_goal(self, goal_rgb: np.ndarray) -> None:
        pass

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision:
        a = Action(int(self.rng.integers(len(Action))))
        return PolicyDecision(action=a, plan=[a], confidence=1.0 / len(Action))


# -- loading -----------------------------------------------------------------------------------


def load_policy(
    *,
    fdn_path: str | Path | None = None,
    upn_path: str | Path,
    device: str | None = None,
    inner_steps: int | None = None,
    threads: int | None = 1,
) -> MPCPolicy:
    """The MPC policy of a trained UPN (and the FDN it plans in), on the auto-picked device.

    `threads`: torch intra-op threads on the CPU (default 1: the replan's ops are
    small, and on a shared CPU one thread beats two, see bench/mpc.py)."""
    from .models.device import pick_device
    from .models.fdn import load_frozen_fdn as load_fdn
    from .models.imitation import load_upn

    dev = pick_device(prefer=device or "auto")
    upn, ckpt = load_upn(upn_path, dev)
    if upn.config.encoder == "features" and fdn_path is None:
        fdn_path = ckpt.get("fdn_path")
        if not fdn_path or not Path(fdn_path).is_file():
            raise UsageError(f"{upn_path} plans in FDN features: give --fdn (the FDN it was trained with)")
    fdn = load_fdn(fdn_path, dev) if upn.config.encoder == "features" and fdn_path else None
    if fdn is not None and fdn.cfg.feature_dim != upn.config.feature_dim:
        raise CheckpointError(
            f"{fdn_path}: FDN features are {fdn.cfg.feature_dim}-d but {upn_path} was trained on "
            f"{upn.config.feature_dim}-d"
        )
    return MPCPolicy(upn, fdn, device=dev, inner_steps=inner_steps, threads=threads if dev.type == "cpu" else None)
