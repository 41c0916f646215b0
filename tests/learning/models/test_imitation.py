"""The UPN model: the inner planner, the horizon mask, the outer loss."""

from __future__ import annotations

import pytest
import torch

from legnav.learning.models.imitation import UPN, UPNConfig, horizon_mask, masked_cross_entropy
from legnav.schemas import Action


def _model(**kw) -> UPN:
    torch.manual_seed(0)
    return UPN(UPNConfig(feature_dim=16, hidden_dim=32, horizon=5, **kw))


def _fit(model: UPN, start, goal, actions, horizon, steps: int = 60) -> tuple[dict[str, float], dict[str, float]]:
    """Outer Adam steps on one fixed batch: the first and the last step's metrics."""
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    first: dict[str, float] = {}
    for _ in range(steps):
        loss, m = model.imitation_loss(start, goal, actions, horizon)
        first = first or m
        opt.zero_grad()
        loss.backward()
        opt.step()
    return first, m


def test_inner_planner_lowers_plan_loss_on_a_fixed_model() -> None:
    model = _model().eval()
    with torch.no_grad():  # a fixed model whose actions matter
        for p in model.dynamics.parameters():
            p.mul_(3)
    before = [p.detach().clone() for p in model.parameters()]
    z0 = model.encode(torch.randn(6, 16))
    # A reachable goal: roll random discrete actions through the model itself.
    acts = torch.randint(0, 5, (6, 5))
    zg = model.rollout(z0, torch.nn.functional.one_hot(acts, 5).float())[:, 3].detach()
    horizon = torch.full((6,), 3)
    logits, losses = model.plan(z0.detach(), zg, horizon, steps=20)
    assert losses[-1] < 0.1 * losses[0], losses
    assert all(b <= a * 1.01 for a, b in zip(losses, losses[1:])), losses
    direct = model.plan_loss(z0.detach(), logits, zg, horizon).mean().detach()
    assert abs(float(direct) - float(losses[-1])) < 1e-4
    # The planner changes the plan, never the model.
    assert all(torch.equal(a, b.detach()) for a, b in zip(before, model.parameters()))


def test_plan_gradient_is_per_sample_and_ignores_steps_past_the_horizon() -> None:
    model = _model()
    z0 = model.encode(torch.randn(2, 16)).detach()
    zg = model.encode(torch.randn(2, 16)).detach()
    logits = torch.zeros(2, 5, 5, requires_grad=True)
    loss = model.plan_loss(z0, logits, zg, torch.tensor([2, 4]))
    (g,) = torch.autograd.grad(loss.sum(), logits)
    assert g[0, :2].abs().sum() > 0 and g[0, 2:].abs().sum() == 0
    assert g[1, :4].abs().sum() > 0 and g[1, 4:].abs().sum() == 0


def test_mask_ignores_steps_past_the_horizon() -> None:
    mask = horizon_mask(torch.tensor([1, 3]), 4)
    assert mask.tolist() == [[True, False, False, False], [True, True, True, False]]
    logits = torch.randn(2, 4, 5, requires_grad=True)
    a = torch.tensor([[0, 1, 2, 3], [4, 3, 2, 1]])
    b = a.clone()
    b[0, 1:] = torch.tensor([4, 4, 4])  # change only steps past the horizon
    b[1, 3] = 0
    ce_a, ce_b = masked_cross_entropy(logits, a, mask), masked_cross_entropy(logits, b, mask)
    assert torch.allclose(ce_a, ce_b)
    (g,) = torch.autograd.grad(ce_a, logits)
    assert g[0, 1:].abs().sum() == 0 and g[1, 3].abs().sum() == 0
    assert g[0, 0].abs().sum() > 0
    # ... and the loss does see the steps inside the horizon.
    c = a.clone()
    c[1, 0] = 0
    assert not torch.allclose(ce_a, masked_cross_entropy(logits, c, mask))


@pytest.mark.parametrize("learn_latent", [False, True])
def test_outer_loss_trains_the_planner_to_imitate(learn_latent: bool) -> None:
    """A few outer steps on a fixed batch raise the planned-action accuracy, planning
    in the feature space or in a learnt latent on top of it."""
    model = _model(inner_steps=2, learn_latent=learn_latent, latent_dim=24)
    assert model.encode(torch.randn(3, 16)).shape == (3, 24 if learn_latent else 16)
    g = torch.Generator().manual_seed(1)
    start, goal = torch.randn(8, 16, generator=g), torch.randn(8, 16, generator=g)
    actions = torch.randint(0, 5, (8, 5), generator=g)
    horizon = torch.randint(1, 6, (8,), generator=g)
    first, m = _fit(model, start, goal, actions, horizon)
    assert m["ce"] < 0.8 * first["ce"], (first, m)
    assert m["acc"] > first["acc"] + 0.2, (first, m)
    if learn_latent:  # the goal-prediction loss would collapse a learnt latent: it is off
        assert m["dyn"] == 0.0
    else:
        assert m["dyn"] > 0.0


def test_plan_prior_is_the_planners_start_and_learns_from_both_losses() -> None:
    """With a plan prior and no inner steps the plan *is* the prior's; with inner
    steps it is refined away from it; training lowers the prior's own CE and the
    outer loss reaches the prior through the planner."""
    model = _model(inner_steps=2, plan_prior=True)
    g = torch.Generator().manual_seed(2)
    start, goal = torch.randn(8, 16, generator=g), torch.randn(8, 16, generator=g)
    z0, zg = model.encode(start), model.encode(goal)
    h = torch.full((8,), 5)
    prior = model.prior_logits(z0, zg)
    assert prior is not None and prior.shape == (8, 5, len(Action))
    assert torch.equal(model.plan(z0, zg, h, steps=0)[0], prior.detach())
    assert not torch.allclose(model.plan(z0, zg, h, steps=2)[0], prior.detach())
    assert _model().prior_logits(z0, zg) is None  # off by default

    actions = torch.randint(0, 5, (8, 5), generator=g)
    # The outer CE alone (prior weight 0) gives the prior a gradient, through the plan.
    only_outer = _model(inner_steps=2, plan_prior=True, prior_weight=0.0)
    loss, _ = only_outer.imitation_loss(start, goal, actions, h)
    loss.backward()
    assert only_outer.prior is not None
    assert sum(float(p.grad.abs().sum()) for p in only_outer.prior.parameters()) > 0
    first, m = _fit(model, start, goal, actions, h)
    assert m["prior_ce"] < 0.5 * first["prior_ce"], (first, m)
    assert m["acc"] > first["acc"] + 0.3, (first, m)


def test_replan_search_mode_returns_a_full_plan_and_stays_at_the_goal() -> None:
    model = _model(predict_horizon=False).eval()
    z = model.encode(torch.randn(1, 16)).detach()
    plan, conf, h = model.replan(z, z)
    assert plan == [Action.STAY] * 5 and h == 0 and conf == 1.0
    zg = model.encode(torch.randn(1, 16)).detach()
    plan, conf, h = model.replan(z, zg)
    assert len(plan) == 5 and all(isinstance(a, Action) for a in plan) and 0.0 <= conf <= 1.0 and h >= 1


def test_replan_plans_for_the_predicted_horizon() -> None:
    model = _model().eval()
    z, zg = torch.randn(1, 16), torch.randn(1, 16)
    last = model.horizon_head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        last.bias[0] = 10.0  # "already there"
    plan, conf, h = model.replan(z, zg)
    assert (plan, conf, h) == ([Action.STAY] * 5, 1.0, 0)
    with torch.no_grad():
        last.bias[0], last.bias[3] = 0.0, 10.0
    plan, conf, h = model.replan(z, zg)
    assert h == 3 and len(plan) == 5 and 0.2 <= conf <= 1.0


def test_horizon_head_learns_the_distance() -> None:
    model = _model(dynamics_weight=0.0, inner_steps=1)
    g = torch.Generator().manual_seed(2)
    start, goal = torch.randn(16, 16, generator=g), torch.randn(16, 16, generator=g)
    actions = torch.randint(0, 4, (16, 5), generator=g)  # no STAY: the distance is the horizon
    horizon = torch.randint(1, 6, (16,), generator=g)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(40):
        loss, m = model.imitation_loss(start, goal, actions, horizon)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert m["h_acc"] > 0.8


def test_pixel_encoder_variant_runs() -> None:
    torch.manual_seed(0)
    model = UPN(UPNConfig(encoder="pixels", feature_dim=32, image_size=32, latent_dim=8, hidden_dim=16, horizon=3))
    x = torch.rand(4, 3, 32, 32)
    loss, _ = model.imitation_loss(x, x.flip(0), torch.randint(0, 5, (4, 3)), torch.tensor([1, 2, 3, 3]))
    loss.backward()
    assert model.pixel_encoder is not None and model.pixel_encoder.fc.weight.grad is not None
