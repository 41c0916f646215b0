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

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from ..progress import progress_bar
from ..errors import UsageError
from ..sim.realism import PROFILES, Realism


@dataclass
class DemoScale:
    """How big the demo is; the defaults fit ~10 minutes on a loaded 2-core CPU."""

    demos: int = 500
    demo_steps: int = 20
    walks: int = 200
    idm_steps: int = 1000
    distances: tuple[int, ...] = (2, 5)
    episodes: int = 20


def run_demo(
    out_dir: str | Path,
    *,
    minutes: float = 9.0,
    seed: int = 0,
    scale: DemoScale | None = None,
    realism: Realism | None = None,
) -> Path:
    """Run the demo into `out_dir`; returns `out_dir/report.md`. `minutes` is what the
    report measures the wall time against (the stages have fixed sizes). `realism`: the sim's
    (default `real`); a folder made under another realism is refused, not mixed."""
    import torch

    from ..replay.rerun_replay import ReplayOptions
    from ..replay.rerun_sinks import replay_save
    from ..sim import make_world
    from ..sim.collect import collect_demos, collect_walks
    from ..schemas.log import expand_logs
    from ..schemas import Source
    from ..learning.data.datasets import StepTable
    from ..learning.evaluation.evaluate import EvalConfig, evaluate_policy, write_reports
    from .experiment import Stages
    from ..learning.labels.flow_labels import label_logs
    from ..learning.nav.map_build import MAP_FRAME_SIZE, build_place_map
    from ..learning.nav.map_policy import load_map_policy
    from ..learning.nav.pair_labels import PairLabelConfig
    from ..learning.policy import OraclePolicy, RandomPolicy

    sc = scale or DemoScale()
    real = realism if realism is not None else PROFILES["real"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stamp = out / "realism.txt"
    made = stamp.read_text().strip() if stamp.exists() else "exact" if (out / "stages.json").exists() else None
    if made is not None and made != real.spec():
        raise UsageError(f"-o {out}: made under --realism {made}, not {real.spec()}; choose another folder")
    stamp.write_text(real.spec() + "\n")
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    t_wall = time.perf_counter()
    stages = Stages(out)
    names = ["demonstrations", "robot walks", "flow labels", "map (IDM labels)", "evaluation", "replay .rrd"]
    overall = progress_bar(total=len(names), desc="legnav demo", unit="stage", position=0)

    def stage(i: int) -> None:
        overall.set_postfix_str(names[i])
        tqdm.write(f"[{i + 1}/{len(names)}] {names[i]}")

    world = make_world("navworld", seed=0, image_size=64)
    human, walks, models = out / "logs" / "human", out / "logs" / "walks", out / "models"
    stage(0)
    stages.run(
        "demos",
        human,
        lambda: {
            "episodes": len(
                collect_demos(world, human, n=sc.demos, steps=sc.demo_steps, seed=seed, workers=2, realism=real).paths
            )
        },
    )
    overall.update()
    stage(1)
    stages.run(
        "walks",
        walks,
        lambda: {
            "episodes": len(collect_walks(world, walks, n=sc.walks, seed=seed + 1, workers=2, realism=real).paths)
        },
    )
    overall.update()
    stage(2)
    flow_done = out / "flow.done"
    stages.run(
        "flow labels", flow_done, lambda: _touch(flow_done, {"steps": label_logs(expand_logs([human]), workers=2)})
    )
    overall.update()
    stage(3)
    map_path = models / "navworld.map.npz"

    def build() -> dict[str, Any]:
        models.mkdir(parents=True, exist_ok=True)
        pmap = build_place_map(
            StepTable.load([human], size=MAP_FRAME_SIZE),
            world="navworld",
            labels=(Source.FLOW,),
            walks=StepTable.load([walks], size=MAP_FRAME_SIZE),
            idm=PairLabelConfig(steps=sc.idm_steps, seed=seed, threads=2),
        )
        pmap.save(map_path)
        return pmap.info

    built = stages.run("map", map_path, build)
    overall.update()
    stage(4)
    ecfg = EvalConfig(distances=sc.distances, episodes=sc.episodes, seed=1000, strips=2, realism=real)
    ev = out / "eval"
    reports = []
    policies: list[tuple[str, Any]] = [
        ("map", load_map_policy(map_path, world="navworld")),
        ("oracle", OraclePolicy(world)),
        ("random", RandomPolicy(seed)),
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
        f"legnav eval --world navworld --policy {map_path} --distance {','.join(map(str, sc.distances))} "
        f"--episodes {sc.episodes} --seed {ecfg.seed} --realism {real.spec()} -o {out / 'eval_again'}"
    )
    return _write_report(
        out, reports, ecfg, stages, built.get("result") or {}, time.perf_counter() - t_wall, minutes, rerun_cmd, sc
    )


def _touch(path: Path, result: dict[str, Any]) -> dict[str, Any]:
    path.write_text(json.dumps(result))
    return result


def _write_report(
    out: Path,
    reports: list[Any],
    ecfg: Any,
    stages: Any,
    built: dict[str, Any],
    wall_s: float,
    minutes: float,
    rerun_cmd: str,
    sc: DemoScale,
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
        f"Wall time {wall_s / 60:.1f} min (budget {minutes:g} min). Data: {sc.demos} human demonstrations of "
        f"{sc.demo_steps} steps (the paper's), {sc.walks} robot random walks (for the IDM only). The map has "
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
