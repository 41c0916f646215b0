"""UPN-style model-based imitation in a latent state space (paper Section IV-B).

The model encodes an observation and a goal into latents, rolls a *softmax-relaxed*
action plan through the latent dynamics M(z, a), and improves the plan by inner
gradient descent on the Huber loss between the latent predicted at the sample's
horizon and the goal latent (UPN: 8 updates, step 0.5 then 0.25, gradient clipped
to +-25, Huber delta 1). The outer loss is the cross-entropy between the improved
plan and the demonstrated actions, masked past each sample's horizon, so the
dynamics are learnt *for planning* and the planner itself is the policy.

Inputs are either FDN state features F(I) (`encoder="features"`, the paper's
method: perspective-invariant, so a plan learnt from human views runs on the
robot's) or raw pixels through the model's own small conv encoder
(`encoder="pixels"`: the UPN and UPN-PerspChange baselines).

With FDN features the latent *is* the feature space, as in the paper (standardised
per dimension with statistics of the training set, kept in the model), so the
encoder is fixed and cannot collapse; that allows a stated deviation from UPN: an
auxiliary latent-prediction loss (the expert actions rolled through M should land
on F(goal)), weight `dynamics_weight`, which makes the dynamics converge on the
small demo sets a CPU run can afford (0 = the pure UPN objective). The pixel
baselines learn their encoder, so for them the auxiliary loss is off (it would pull
every latent to one point) and they train on the pure UPN objective.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ...schemas import Action

N_ACTIONS = len(Action)
ENCODERS = ("features", "pixels")


@dataclass
class UPNConfig:
    """Everything that defines a UPN model; saved in its checkpoint."""

    encoder: str = "features"
    """`features` (FDN state features in) or `pixels` (own conv encoder, UPN baselines)."""
    feature_dim: int = 256
    """Input feature size: the FDN's d for `features`, the conv encoder's output for `pixels`."""
    image_size: int = 64
    """Input image size for `pixels`."""
    latent_dim: int = 128
    """Latent size for `pixels`; with `features` the latent is the feature itself."""
    hidden_dim: int = 256
    horizon: int = 10
    """H: the longest plan (steps); windows of 1..H steps are trained."""
    inner_steps: int = 8
    """Plan updates while training (UPN: 8)."""
    inner_lr: tuple[float, float] = (0.5, 0.25)
    """Plan step size for the first and the second half of the updates."""
    grad_clip: float = 25.0
    huber_delta: float = 1.0
    mpc_inner_steps: int = 8
    """Plan updates per MPC replan (default: as many as in training, the planner it was trained as)."""
    dynamics_weight: float = 0.5
    """Weight of the auxiliary latent-prediction loss (0 = pure UPN); `features` only."""
    predict_horizon: bool = True
    """Learn the plan horizon h(z0, z_goal) (a head trained on the windows' lengths)
    and plan for it at MPC time; False searches every horizon instead."""
    horizon_weight: float = 0.5
    learn_latent: bool = False
    """`features` only: plan in a learnt `latent_dim` latent on top of the standardised
    features (an MLP trained by the UPN objective alone, as UPN's own encoder), not in
    the feature space itself. Turns the auxiliary goal-prediction loss off (it would
    pull every latent to one point). On perfect 4-d pose features it raised d = 2
    success from 30 % to 80 %; on the cpu-preset FDN's 256-d features it made no
    difference (34 vs 36 %, studies/RESULTS.md, "Imitation bound"), hence off by default."""
    plan_prior: bool = False
    """Start the inner planner from a learnt plan P(z0, z_goal) (an amortised
    initialisation) instead of from zeros. P is trained through the planner by the
    outer loss, and directly by its own masked cross-entropy to the demonstrated
    actions (weight `prior_weight`); the gradient steps then refine its plan with M.
    On perfect 4-d pose features it raised success from 30 / 4 / 0 % to 82 / 16 / 6 %
    at d = 2 / 5 / 10; on FDN features only from 26 to 33 % at d = 2 (with inner_lr
    (0.05, 0.025): UPN's 0.5 overwrites the prior's plan in one step on 256-d
    features), within the noise, hence off by default (studies/RESULTS.md, "Plan prior")."""
    prior_weight: float = 1.0
    """Weight of the plan prior's own cross-entropy (0: trained through the planner only)."""

    def __post_init__(self) -> None:
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {ENCODERS}, not {self.encoder!r}")
        if self.horizon < 1 or self.inner_steps < 0 or self.mpc_inner_steps < 0:
            raise ValueError("horizon must be >= 1 and inner steps >= 0")
        self.inner_lr = tuple(float(x) for x in self.inner_lr)  # type: ignore[assignment]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["inner_lr"] = list(self.inner_lr)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "UPNConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        kw: dict[str, Any] = {k: (tuple(v) if k == "inner_lr" else v) for k, v in d.items() if k in known}
        return cls(**kw)


class PixelEncoder(nn.Module):
    """A small conv encoder (UPN baselines): (B, 3, S, S) in [0, 1] -> (B, feature_dim)."""

    def __init__(self, image_size: int, feature_dim: int, width: int = 32) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c, s = 3, image_size
        for out in (width, width * 2, width * 2, width * 4):
            layers += [nn.Conv2d(c, out, 4, 2, 1), nn.SiLU()]
            c, s = out, s // 2
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Linear(c * s * s, feature_dim)

    def forward(self, x: Tensor) -> Tensor:
        return self.fc(self.conv(x).flatten(1))


def mlp(*sizes: int) -> nn.Sequential:
    """Linear layers of the given sizes with SiLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers += [nn.Linear(a, b)] + ([nn.SiLU()] if i < len(sizes) - 2 else [])
    return nn.Sequential(*layers)


class LatentDynamics(nn.Module):
    """M(z, a): residual next-latent from the latent and a (relaxed) one-hot action."""

    def __init__(self, latent_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.net = mlp(latent_dim + N_ACTIONS, hidden_dim, hidden_dim, latent_dim)

    def forward(self, z: Tensor, a: Tensor) -> Tensor:
        return z + self.net(torch.cat([z, a], dim=-1))


class UPN(nn.Module):
    """Encoder + latent dynamics + gradient-descent planner."""

    feature_mean: Tensor
    feature_std: Tensor

    def __init__(self, config: UPNConfig) -> None:
        super().__init__()
        self.config = config
        self.pixel_encoder: nn.Module | None = None
        self.embed: nn.Module | None = None
        if config.encoder == "pixels":
            self.pixel_encoder = PixelEncoder(config.image_size, config.feature_dim)
        if config.encoder == "pixels" or config.learn_latent:
            self.embed = mlp(config.feature_dim, config.hidden_dim, config.latent_dim)
        # Feature standardisation (features encoder): set from the training set.
        self.register_buffer("feature_mean", torch.zeros(config.feature_dim))
        self.register_buffer("feature_std", torch.ones(config.feature_dim))
        self.dynamics = LatentDynamics(self.latent_dim, config.hidden_dim)
        # Plan prior (plan_prior): (z0, z_goal, z_goal - z0) -> H x A initial plan logits.
        self.prior: nn.Module | None = None
        if config.plan_prior:
            self.prior = mlp(3 * self.latent_dim, config.hidden_dim, config.hidden_dim, config.horizon * N_ACTIONS)
        # Horizon head: how many steps separate z0 from z_goal (0..H; H = "H or more").
        self.horizon_head = mlp(2 * self.latent_dim, config.hidden_dim, config.horizon + 1)

    @property
    def latent_dim(self) -> int:
        c = self.config
        return c.latent_dim if c.encoder == "pixels" or c.learn_latent else c.feature_dim

    def set_feature_stats(self, features: Tensor) -> None:
        """Standardise FDN features with the mean and std of (N, d) training features."""
        self.feature_mean.copy_(features.mean(0))
        self.feature_std.copy_(features.std(0).clamp(min=1e-3))

    # -- encoding and rollout ---------------------------------------------------

    def encode(self, x: Tensor) -> Tensor:
        """Features (B, feature_dim) or images (B, 3, S, S) in [0, 1] -> latents (B, D)."""
        if self.pixel_encoder is not None and self.embed is not None:
            return self.embed(self.pixel_encoder(x))
        z = (x - self.feature_mean) / self.feature_std
        return self.embed(z) if self.embed is not None else z

    def rollout(self, z0: Tensor, actions: Tensor) -> Tensor:
        """z0 (B, D), actions (B, T, A) relaxed one-hot -> latents (B, T+1, D), z0 first."""
        zs = [z0]
        for t in range(actions.shape[1]):
            zs.append(self.dynamics(zs[-1], actions[:, t]))
        return torch.stack(zs, dim=1)

    def plan_loss(self, z0: Tensor, logits: Tensor, z_goal: Tensor, horizon: Tensor) -> Tensor:
        """Per-sample Huber loss (summed over latent dims) between the latent predicted
        after `horizon[b]` steps of softmax(logits) and the goal latent: (B,)."""
        b = torch.arange(z0.shape[0], device=z0.device)
        return self._horizon_loss(self.rollout(z0, logits.softmax(-1)), z_goal, horizon, b)

    def _horizon_loss(self, traj: Tensor, z_goal: Tensor, horizon: Tensor, b: Tensor) -> Tensor:
        z_h = traj[b, horizon]  # (B, D): the latent at each sample's own horizon
        return F.huber_loss(z_h, z_goal, reduction="none", delta=self.config.huber_delta).sum(-1)

    # -- the planner ------------------------------------------------------------

    def prior_logits(self, z0: Tensor, z_goal: Tensor) -> Tensor | None:
        """The plan prior's initial logits (B, H, A), or None without a prior."""
        if self.prior is None:
            return None
        out = self.prior(torch.cat([z0, z_goal, z_goal - z0], dim=-1))
        return out.view(z0.shape[0], self.config.horizon, N_ACTIONS)

    def plan(
        self,
        z0: Tensor,
        z_goal: Tensor,
        horizon: Tensor,
        *,
        steps: int | None = None,
        create_graph: bool = False,
        init_logits: Tensor | None = None,
    ) -> tuple[Tensor, list[Tensor]]:
        """Inner gradient descent on the plan loss. Returns the final plan logits
        (B, H, A) and the mean plan loss before each update and after the last.

        Each sample's loss depends only on its own plan, so summing over the batch
        gives every sample its own gradient, independent of the batch size. With
        `create_graph` the updates stay differentiable (training); without it the
        model's parameters are left untouched (MPC).
        """
        cfg = self.config
        steps = cfg.inner_steps if steps is None else steps
        B, H = z0.shape[0], cfg.horizon
        if init_logits is None:
            init_logits = self.prior_logits(z0, z_goal)
        logits = init_logits.clone() if init_logits is not None else torch.zeros(B, H, N_ACTIONS, device=z0.device)
        if not logits.requires_grad:
            logits.requires_grad_(True)
        b = torch.arange(B, device=z0.device)
        losses: list[Tensor] = []
        with torch.enable_grad():
            for k in range(steps):
                loss = self._horizon_loss(self.rollout(z0, logits.softmax(-1)), z_goal, horizon, b)
                losses.append(loss.detach().mean())
                (grad,) = torch.autograd.grad(loss.sum(), logits, create_graph=create_graph)
                lr = cfg.inner_lr[0] if k < (steps + 1) // 2 else cfg.inner_lr[1]
                logits = logits - lr * grad.clamp(-cfg.grad_clip, cfg.grad_clip)
                if not create_graph:
                    logits = logits.detach().requires_grad_(True)
            final = self._horizon_loss(self.rollout(z0, logits.softmax(-1)), z_goal, horizon, b)
            losses.append(final.detach().mean())
        return (logits if create_graph else logits.detach()), losses

    # -- the training objective ---------------------------------------------------

    def horizon_logits(self, z0: Tensor, z_goal: Tensor) -> Tensor:
        """(B, H+1) logits of the number of steps from z0 to z_goal."""
        return self.horizon_head(torch.cat([z0, z_goal], dim=-1))

    def imitation_loss(
        self,
        start: Tensor,
        goal: Tensor,
        actions: Tensor,
        horizon: Tensor,
        distance: Tensor | None = None,
        *,
        plan_samples: int | None = None,
    ) -> tuple[Tensor, dict[str, float]]:
        """Outer loss on a batch of windows: start/goal inputs (B, ...), expert actions
        (B, H) long (anything past the horizon is ignored), horizon (B,) in 1..H, and
        the steps that really separate start and goal (B,) for the horizon head
        (default: the non-STAY actions of the window; sub-paths of shortest paths
        are shortest paths, so for expert demos this is the optimal distance).

        `plan_samples`: run the (costly, differentiated) inner planner on the first n
        samples only; the cheap heads (plan prior, horizon, dynamics) see all B.

        Returns the loss and metrics (masked CE, plan-action accuracy, dynamics loss).
        """
        cfg = self.config
        z0, zg = self.encode(start), self.encode(goal)
        n = z0.shape[0] if plan_samples is None else max(1, min(plan_samples, z0.shape[0]))
        mask = horizon_mask(horizon, cfg.horizon)  # (B, H) bool
        prior = self.prior_logits(z0, zg)
        logits, plan_losses = self.plan(
            z0[:n], zg[:n], horizon[:n], create_graph=True, init_logits=None if prior is None else prior[:n]
        )
        ce = masked_cross_entropy(logits, actions[:n], mask[:n])
        loss = ce
        prior_ce = torch.zeros((), device=z0.device)
        if prior is not None:
            prior_ce = masked_cross_entropy(prior, actions, mask)
            loss = loss + cfg.prior_weight * prior_ce
        dyn = torch.zeros((), device=z0.device)
        if cfg.dynamics_weight > 0 and cfg.encoder == "features" and not cfg.learn_latent:
            onehot = F.one_hot(actions.clamp(0, N_ACTIONS - 1), N_ACTIONS).float()
            b = torch.arange(z0.shape[0], device=z0.device)
            dyn = self._horizon_loss(self.rollout(z0, onehot), zg, horizon, b).mean()
            loss = loss + cfg.dynamics_weight * dyn
        h_acc = torch.zeros(())
        if cfg.predict_horizon:
            if distance is None:
                distance = ((actions != int(Action.STAY)) & mask).sum(-1)
            h_logits = self.horizon_logits(z0, zg)
            loss = loss + cfg.horizon_weight * F.cross_entropy(h_logits, distance.clamp(0, cfg.horizon))
            h_acc = (h_logits.argmax(-1) == distance.clamp(0, cfg.horizon)).float().mean().detach()
        with torch.no_grad():
            correct = (logits.argmax(-1) == actions[:n]) & mask[:n]
            acc = correct.sum().float() / mask[:n].sum().clamp(min=1)
        return loss, {
            "ce": float(ce.detach()),
            "acc": float(acc),
            "h_acc": float(h_acc),
            "dyn": float(dyn.detach()),
            "prior_ce": float(prior_ce.detach()),
            "plan_loss_first": float(plan_losses[0]),
            "plan_loss_last": float(plan_losses[-1]),
        }

    # -- MPC -------------------------------------------------------------------

    @torch.no_grad()
    def replan(self, z0: Tensor, z_goal: Tensor, *, steps: int | None = None) -> tuple[list[Action], float, int]:
        """One MPC replan from latent z0 (1, D) to z_goal (1, D).

        With the horizon head: plan for the predicted horizon h (0: STAY). Without:
        plan for every horizon 1..H at once (one batch), score each plan by rolling
        out its *discrete* actions, and keep the horizon whose final latent is
        closest to the goal (shorter wins ties); if staying put is closer than any
        plan, the plan is STAY. Returns (plan, confidence of its first action, h).
        """
        cfg = self.config
        H = cfg.horizon
        steps = cfg.mpc_inner_steps if steps is None else steps
        if cfg.predict_horizon:
            h = int(self.horizon_logits(z0, z_goal).argmax(-1)[0])
            if h == 0:
                return [Action.STAY] * H, 1.0, 0
            logits, _ = self.plan(z0, z_goal, torch.tensor([h], device=z0.device), steps=steps)
            plan = [Action(int(a)) for a in logits[0].argmax(-1)]
            return plan, float(logits[0, 0].softmax(-1).max()), h
        z0b, zgb = z0.expand(H, -1), z_goal.expand(H, -1)
        horizon = torch.arange(1, H + 1, device=z0.device)
        logits, _ = self.plan(z0b, zgb, horizon, steps=steps)
        discrete = logits.argmax(-1)  # (H, H)
        traj = self.rollout(z0b, F.one_hot(discrete, N_ACTIONS).float())
        b = torch.arange(H, device=z0.device)
        score = self._horizon_loss(traj, zgb, horizon, b)  # (H,)
        stay = F.huber_loss(z0[0], z_goal[0], reduction="sum", delta=cfg.huber_delta)
        score = score + 1e-3 * horizon.float()  # shorter plans win ties
        best = int(score.argmin())
        if float(stay) <= float(score[best]):
            return [Action.STAY] * H, 1.0, 0
        probs = logits[best, 0].softmax(-1)
        plan = [Action(int(a)) for a in discrete[best]]
        return plan, float(probs[int(discrete[best, 0])]), best + 1


def horizon_mask(horizon: Tensor, H: int) -> Tensor:
    """(B,) horizons -> (B, H) bool, True for the steps t < horizon[b]."""
    return torch.arange(H, device=horizon.device)[None, :] < horizon[:, None]


def masked_cross_entropy(logits: Tensor, actions: Tensor, mask: Tensor) -> Tensor:
    """Mean CE over the steps where `mask` is True; steps past the horizon carry
    no loss and no gradient, whatever their action value."""
    ce = F.cross_entropy(
        logits.reshape(-1, logits.shape[-1]), actions.clamp(0, N_ACTIONS - 1).reshape(-1), reduction="none"
    ).reshape(actions.shape)
    m = mask.float()
    return (ce * m).sum() / m.sum().clamp(min=1.0)


# -- loading (beside the model, so that inference imports no training code) ---------------------


def load_upn(path: str | Path, device: torch.device | str = "cpu") -> tuple[UPN, dict[str, Any]]:
    """A UPN checkpoint -> (model in eval mode on `device`, the whole checkpoint)."""
    from ...errors import CheckpointError
    from .checkpoint import load_checkpoint

    ckpt = load_checkpoint(path, "upn")
    model = UPN(UPNConfig.from_dict(ckpt["config"]))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as e:
        raise CheckpointError(f"{path}: UPN weights do not fit its config: {str(e).splitlines()[0]}") from None
    return model.to(device).eval(), ckpt
