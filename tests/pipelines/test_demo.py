"""`legnav demo`, `legnav experiment paper`: help, flag errors, the tables, and (slow)
the whole demo pipeline end to end at a tiny scale."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from legnav.cli import main
from legnav.flags import options_from
from legnav.pipelines.demo import DEMO, DemoOptions
from legnav.pipelines.experiment import PAPER, ExperimentConfig, ExperimentOptions, write_tables
from legnav.pipelines.stages import Stages, save_config


@pytest.mark.parametrize(
    "argv, example",
    [
        (["demo", "--help"], "legnav demo -o demo/"),
        (["experiment", "--help"], "legnav experiment paper --world navworld -o results/"),
        (["train", "imitation", "--help"], "legnav train imitation --fdn fdn.pt"),
        (["eval", "--help"], "legnav eval --world navworld --fdn fdn.pt --policy upn.pt"),
    ],
)
def test_help_shows_a_real_example(argv: list[str], example: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    assert example in capsys.readouterr().out


def test_a_bad_budget_is_exit_2() -> None:
    assert main(["experiment", "paper", "--world", "navworld", "-o", "/tmp/x", "--budget", "soon"]) == 2


def _parse(argv: list[str]):
    from legnav.cli import build_parser

    return build_parser().parse_args(argv)


def test_experiment_flags_are_the_config_fields() -> None:
    args = _parse(["experiment", "paper", "-o", "r", "--budget", "90m", "--chains", "map", "--demos", "5,3"])
    opts = options_from(ExperimentOptions, args)
    cfg = opts.config()
    assert type(cfg) is ExperimentConfig and opts.world == "navworld" and opts.output == Path("r")
    assert cfg.budget_cpu_s == 5400 and cfg.chains == ("map",) and cfg.demos == (3, 5)
    assert cfg.world_seed == 0 and cfg.eval_seed == 1000 and cfg.realism.is_exact
    assert main(["experiment", "paper", "-o", "/tmp/x", "--chains", ","]) == 2


def test_demo_seed_reaches_the_world_and_the_evaluation_tasks(tmp_path: Path) -> None:
    default = options_from(DemoOptions, _parse(["demo", "-o", "d"])).config()
    assert default == DEMO and (default.seed, default.world_seed, default.eval_seed) == (0, 0, 1000)
    cfg = options_from(DemoOptions, _parse(["demo", "-o", "d", "--seed", "3", "--realism", "exact"])).config()
    assert (cfg.seed, cfg.world_seed, cfg.eval_seed) == (3, 3, 1003) and cfg.realism.is_exact
    assert cfg.demos == DEMO.demos and cfg.distances == DEMO.distances
    saved = json.loads(save_config(tmp_path / "config.json", cfg).read_text())
    assert saved["world_seed"] == 3 and saved["eval_seed"] == 1003 and saved["realism_spec"] == "exact"


def test_tables_put_the_papers_numbers_beside_ours(tmp_path: Path) -> None:
    cfg = ExperimentConfig(budget_cpu_s=600, episodes=10)
    stages = Stages(tmp_path)
    stages.run("fdn_cycle", tmp_path, lambda: {"step": 3})

    def s(rate: float) -> dict:
        return {"success_rate": rate, "ci95": [max(0, rate - 0.2), min(1, rate + 0.2)]}

    reports = {
        "ours_500": {"2": s(0.9), "4": s(0.6), "5": s(0.5), "10": s(0.3)},
        "UPN": {"4": s(0.65)},
        "UPN-PerspChange": {"4": s(0.1)},
        "ours_100": {"10": s(0.2)},
        "map_500": {"2": s(0.8), "4": s(0.7), "5": s(0.6), "10": s(0.4)},
        "map_300": {"10": s(0.35)},
    }
    md = write_tables(tmp_path, "navworld", reports, stages, cfg).read_text()
    for title in ("Table I", "Table II", "Table III", "Table IV"):
        assert f"## {title}" in md
    assert f"{PAPER['I']['navworld'][2]:.2f} % / 90.0 % [70–100]" in md
    assert "58.00 % / 65.0 %" in md and "7.88 % / 10.0 %" in md
    assert f"| navworld, ours (map) | {PAPER['I']['navworld'][2]:.2f} % / 80.0 %" in md
    assert f"{PAPER['II']['navworld'][300]:.2f} % / 35.0 %" in md and "54.55 % / 70.0 %" in md
    assert "| fdn_cycle |" in md
    # a summary with the policy's own arrival shows it first, reached beside it
    reports["map_500"]["5"] |= {"stopped_rate": 0.45, "stopped_ci95": [0.35, 0.55]}
    md = write_tables(tmp_path, "navworld", reports, stages, cfg).read_text()
    assert f"{PAPER['I']['navworld'][5]:.2f} % / 45.0 % [35–55] (reached 60.0 %)" in md
    data = json.loads((tmp_path / "tables.json").read_text())
    assert data["ours"]["UPN"]["4"]["success_rate"] == 0.65


@pytest.mark.slow
def test_demo_runs_end_to_end_at_tiny_scale(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader  # noqa: F401 - read the .rrd back below

    import dataclasses

    from legnav.pipelines.demo import run_demo

    cfg = dataclasses.replace(DEMO, demos=(30,), demo_steps=6, walks=10, map_idm_steps=40, distances=(1, 2), episodes=3)
    md = run_demo(tmp_path / "demo", cfg, minutes=0.5).read_text()
    assert "| map | reached |" in md and "| oracle | reached | 100.0 %" in md and "| random | reached |" in md
    out = tmp_path / "demo"
    assert (out / "eval.rrd").stat().st_size > 1000
    assert len(list((out / "eval" / "logs" / "map").rglob("*.mcap"))) == 6
    assert (out / "models" / "navworld.map.npz").is_file()
    cmd = next(line for line in md.splitlines() if line.startswith("legnav eval --world navworld --policy"))
    assert "--episodes 3 --seed 1000" in cmd and "--distance 1,2" in cmd
    assert json.loads((out / "config.json").read_text())["demos"] == [30]
