"""`legnav demo -o demo/`: the best chain end to end on NavWorld, on a CPU, in minutes.

Collect the paper's data (human-rig demonstrations, robot random walks), build a
place map from them (`legnav label flow`, then `legnav map build`: a pixel IDM trained on the
walks labels the demonstrations, refined where it agrees with the flow labels, and their steps
are dead-reckoned into one map frame), then evaluate the
map policy beside the oracle (shortest path) and a random policy on `legnav eval`'s
tasks. Ends with a success-rate table, `demo/report.md` (with the `legnav eval`
command that reproduces its main row) and `demo/eval.rrd` (the episodes, for
`rerun demo/eval.rrd`). A stage whose output exists is reused.

The paper's own chain (FDN, IDM labels, UPN with MPC) is `legnav experiment paper`.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..errors import UsageError
from ..flags import SEED, Float, flag, output_folder
from ..progress import progress_bar
from ..sim.realism import PROFILES, REALISM_HELP, Realism, realism_flag
from .config import ExperimentConfig
from .stages import Stages, demos_stage, flow_labels_stage, map_stage, save_config, walks_stage

#: The demo: the experiment's map chain in NavWorld at a size that fits ~10 minutes on a loaded 2-core
#: CPU, its map policy evaluated beside the oracle and a random policy.
DEMO = ExperimentConfig(
    chains=("map",),
    demos=(500,),
    demo_steps=20,
    walks=200,
    map_idm_steps=1000,
    distances=(2, 5),
    episodes=20,
    realism=PROFILES["real"],
    workers=2,
    threads=2,
)


@dataclass
class DemoOptions:
    """The flags of `legnav demo`."""

    output: Path = flag("-o", "--output", type=output_folder, help="folder for logs, models, report and .rrd")
    minutes: float = flag(
        default=9.0,
        type=Float(0, 10**5, lo_open=True),
        help="the wall time the report is measured against (default 9)",
    )
    """Wall minutes the report measures the run against (the stages have fixed sizes)."""
    seed: int = flag(
        default=0,
        type=SEED,
        help="seed of the data, of the world layout (0: the canonical world) and, added to 1000, of the "
        "evaluation tasks (default 0)",
    )
    realism: Realism = flag(
        default=PROFILES["real"],
        type=realism_flag,
        metavar="SPEC",
        help=REALISM_HELP + "; default real (exact for the deterministic sim)",
    )

    def config(self, preset: ExperimentConfig = DEMO) -> ExperimentConfig:
        """`preset` with this seed (data, world, evaluation tasks) and realism."""
        return demo_config(preset, seed=self.seed, realism=self.realism)


def demo_config(preset: ExperimentConfig = DEMO, *, seed: int = 0, realism: Realism | None = None) -> ExperimentConfig:
    """`preset` under `seed`: the data's and the world's seed, and the evaluation tasks' `preset.eval_seed + seed`."""
    return dataclasses.replace(
        preset,
        seed=seed,
        world_seed=seed,
        eval_seed=DEMO.eval_seed + seed,
        realism=realism if realism is not None else preset.realism,
    )


def run_demo(out_dir: str | Path, cfg: ExperimentConfig = DEMO, *, minutes: float = 9.0) -> Path:
    """Run the demo into `out_dir`; returns `out_dir/report.md`. `minutes` is what the
    report measures the wall time against (the stages have fixed sizes). A folder made under
    another realism is refused, not mixed."""
    import torch

    from ..replay.rerun_replay import ReplayOptions
    from ..replay.rerun_sinks import replay_save
    from ..sim import make_world
    from ..log import expand_logs
    from ..learning.evaluation.evaluate import EvalConfig, evaluate_policy, write_reports
    from ..learning.policy import load_policy

    real = cfg.realism
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "realism.txt"
    made = stamp.read_text().strip() if stamp.exists() else "exact" if (out / "stages.json").exists() else None
    if made is not None and made != real.spec():
        raise UsageError(f"-o {out}: made under --realism {made}, not {real.spec()}; choose another folder")
    stamp.write_text(real.spec() + "\n")
    save_config(out / "config.json", cfg)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    t_wall = time.perf_counter()
    stages = Stages(out)
    names = ["demonstrations", "robot walks", "flow labels", "map (IDM labels)", "evaluation", "replay .rrd"]
    overall = progress_bar(total=len(names), desc="legnav demo", unit="stage", position=0)

    def stage(i: int) -> None:
        overall.set_postfix_str(names[i])
        tqdm.write(f"[{i + 1}/{len(names)}] {names[i]}")

    world = make_world("navworld", seed=cfg.world_seed, image_size=cfg.image_size)
    human, walks, models = out / "logs" / "human", out / "logs" / "walks", out / "models"
    stage(0)
    demos_stage(stages, "demos", human, world, cfg, n=max(cfg.demos))
    overall.update()
    stage(1)
    walks_stage(stages, "walks", walks, world, cfg)
    overall.update()
    stage(2)
    flow_labels_stage(stages, "flow labels", out / "flow.done", expand_logs([human]), cfg)
    overall.update()
    stage(3)
    map_path = models / "navworld.map.npz"
    built = map_stage(stages, "map", map_path, "navworld", [human], walks, cfg)
    overall.update()
    stage(4)
    ecfg = EvalConfig(
        distances=cfg.distances or (2, 5), episodes=cfg.eval_episodes, seed=cfg.eval_seed, strips=2, realism=real
    )
    ev = out / "eval"
    reports = []
    policies = [
        ("map", load_policy(map_path, world=world)),
        ("oracle", load_policy("oracle", world=world)),
        ("random", load_policy("random", seed=cfg.seed)),
    ]
    t_eval = time.process_time()
    for name, policy in policies:
        reports.append(evaluate_policy(world, policy, ecfg, ev, name=name))
    stages.done["evaluation"] = {"cpu_s": round(time.process_time() - t_eval, 1), "wall_s": None, "output": str(ev)}
    write_reports(ev, reports, cfg=ecfg, title="legnav demo: evaluation in NavWorld")
    overall.update()
    stage(5)
    rrd = out / "eval.rrd"
    replay_save([ev / "logs" / "map"], rrd, ReplayOptions(progress=True))
    overall.update()
    overall.close()
    world.close()
    rerun_cmd = (
        f"legnav eval --world navworld --policy {map_path} --distance {','.join(map(str, ecfg.distances))} "
        f"--episodes {ecfg.episodes} --seed {ecfg.seed} "
        + (f"--world-seed {cfg.world_seed} " if cfg.world_seed else "")
        + f"--realism {real.spec()} -o {out / 'eval_again'}"
    )
    return _write_report(
        out, reports, ecfg, stages, built.get("result") or {}, time.perf_counter() - t_wall, minutes, rerun_cmd, cfg
    )


def _write_report(
    out: Path,
    reports: list[Any],
    ecfg: Any,
    stages: Any,
    built: dict[str, Any],
    wall_s: float,
    minutes: float,
    rerun_cmd: str,
    cfg: ExperimentConfig,
) -> Path:
    from ..learning.evaluation.evaluate import report_markdown

    body = report_markdown(reports, title="legnav demo", cfg=ecfg).replace("](strips/", "](eval/strips/")
    acc = built.get("label_accuracy_vs_expert")
    lines = [
        body,
        "## Reproduce the map policy's row",
        "",
        "```bash",
        rerun_cmd,
        "```",
        "",
        "## Pipeline",
        "",
        f"Wall time {wall_s / 60:.1f} min (budget {minutes:g} min). Data: {max(cfg.demos)} human demonstrations of "
        f"{cfg.demo_steps} steps (the paper's), {cfg.walks} robot random walks (for the IDM only). The map has "
        f"{built.get('placed', '?')} places; the walk-trained IDM's labels agree with the sim's expert actions on "
        + (f"{100 * acc:.1f} %" if acc is not None else "?")
        + " of the demonstrations' steps (a check only: "
        "no expert action or pose is used to build the map or to navigate).",
        "",
        "| stage | CPU s (this process; worker processes not counted) |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v.get('cpu_s')} |" for k, v in stages.done.items()]
    lines += [
        "",
        "Replay the evaluation episodes: `rerun eval.rrd`, or `legnav replay eval/logs/map`; the map: "
        f"`legnav map show {out / 'models' / 'navworld.map.npz'}`.",
        "The paper's own chain (FDN + IDM + UPN): `legnav experiment paper --world navworld -o results/`.",
        "",
    ]
    md = out / "report.md"
    md.write_text("\n".join(lines))
    (out / "report.json").write_text(json.dumps({"stages": stages.done, "wall_s": wall_s}, indent=1, default=str))
    return md
