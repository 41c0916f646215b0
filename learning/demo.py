"""`legnav demo -o demo/`: the whole pipeline at small scale on NavWorld, on a CPU.

Collect human-rig demonstrations and robot walks, train the FDN (cycle loss),
the IDM, label the demonstrations with the IDM, train the UPN on the FDN features
of the labelled demonstrations, then evaluate it beside the oracle (shortest
path) and a random policy. Ends with a success-rate table, `demo/report.md`
and `demo/eval.rrd` (the evaluation episodes, for `rerun demo/eval.rrd`).

Small scale means small numbers: the point is to see every piece run and the
logs they leave, not the paper's success rates (`legnav experiment paper`).
Every stage has a time share of `minutes`; a stage whose output exists is reused.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm


@dataclass
class DemoScale:
    """How big the demo is; the defaults fit ~10 minutes on a loaded 2-core CPU."""

    demos: int = 60
    demo_steps: int = 10
    walks: int = 60
    fdn_preset: str = "tiny"
    distances: tuple[int, ...] = (2, 5)
    episodes: int = 20
    shares: tuple[float, float, float] = (0.25, 0.05, 0.20)
    """Shares of the (wall-clock) time budget for FDN, IDM and UPN training."""


def run_demo(out_dir: str | Path, *, minutes: float = 9.0, seed: int = 0, scale: DemoScale | None = None) -> Path:
    """Run the demo into `out_dir`; returns `out_dir/report.md`."""
    import torch

    from ..replay.rerun_replay import ReplayOptions, replay_save
    from ..sim import make_world
    from ..sim.collect import collect_demos, collect_walks
    from .evaluate import EvalConfig, evaluate_policy, write_reports
    from .experiment import ExperimentConfig, Stages, _label_idm, _train_fdn, _train_idm
    from .imitation import UPNConfig
    from .policy import OraclePolicy, RandomPolicy, load_policy
    from .train_imitation import ImitationTrainConfig, train_imitation

    sc = scale or DemoScale()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    budget_s = minutes * 60  # wall seconds: the demo promises minutes on the clock
    t_wall = time.perf_counter()
    stages = Stages(out)
    cfg = ExperimentConfig(budget_cpu_s=budget_s, preset=sc.fdn_preset, seed=seed)
    names = ["demonstrations", "robot walks", "FDN", "IDM", "IDM labels", "UPN", "evaluation", "replay .rrd"]
    overall = tqdm(total=len(names), desc="legnav demo", unit="stage", position=0)

    def stage(i: int) -> None:
        overall.set_postfix_str(names[i])
        tqdm.write(f"[{i + 1}/{len(names)}] {names[i]}")

    world = make_world("navworld", seed=0, image_size=64)
    human, walks, models = out / "logs" / "human", out / "logs" / "walks", out / "models"
    stage(0)
    stages.run("demos", human, lambda: {"episodes": len(collect_demos(world, human, n=sc.demos, steps=sc.demo_steps, seed=seed).paths)})
    overall.update()
    stage(1)
    stages.run("walks", walks, lambda: {"episodes": len(collect_walks(world, walks, n=sc.walks, seed=seed + 1).paths)})
    overall.update()
    stage(2)
    fdn = models / "fdn.pt"
    stages.run("fdn", fdn, lambda: _train_fdn([human], fdn, cfg, loss="cycle", wall_s=sc.shares[0] * budget_s))
    overall.update()
    stage(3)
    idm = models / "idm.pt"
    stages.run("idm", idm, lambda: _train_idm([walks], fdn, idm, cfg, wall_s=sc.shares[1] * budget_s))
    overall.update()
    stage(4)
    marker = out / "labels.done"
    labels = stages.run("labels", marker, lambda: _label_idm(human, fdn, idm, marker, cfg))
    overall.update()
    stage(5)
    upn = models / "upn.pt"
    tcfg = ImitationTrainConfig(steps=1_000_000, labels="idm", seed=seed, wall_limit_s=sc.shares[2] * budget_s)
    stages.run("upn", upn, lambda: train_imitation([human], upn, fdn_path=fdn, model_cfg=UPNConfig(), cfg=tcfg))
    overall.update()
    stage(6)
    ecfg = EvalConfig(distances=sc.distances, episodes=sc.episodes, seed=1000, strips=2)
    ev = out / "eval"
    reports = []
    policies: list[tuple[str, Any]] = [
        ("upn", load_policy(fdn_path=fdn, upn_path=upn)),
        ("oracle", OraclePolicy(world)),
        ("random", RandomPolicy(seed)),
    ]
    t_eval = time.process_time()
    for name, policy in policies:
        reports.append(evaluate_policy(world, policy, ecfg, ev, name=name))
    stages.done["evaluation"] = {"cpu_s": round(time.process_time() - t_eval, 1), "wall_s": None, "output": str(ev)}
    write_reports(ev, reports, cfg=ecfg, title="legnav demo: evaluation in NavWorld")
    overall.update()
    stage(7)
    rrd = out / "eval.rrd"
    replay_save([ev / "logs" / "upn"], rrd, ReplayOptions(progress=True))
    overall.update()
    overall.close()
    world.close()
    return _write_report(out, reports, ecfg, stages, labels, time.perf_counter() - t_wall, minutes)


def _write_report(out: Path, reports: list[Any], ecfg: Any, stages: Any, labels: dict[str, Any], wall_s: float,
                  minutes: float) -> Path:
    from .evaluate import report_markdown

    body = report_markdown(reports, title="legnav demo", cfg=ecfg).replace("](strips/", "](eval/strips/")
    lab = labels.get("result") or {}
    lines = [body, "## Pipeline", "",
             f"Wall time {wall_s / 60:.1f} min (budget {minutes:g} min). IDM labels agree with the expert actions on "
             f"{100 * lab.get('accuracy_vs_expert', 0):.1f} % of {lab.get('labels', 0)} steps.", "",
             "| stage | CPU s |", "|---|---|"]
    lines += [f"| {k} | {v.get('cpu_s')} |" for k, v in stages.done.items()]
    lines += ["", "Replay the evaluation episodes: `rerun eval.rrd`, or `legnav replay eval/logs/upn`.",
              "Small scale: for the paper's tables run `legnav experiment paper --world navworld -o results/`.", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines))
    (out / "report.json").write_text(json.dumps({"stages": stages.done, "wall_s": wall_s}, indent=1, default=str))
    return md
