"""Training the UPN from real demo logs, loading it as the MPC policy, and the
policy contract: one replan per act, the executed action is the plan's first."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from legnav.cli import main
from legnav.errors import CheckpointError, UsageError
from legnav.learning.models.checkpoint import save_checkpoint
from legnav.learning.models.fdn import FDN, preset
from legnav.learning.models.imitation import UPNConfig
from legnav.learning.models.mpc import MPCPolicy
from legnav.learning.policy import Policy, PolicyDecision, RandomPolicy, load_policy
from toy_world import ToyState, ToyWorld
from legnav.learning.models.imitation import load_upn
from legnav.learning.train.imitation import ImitationTrainConfig, train_imitation
from legnav.schemas import Action


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("upn")
    world = ToyWorld(n=4, image_size=32)
    demos = world.write_demos(root / "logs" / "demos.mcap", episodes=6, seed=0)
    torch.manual_seed(0)
    fdn = FDN(preset("tiny"))
    fdn_path = save_checkpoint(root / "fdn.pt", "fdn", {"config": fdn.cfg.to_dict(), "model": fdn.state_dict()})
    upn_path = root / "upn.pt"
    result = train_imitation(
        [demos.parent],
        upn_path,
        fdn_path=fdn_path,
        model_cfg=UPNConfig(horizon=4, hidden_dim=32),
        cfg=ImitationTrainConfig(steps=15, batch_size=8),
        cache_dir=root / "cache",
        progress=False,
    )
    return {"root": root, "fdn": fdn_path, "upn": upn_path, "demos": demos, "result": result}  # type: ignore[dict-item]


def test_training_writes_a_loadable_checkpoint(trained: dict) -> None:
    model, ckpt = load_upn(trained["upn"])
    assert model.config.encoder == "features" and model.config.feature_dim == 32 and model.config.horizon == 4
    assert ckpt["train"]["labels"] == "expert"
    assert set(ckpt["train"]["cameras"]) == {"head", "chest", "waist"}  # human cameras only: zero-shot
    assert trained["result"]["windows"] > 0 and 0.0 <= trained["result"]["train_acc"] <= 1.0
    # feature standardisation came from the data, not the defaults
    assert not torch.allclose(model.feature_std, torch.ones_like(model.feature_std))


def test_mpc_executes_the_first_action_of_a_full_replan_each_step(trained: dict) -> None:
    policy = load_policy(trained["upn"], fdn=trained["fdn"], device="cpu")
    assert isinstance(policy, MPCPolicy) and isinstance(policy, Policy)
    world = ToyWorld(n=4, image_size=32)
    s, goal = ToyState(0, 0, 0), ToyState(2, 1, 3)
    policy.set_goal(world.render(goal, "chest"))
    for k in range(4):
        d = policy.act(world.render(s, "robot"))
        assert isinstance(d, PolicyDecision) and isinstance(d.action, Action)
        assert len(d.plan) == 4 and d.action == d.plan[0]
        assert 0.0 <= d.confidence <= 1.0 and d.latency_s > 0
        assert len(policy.latencies_s) == k + 1  # exactly one replan per act
        s, _ = world.move(s, d.action)
    # a 64 px image is resized to the model's input size, not rejected
    assert isinstance(policy.act(np.zeros((64, 64, 3), np.uint8)).action, Action)


def test_bad_inputs_are_clear_errors(trained: dict, tmp_path: Path) -> None:
    policy = load_policy(trained["upn"], fdn=trained["fdn"], device="cpu")
    with pytest.raises(UsageError, match="before set_goal"):
        policy.act(np.zeros((32, 32, 3), np.uint8))
    with pytest.raises(UsageError, match="uint8 RGB"):
        policy.set_goal(np.zeros((32, 32), np.float32))
    with pytest.raises(CheckpointError):
        load_policy(trained["fdn"])  # an FDN is not a UPN
    bad = tmp_path / "junk.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError):
        load_policy(bad)


def test_random_policy_is_seeded_and_uniform() -> None:
    a = [RandomPolicy(3).act(np.zeros((8, 8, 3), np.uint8)).action for _ in range(1)]
    p, q = RandomPolicy(3), RandomPolicy(3)
    xs = [p.act(np.zeros((8, 8, 3), np.uint8)).action for _ in range(500)]
    ys = [q.act(np.zeros((8, 8, 3), np.uint8)).action for _ in range(500)]
    assert xs == ys and a[0] == xs[0]
    counts = np.bincount([int(x) for x in xs], minlength=5)
    assert counts.min() > 60  # every action drawn, roughly 100 each


def test_cli_train_imitation_errors_and_pixels(trained: dict, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert (
        main(
            [
                "train",
                "imitation",
                str(trained["demos"]),
                "-o",
                str(tmp_path / "u.pt"),
                "--labels",
                "idm",
                "--steps",
                "2",
                "--cache-dir",
                str(trained["root"] / "cache"),
            ]
        )
        == 2
    )
    assert "no imitation windows with idm actions" in capsys.readouterr().err
    assert main(["train", "imitation", str(tmp_path / "missing"), "-o", str(tmp_path / "u.pt")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["train", "imitation", str(trained["demos"]), "-o", str(tmp_path / "u.pt"), "--inner-lr", "0.5"]) == 2
    assert "argument --inner-lr: expected 2 comma-separated values" in capsys.readouterr().err
    assert (
        main(
            [
                "train",
                "imitation",
                str(trained["demos"]),
                "-o",
                str(tmp_path / "px.pt"),
                "--steps",
                "3",
                "--image-size",
                "32",
                "--horizon",
                "3",
                "--cache-dir",
                str(trained["root"] / "cache"),
                "--plan-prior",
                "--inner-lr",
                "0.05,0.025",
                "--prior-batch-size",
                "16",
            ]
        )
        == 0
    )
    model, _ = load_upn(tmp_path / "px.pt")
    assert model.config.encoder == "pixels"
    assert model.config.plan_prior and model.prior is not None and model.config.inner_lr == (0.05, 0.025)
    policy = load_policy(tmp_path / "px.pt")
    policy.set_goal(np.zeros((32, 32, 3), np.uint8))
    assert len(policy.act(np.zeros((32, 32, 3), np.uint8)).plan) == 3
