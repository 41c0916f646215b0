"""The paper's policy (Section IV-B): model-predictive control with the UPN.

`MPCPolicy` encodes the goal once, then at every step encodes the robot's image, replans the
whole action sequence by gradient descent in the latent space (`UPN.replan`) and executes only
the first action. `load_mpc_policy` builds it from a UPN checkpoint (and the FDN it plans in);
callers go through `legnav.learning.policy.load_policy`.
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import torch

from ...errors import CheckpointError, UsageError
from ..decision import PolicyDecision, check_image
from .fdn import FDN
from .imitation import UPN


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
            from .fdn import to_input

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


def load_mpc_policy(
    upn_path: str | Path,
    fdn_path: str | Path | None = None,
    *,
    device: str | None = None,
    inner_steps: int | None = None,
    threads: int | None = 1,
) -> MPCPolicy:
    """The MPC policy of a trained UPN (and the FDN it plans in), on the auto-picked device.

    `threads`: torch intra-op threads on the CPU (default 1: the replan's ops are
    small, and on a shared CPU one thread beats two, see bench/mpc.py)."""
    from .device import pick_device
    from .fdn import load_frozen_fdn as load_fdn
    from .imitation import load_upn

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
