"""`legnav eval fdn --all-states`: proxy metrics of state features on real sim logs of every camera."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from legnav.cli import main
from legnav.learning.data.datasets import StepTable
from legnav.learning.evaluation.feature_proxies import all_states_report, default_held_out, pose_probe
from legnav.sim import make_world
from legnav.sim.collect import collect_demos


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """60 four-step NavWorld demos with every camera (64 px), and two each with only
    the human or only the robot camera; rendered into a private cache."""
    root = tmp_path_factory.mktemp("proxies")
    mp = pytest.MonkeyPatch()
    mp.setenv("LEGNAV_CACHE_DIR", str(root / "cache"))
    world = make_world("navworld", image_size=64)
    try:
        collect_demos(world, root / "all", n=60, steps=4, seed=0, rig="all", progress=False)
        collect_demos(world, root / "human", n=2, steps=3, seed=0, rig="human", progress=False)
        collect_demos(world, root / "robot", n=2, steps=3, seed=0, rig="robot", progress=False)
    finally:
        world.close()
    yield {"all": root / "all", "human": root / "human", "robot": root / "robot", "root": root}
    mp.undo()


def test_pixels_command_reports_all_states_retrieval_probe_and_throughput(logs, capsys) -> None:
    capsys.readouterr()
    argv = ["eval", "fdn", "--all-states", "--pixels", "16", str(logs["all"]), "--json", "--quiet", "--threads", "1"]
    assert main(argv) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["held_out_episodes"] == 12 and r["episodes"] == 60  # indices 0, 5, ..., 55
    assert set(r["retrieval"]) == {"head", "chest", "waist", "pooled"}
    for m in r["retrieval"].values():
        assert 0 <= m["exact"] <= m["one_move"] <= 1 and 0 <= m["exact"] <= m["covered"] <= 1
        assert m["queries"] == 12 * 5
    assert r["retrieval"]["pooled"]["gallery"] == 3 * r["retrieval"]["head"]["gallery"] == 3 * 60 * 5
    assert r["encode"]["images"] == 60 * 5 * 4 and r["encode"]["images_per_s"] > 0
    for cam in ("robot", "human"):
        assert set(r["probe"][cam]) >= {"r2_x", "r2_y", "r2_heading", "median_position_error_m"}

    assert main([a for a in argv if a != "--json"]) == 0  # the table
    out = capsys.readouterr().out
    assert "pooled" in out and "R2 yaw" in out and "img/s" in out

    # Pixels beat a deliberately useless feature (a constant), on the same table. (A 2x2 colour
    # feature is not useless here: the waist camera's view of a state is close to the robot's.)
    table = StepTable.load([logs["all"]], size=16, progress=False)
    world = make_world("navworld", image_size=64)
    try:
        useless = all_states_report(table, lambda im: np.ones((len(im), 3), np.float32), world=world)
    finally:
        world.close()
    for key in ("exact", "one_move"):
        assert r["retrieval"]["pooled"][key] > useless["retrieval"]["pooled"][key] + 0.1
    assert r["probe"]["robot"]["r2_heading"] > useless["probe"]["robot"]["r2_heading"] + 0.3


def test_probe_of_the_pose_itself_is_exact() -> None:
    rng = np.random.default_rng(0)
    pose = np.stack([rng.uniform(-2, 2, 400), rng.uniform(-2, 2, 400), rng.uniform(-np.pi, np.pi, 400)], 1)
    feats = np.stack([pose[:, 0], pose[:, 1], np.cos(pose[:, 2]), np.sin(pose[:, 2])], 1)
    noise = rng.normal(size=(400, 20))  # dimensions that carry nothing
    x = np.concatenate([feats, 0.1 * noise], 1)
    train, test = slice(0, 300), slice(300, 400)
    r = pose_probe(x[train], pose[train], {"test": (x[test], pose[test])}, train_groups=np.arange(300) // 10)
    m = r["test"]
    assert m["r2_x"] > 0.99 and m["r2_y"] > 0.99 and m["r2_heading"] > 0.99
    assert m["median_position_error_m"] < 0.05 and m["median_heading_error_deg"] < 2
    # More dimensions than rows: the dual form gives the same answer.
    wide = np.concatenate([x, np.zeros((400, 400))], 1)
    r2 = pose_probe(wide[train], pose[train], {"test": (wide[test], pose[test])}, ridge=r["ridge"])
    assert r2["test"]["r2_x"] == pytest.approx(m["r2_x"], abs=1e-4)


def test_fdn_all_states_uses_the_checkpoint_and_records_training_rate(logs, capsys) -> None:
    from legnav.learning.train.fdn import TrainFDNOptions, train_fdn

    fdn = logs["root"] / "fdn.pt"
    others = [str(p) for p in sorted(logs["all"].glob("*.mcap")) if int(p.stem[3:]) % 5]  # not the held-out ones
    train_fdn(TrainFDNOptions(logs=others, output=fdn, preset="tiny", steps=3, progress=False, threads=1))
    capsys.readouterr()
    assert main(["eval", "fdn", "--all-states", "--fdn", str(fdn), str(logs["all"]), "--json", "--quiet"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["dim"] == 32 and r["train"]["img_per_s"] > 0 and r["train"]["step"] == 3
    assert r["held_out_episodes"] == 12  # index % 5 == 0, none of which the FDN trained on
    assert 0 <= r["retrieval"]["pooled"]["exact"] <= 1


@pytest.mark.parametrize("case", ["human", "robot", "nothing", "both"])
def test_bad_input_is_one_line_and_exit_2(logs, capsys, case) -> None:
    argv = {
        "human": ["--pixels", "16", str(logs["human"])],
        "robot": ["--pixels", "16", str(logs["robot"])],
        "nothing": [str(logs["all"])],
        "both": ["--pixels", "16", "--fdn", str(logs["root"] / "x.pt"), str(logs["all"])],
    }[case]
    capsys.readouterr()
    assert main(["eval", "fdn", "--all-states", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("legnav: error:")
    assert {"human": "robot camera", "robot": "human camera", "nothing": "--fdn", "both": "one of them"}[case] in err[0]


def test_default_held_out_is_every_fifth_episode() -> None:
    eps = [f"ep_{i:06d}.mcap@abcd#{i}" for i in range(12)]
    assert default_held_out(eps) == [eps[0], eps[5], eps[10]]
