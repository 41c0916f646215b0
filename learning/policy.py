"""The policy seam: what chooses the next action from the robot's image and a goal image.

`Policy` is a protocol (`set_goal(goal_rgb)`, `act(obs_rgb) -> PolicyDecision`), so the evaluation
harness and the robot link take any of what `load_policy(spec)` gives:

* a UPN checkpoint: `MPCPolicy` (learning/models/mpc.py), the paper's: replan every step in the
  latent space and execute the first action (Section IV-B);
* a place map (`.npz`, `legnav map build`): the map policy (learning/nav/map_policy.py);
* `oracle`: `OraclePolicy`, the shortest path on the world's lattice (a scripted upper bound, and
  the check that the success criterion can be met);
* `random`: `RandomPolicy`, uniformly random actions (the chance level).

Importing this module imports no torch: the learnt policies are imported when one is loaded.

>>> policy = load_policy("upn.pt", fdn="fdn.pt")
>>> policy.set_goal(goal_rgb)
>>> decision = policy.act(obs_rgb)   # decision.action, .plan, .latency_s, .confidence
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..errors import UsageError
from ..schemas import Action
from .decision import PolicyDecision, check_image

__all__ = ["SCRIPTED", "OraclePolicy", "Policy", "PolicyDecision", "RandomPolicy", "check_image", "load_policy"]

#: The policies named by a word rather than a file.
SCRIPTED = ("oracle", "random")


@runtime_checkable
class Policy(Protocol):
    """Anything the harness and the robot link can drive."""

    def set_goal(self, goal_rgb: np.ndarray) -> None: ...

    def act(self, obs_rgb: np.ndarray) -> PolicyDecision: ...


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


# -- the factory -------------------------------------------------------------------------------


def policy_name(spec: str | Path) -> str:
    """The name a policy gets in a report: `oracle`, `random`, or the file's stem."""
    return str(spec) if str(spec) in SCRIPTED else Path(spec).stem


def load_policy(
    spec: str | Path,
    *,
    fdn: str | Path | None = None,
    world: Any = None,
    device: str | None = None,
    seed: int = 0,
    threads: int | None = 1,
    inner_steps: int | None = None,
) -> Policy:
    """The policy `spec` names: `oracle`, `random`, a place map (`.npz`) or a UPN checkpoint.

    `world`: the sim world it drives in (the oracle needs it; a map must be of it; None on a
    real robot). `seed`: the random policy's. `fdn`, `device`, `threads` (torch intra-op threads
    on the CPU) and `inner_steps` (planner updates per replan; None: the UPN's own): the UPN's."""
    spec = str(spec)
    if spec == "oracle":
        if world is None:
            raise UsageError("the oracle policy needs the sim world (legnav eval)")
        return OraclePolicy(world)
    if spec == "random":
        return RandomPolicy(seed)
    if spec.endswith(".npz"):
        from .nav.map_policy import load_map_policy

        return load_map_policy(spec, world=world.name if world is not None else None)
    from .models.mpc import load_mpc_policy

    return load_mpc_policy(spec, fdn, device=device, inner_steps=inner_steps, threads=threads)
