"""The evaluation harness in the real sim: the success criterion is honest (an
oracle scores 100 %, a random policy scores the exactly computed chance level),
MPC executes one action per step, every episode is a replayable eval log."""

from __future__ import annotations

import json
import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import torch

from legnav.cli import main
from legnav.learning.models.checkpoint import save_checkpoint
from legnav.learning.evaluation.evaluate import EvalConfig, evaluate_policy, task_rng, wilson_interval, write_reports
from legnav.learning.models.fdn import FDN, preset
from legnav.learning.models.imitation import UPN, UPNConfig
from legnav.learning.policy import OraclePolicy, RandomPolicy, load_policy
from legnav.learning.train.imitation import ImitationTrainConfig, save_upn
from legnav.log import LogReader, read_steps
from legnav.schemas import Action, LogKind, Outcome, Source, topics
from legnav.sim import make_world


@pytest.fixture(scope="module")
def world():
    w = make_world("navworld", seed=0, image_size=64)
    yield w
    w.close()


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(50, 100)
    assert lo < 0.5 < hi and abs((hi - lo) - 0.19) < 0.01
    assert wilson_interval(0, 20)[0] == 0.0 and wilson_interval(0, 20)[1] > 0.1
    assert wilson_interval(20, 20)[1] == 1.0 and wilson_interval(20, 20)[0] < 0.9


def test_tasks_are_at_exact_distance_and_same_for_every_policy(world) -> None:
    a = [world.sample_task(task_rng(7, 3), 3) for _ in range(1)]
    r1, r2 = task_rng(7, 3), task_rng(7, 3)
    for _ in range(5):
        s, g = world.sample_task(r1, 3)
        assert (s, g) == world.sample_task(r2, 3)
        assert world.distance(s, g) == 3
    assert a[0] == world.sample_task(task_rng(7, 3), 3)


def test_oracle_scores_100_and_each_episode_is_an_eval_log(world, tmp_path: Path) -> None:
    cfg = EvalConfig(distances=(1, 4), episodes=4, seed=5, strips=1)
    report = evaluate_policy(world, OraclePolicy(world), cfg, tmp_path, name="oracle", progress=False)
    assert [s.success_rate for s in report.summaries] == [1.0, 1.0]
    assert all(e.steps == e.distance for e in report.episodes)  # the shortest path, no more
    logs = sorted((tmp_path / "logs" / "oracle").rglob("*.mcap"))
    assert len(logs) == 8
    log = next(p for p in logs if "d04" in str(p))
    with LogReader(log) as r:
        assert r.metadata.kind == LogKind.EVAL and r.metadata.extra["policy"] == "oracle"
        eps = [m for m, _ in r.decoded([topics.EPISODE])]
        outcomes = [msg.outcome for _, msg in r.decoded([topics.EPISODE])]
    assert outcomes == [Outcome.RUNNING, Outcome.SUCCESS] and len(eps) == 2
    steps = read_steps(log)
    assert len(steps) == 5  # 4 actions: 5 observations
    assert all("robot" in s.frames for s in steps)
    # four moves, then the oracle's own arrival decision (STAY) at the goal
    assert [s.action([Source.POLICY]) is not None for s in steps] == [True] * 5
    last = steps[-1].action([Source.POLICY])
    assert last is not None and last.action == Action.STAY
    assert all(e.stopped_at_goal for e in report.episodes)
    assert [s.stopped_rate for s in report.summaries] == [1.0, 1.0]
    # The last pose is the goal pose.
    ep = report.episodes[-1]
    assert ep.success and steps[-1].pose is not None
    assert (tmp_path / "strips").exists() and len(report.strips) == 2  # one success strip per distance
    md = write_reports(tmp_path, [report], cfg=cfg)
    text = md.read_text()
    assert "| oracle | reached | 100.0 %" in text and "| oracle | stopped at goal | 100.0 %" in text
    assert "strips/" in text
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["policies"]["oracle"]["summaries"][1]["successes"] == 4


def _chance(world, start, goal, limit: int) -> float:
    """Exact probability that uniformly random actions reach `goal` within `limit` steps."""

    @lru_cache(maxsize=None)
    def p(state, left: int) -> float:
        if state == goal:
            return 1.0
        if left == 0:
            return 0.0
        return sum(p(world.move(state, a)[0], left - 1) for a in Action) / len(Action)

    return p(start, limit)


def test_random_policy_scores_the_exact_chance_level(world, tmp_path: Path) -> None:
    cfg = EvalConfig(distances=(1,), episodes=150, seed=11, record=False, strips=0)
    report = evaluate_policy(world, RandomPolicy(seed=2), cfg, tmp_path, name="random", progress=False)
    rng = task_rng(cfg.seed, 1)
    chances = []
    for _ in range(cfg.episodes):
        s, g = world.sample_task(rng, 1)
        rng.integers(3)  # the harness draws the goal camera next
        chances.append(_chance(world, s, g, math.ceil(1.5)))
    expected = float(np.mean(chances))
    got = report.summaries[0].success_rate
    sd = math.sqrt(expected * (1 - expected) / cfg.episodes)
    assert 0.2 < expected < 0.5
    assert abs(got - expected) < 3.5 * sd, (got, expected)
    # ... and far from the oracle: the criterion is not trivially met.
    assert got < 0.6


def test_mpc_executes_exactly_one_action_per_step(world, tmp_path: Path) -> None:
    torch.manual_seed(0)
    fdn = FDN(preset("tiny"))
    fdn_path = save_checkpoint(tmp_path / "fdn.pt", "fdn", {"config": fdn.cfg.to_dict(), "model": fdn.state_dict()})
    upn = UPN(UPNConfig(feature_dim=32, image_size=32, horizon=4, hidden_dim=32))
    save_upn(tmp_path / "upn.pt", upn, ImitationTrainConfig(), fdn_path=fdn_path)
    policy = load_policy(tmp_path / "upn.pt", fdn=fdn_path, device="cpu")
    cfg = EvalConfig(distances=(3,), episodes=2, seed=3)
    report = evaluate_policy(world, policy, cfg, tmp_path / "eval", name="mpc", progress=False)
    total_steps = sum(e.steps for e in report.episodes)
    # one replan per executed step, and each episode's last observation asks only "arrived?"
    assert len(policy.latencies_s) == total_steps + len(report.episodes)
    for e in report.episodes:
        assert e.steps == (e.distance if e.success else e.step_limit) or e.success
        steps = read_steps(e.log)
        acts = [s.action([Source.POLICY]) for s in steps if s.action([Source.POLICY])]
        assert len(acts) == e.steps and [a.action.name for a in acts] == e.actions
        assert all(0.0 <= a.confidence <= 1.0 for a in acts)
    assert report.summaries[0].latency_p99_ms is not None


def test_cli_eval_oracle_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "eval"
    assert (
        main(
            [
                "eval",
                "--world",
                "navworld",
                "--policy",
                "oracle",
                "--distance",
                "2",
                "--episodes",
                "2",
                "--seed",
                "1",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert "| oracle | reached | 100.0 %" in (out / "report.md").read_text()
    assert len(list((out / "logs").rglob("*.mcap"))) == 2
    capsys.readouterr()
    assert main(["eval", "--world", "navworld", "--policy", str(tmp_path / "nope.pt"), "-o", str(out)]) == 2
    assert "nope.pt" in capsys.readouterr().err
    assert main(["eval", "--world", "navworld", "-o", str(out)]) == 2
    assert "--policy" in capsys.readouterr().err
    assert main(["eval", "--world", "navworld", "--policy", "oracle", "--distance", "0", "-o", str(out)]) == 2
    assert "argument --distance" in capsys.readouterr().err
