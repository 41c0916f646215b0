"""`legnav experiment paper`: the paper's whole chain in one world, within a CPU budget,
ending in Tables I-IV with the paper's numbers beside ours.

    legnav experiment paper --world navworld -o results/ --budget 2h

Stages, each resumable (skipped when its output exists) and timed in CPU seconds:

1. data: expert demonstrations from the human rig (and the same tasks from the
   robot rig, for the same-perspective UPN upper bound), robot random walks;
2. FDN with the cycle loss (ours) and the cycle+triplet and triplet baselines;
3. IDM on the cycle FDN, then IDM labels for the human demonstrations;
4. UPN imitation: ours (cycle FDN, IDM labels) on 100 / 300 / 500 demonstrations,
   on the two baseline FDNs, and the pixel UPNs (robot perspective; human
   perspectives = UPN-PerspChange);
5. the map chain ("ours (map)", learning/nav/): a place map from the same human
   demonstrations (100 / 300 / 500), labelled by a pixel IDM trained on the same robot
   walks, driven by the map policy;
6. every evaluation (robot camera, human-camera goals, same tasks for every policy).

`chains` picks what runs: the paper's UPN chain (stages 2-4), the map chain (5), or both. The
stages are pipelines/stages.py's; `legnav demo` is this chain's preset `pipelines.demo.DEMO`, and
every run saves its resolved configuration as `config.json` in its folder.

Training stages get fixed shares of the budget (their loops stop at their limit);
the evaluations take what is left. Deviation, stated in the tables: our main model
uses all demonstrations (the paper's headline rows use 100).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..flags import flag, output_folder
from ..progress import progress_bar
from ..sim.names import WORLD_NAMES
from .config import ExperimentConfig
from .stages import Stages, demos_stage, flow_labels_stage, map_stage, save_config, walks_stage

#: The paper's numbers (success %, Section VI).
PAPER: dict[str, Any] = {
    "I": {"navworld": {2: 79.66, 5: 56.52, 10: 21.81}, "officeworld": {2: 78.71, 5: 54.00, 10: 26.67}},
    "II": {"navworld": {100: 21.81, 300: 23.42, 500: 25.23}, "officeworld": {100: 26.67, 300: 31.00, 500: 32.00}},
    "III": {
        "navworld": {
            4: {"cycle": 54.55, "cycle+triplet": 52.63, "triplet": 8.77},
            10: {"cycle": 21.81, "cycle+triplet": 20.72, "triplet": 2.70},
        },
        "officeworld": {10: {"cycle": 26.67, "cycle+triplet": 27.30, "triplet": 25.08}},
    },
    "IV": {
        "navworld": (4, {"ours": 54.55, "UPN": 58.00, "UPN-PerspChange": 7.88}),
        "officeworld": (10, {"ours": 26.67, "UPN": 27.00, "UPN-PerspChange": 22.00}),
    },
}
TABLE_I_DISTANCES = (2, 5, 10)
TABLE_II_DISTANCE = 10


@dataclass(kw_only=True)
class ExperimentOptions(ExperimentConfig):
    """The flags of `legnav experiment`: the configuration, the experiment, its worlds and folder."""

    name: str = flag(positional=True, first=True, choices=("paper",), help="the experiment (paper: Tables I-IV)")
    world: str = flag(default="navworld", first=True, choices=(*WORLD_NAMES, "both"))
    """One world, or `both`: each in turn."""
    output: Path = flag("-o", "--output", first=True, type=output_folder, help="results folder")

    def config(self) -> ExperimentConfig:
        """The configuration alone (what runs and is saved)."""
        return ExperimentConfig(**{f.name: getattr(self, f.name) for f in dataclasses.fields(ExperimentConfig)})


def run_paper(world_name: str, out_dir: str | Path, cfg: ExperimentConfig) -> Path:
    """The whole chain in `world_name`; returns `out_dir/<world>/tables.md`."""
    import torch

    from ..sim import make_world
    from ..learning.evaluation.evaluate import EvalConfig, evaluate_policy, write_reports
    from ..learning.policy import load_policy

    root = Path(out_dir) / (
        world_name if cfg.realism.is_exact else f"{world_name}_{cfg.realism.spec().replace(',', '_')}"
    )
    root.mkdir(parents=True, exist_ok=True)
    save_config(root / "config.json", cfg)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    stages = Stages(root)
    world = make_world(world_name, seed=cfg.world_seed, image_size=cfg.image_size)
    n_max = max(cfg.demos)
    data = root / "data"

    # -- 1. data ----------------------------------------------------------------------
    human, robot_demos, walks = data / "human", data / "robot_demos", data / "walks"
    demos_stage(stages, "data_human", human, world, cfg, n=n_max, rig="human")
    if "upn" in cfg.chains:  # the same tasks from the robot's camera: the same-perspective UPN bound
        demos_stage(stages, "data_robot_demos", robot_demos, world, cfg, n=n_max, rig="robot")
    walks_stage(stages, "data_walks", walks, world, cfg)
    demo_logs = sorted(human.glob("*.mcap"))
    demo_logs = [p for p in demo_logs if not p.name.endswith(".labels.mcap")]

    upns: dict[str, tuple[Path, Path | None]] = {}
    if "upn" in cfg.chains:
        _upn_chain(root, world_name, stages, cfg, human, robot_demos, walks, demo_logs, upns)
    maps: dict[str, Path] = {}
    if "map" in cfg.chains:
        maps = _map_chain(root, world_name, stages, cfg, walks, demo_logs)

    # -- 6. evaluations ---------------------------------------------------------------------------
    t4 = PAPER["IV"][world_name][0]
    t3 = sorted(PAPER["III"][world_name])
    wanted: dict[str, set[int]] = {}
    if "upn" in cfg.chains:
        wanted[f"ours_{n_max}"] = {*TABLE_I_DISTANCES, TABLE_II_DISTANCE, *t3, t4}
        for n in cfg.demos:
            wanted.setdefault(f"ours_{n}", set()).add(TABLE_II_DISTANCE)
        for name in ("cycle+triplet", "triplet"):
            wanted[name] = set(t3)
        for name in ("UPN", "UPN-PerspChange"):
            wanted[name] = {t4}
    if "map" in cfg.chains:
        wanted[f"map_{n_max}"] = {*TABLE_I_DISTANCES, TABLE_II_DISTANCE, t4}
        for n in cfg.demos:
            wanted.setdefault(f"map_{n}", set()).add(TABLE_II_DISTANCE)
    reports = {}
    bar = progress_bar(list(wanted.items()), desc=f"{world_name} evaluations", unit="policy")
    for name, ds in bar:
        ecfg = EvalConfig(
            distances=cfg.distances or tuple(sorted(ds)),
            episodes=cfg.eval_episodes,
            seed=cfg.eval_seed,
            realism=cfg.realism,
        )
        out = root / "eval" / name

        def run_eval(name: str = name, ecfg: EvalConfig = ecfg, out: Path = out) -> dict[str, Any]:
            path, fdn = (maps[name], None) if name in maps else upns[name]
            policy = load_policy(path, fdn=fdn, world=world, device=cfg.device)
            rep = evaluate_policy(world, policy, ecfg, out, name=name, progress=False)
            write_reports(out, [rep], cfg=ecfg, title=f"{name} in {world_name}")
            return {str(s.distance): dataclasses.asdict(s) for s in rep.summaries}

        reports[name] = stages.run(f"eval_{name}", out / "report.json", run_eval)["result"]
    world.close()
    return write_tables(root, world_name, reports, stages, cfg)


def _upn_chain(
    root: Path,
    world_name: str,
    stages: Stages,
    cfg: ExperimentConfig,
    human: Path,
    robot_demos: Path,
    walks: Path,
    demo_logs: list[Path],
    upns: dict[str, tuple[Path, Path | None]],
) -> None:
    """Stages 2-4: the FDNs, the IDM and its labels, every UPN (filled into `upns`)."""
    from ..learning.models.imitation import UPNConfig
    from ..learning.train.imitation import ImitationTrainConfig, train_imitation

    B = cfg.budget_cpu_s
    # -- 2. FDNs -------------------------------------------------------------------------
    fdns: dict[str, Path] = {}
    for loss in ("cycle", "cycle+triplet", "triplet"):
        path = root / "models" / f"fdn_{loss.replace('+', '_')}.pt"
        fdns[loss] = path
        stages.run(
            f"fdn_{loss}",
            path,
            functools.partial(_train_fdn, [human], path, cfg, loss=loss, limit_s=cfg.shares[f"fdn_{loss}"] * B),
        )

    # -- 3. IDM and labels -------------------------------------------------------------------
    idm_path = root / "models" / "idm.pt"
    stages.run(
        "idm", idm_path, lambda: _train_idm([walks], fdns["cycle"], idm_path, cfg, limit_s=cfg.shares["idm"] * B)
    )
    labelled = root / "labels.done"
    if cfg.labels == "idm":
        stages.run("labels_idm", labelled, lambda: _label_idm(human, fdns["cycle"], idm_path, labelled, cfg))

    # -- 4. imitation ------------------------------------------------------------------------

    def upn(name: str, logs: list[Path], fdn: Path | None, share: str, labels: str) -> None:
        path = root / "models" / f"upn_{name}.pt"
        upns[name] = (path, fdn)
        tcfg = ImitationTrainConfig(steps=1_000_000, labels=labels, seed=cfg.seed, time_limit_s=cfg.shares[share] * B)
        mcfg = UPNConfig(image_size=cfg.image_size)
        stages.run(
            f"upn_{name}",
            path,
            lambda: train_imitation(logs, path, fdn_path=fdn, model_cfg=mcfg, cfg=tcfg, device=cfg.device),
        )

    for n in sorted(cfg.demos, reverse=True):
        upn(
            f"ours_{n}", demo_logs[:n], fdns["cycle"], f"upn_{n}" if f"upn_{n}" in cfg.shares else "upn_100", cfg.labels
        )
    upn("cycle+triplet", demo_logs, fdns["cycle+triplet"], "upn_ct", cfg.labels)
    upn("triplet", demo_logs, fdns["triplet"], "upn_t", cfg.labels)
    upn("UPN", [robot_demos], None, "upn_robot", "expert")
    upn("UPN-PerspChange", demo_logs, None, "upn_persp", cfg.labels)


def _map_chain(
    root: Path, world_name: str, stages: Stages, cfg: ExperimentConfig, walks: Path, demo_logs: list[Path]
) -> dict[str, Path]:
    """Stage 5: flow labels, then one place map per demonstration count from those demonstrations and the
    walks (the walk-trained IDM's labels, refined where they agree with the flow labels)."""
    from ..learning.data.datasets import StepTable
    from ..learning.nav.mapping.map_build import MAP_FRAME_SIZE

    flow_labels_stage(stages, "labels_flow", root / "flow.done", demo_logs, cfg)
    maps: dict[str, Path] = {}
    walk_table = None

    def walk_steps() -> Any:
        nonlocal walk_table
        walk_table = walk_table or StepTable.load([walks], size=MAP_FRAME_SIZE)
        return walk_table

    for n in sorted(cfg.demos, reverse=True):
        path = root / "models" / f"map_{n}.npz"
        maps[f"map_{n}"] = path
        map_stage(stages, f"map_{n}", path, world_name, demo_logs[:n], walks, cfg, walk_table=walk_steps)
    return maps


def _train_fdn(
    logs: list[Path],
    out: Path,
    cfg: ExperimentConfig,
    *,
    loss: str,
    limit_s: float | None = None,
    wall_s: float | None = None,
) -> dict[str, Any]:
    """Stop after `limit_s` CPU seconds of training (the budget's unit: on a shared
    machine wall time overstates what the stage got), or after `wall_s` wall seconds."""
    from ..learning.train.fdn import TrainFDNOptions, train_fdn

    r = train_fdn(
        TrainFDNOptions(
            logs=[str(p) for p in logs],
            output=out,
            preset=cfg.preset,
            loss=loss,
            steps=1_000_000,
            seed=cfg.seed,
            time_limit_s=wall_s,
            cpu_time_limit_s=limit_s,
            device=cfg.device or "auto",
            checkpoint_every=10**9,
        )
    )
    return {"step": r.step, "images_per_s": r.images_per_s, "seconds": r.seconds}


def _train_idm(
    logs: list[Path],
    fdn: Path,
    out: Path,
    cfg: ExperimentConfig,
    *,
    limit_s: float | None = None,
    wall_s: float | None = None,
) -> dict[str, Any]:
    from ..learning.train.idm import TrainIDMOptions, train_idm

    r = train_idm(
        TrainIDMOptions(
            logs=[str(p) for p in logs],
            fdn=fdn,
            output=out,
            steps=1_000_000,
            seed=cfg.seed,
            time_limit_s=wall_s,
            cpu_time_limit_s=limit_s,
            device=cfg.device or "auto",
            checkpoint_every=10**9,
        )
    )
    return {"step": r.step, "last": r.history[-1] if r.history else None}


def _label_idm(demos: Path, fdn_path: Path, idm_path: Path, marker: Path, cfg: ExperimentConfig) -> dict[str, Any]:
    """IDM labels beside every human demonstration (`<log>.labels.mcap`), and their
    accuracy against the EXPERT actions the sim recorded."""
    from ..schemas import Source
    from ..learning.data.datasets import StepTable
    from ..learning.models.device import pick_device
    from ..learning.labels.idm_labels import idm_labels
    from ..log.labels import write_labels
    from ..learning.models.fdn import load_fdn
    from ..learning.train.idm import load_idm

    dev = pick_device(prefer=cfg.device or "auto")
    fdn, _ = load_fdn(fdn_path, dev)
    idm, _ = load_idm(idm_path, dev)
    table = StepTable.load([demos], size=fdn.cfg.image_size)
    by_log = idm_labels(table, fdn, idm, device=dev, progress=True)
    expert = {(s.log_id, s.index): s.actions[Source.EXPERT].action for s in table.steps if Source.EXPERT in s.actions}
    right = total = 0
    for log_id, labels in by_log.items():
        write_labels(table.logs[log_id], labels, Source.IDM)
        for lab in labels:
            if (log_id, lab.step_index) in expert:
                total += 1
                right += int(lab.action == expert[(log_id, lab.step_index)])
    result = {"labels": total, "accuracy_vs_expert": round(right / max(1, total), 4)}
    marker.write_text(json.dumps(result))
    return result


# -- tables -------------------------------------------------------------------------------------


def _ours(reports: dict[str, Any], name: str, d: int) -> str:
    """Stopped at the goal [95 % interval] (reached beside it), the policy's own arrival being the verdict
    (docs/REALISM.md); a summary without the stopped verdict: reached."""
    s = (reports.get(name) or {}).get(str(d))
    if not s:
        return "–"
    if "stopped_rate" in s:
        lo, hi = s["stopped_ci95"]
        return (
            f"{100 * s['stopped_rate']:.1f} % [{100 * lo:.0f}–{100 * hi:.0f}] (reached {100 * s['success_rate']:.1f} %)"
        )
    lo, hi = s["ci95"]
    return f"{100 * s['success_rate']:.1f} % [{100 * lo:.0f}–{100 * hi:.0f}]"


def write_tables(root: Path, world: str, reports: dict[str, Any], stages: Stages, cfg: ExperimentConfig) -> Path:
    """Tables I-IV of the paper for one world: paper's number, then ours with its 95 % interval."""
    n_max = max(cfg.demos)
    main = f"ours_{n_max}"
    upn_part = (
        f"FDN preset `{cfg.preset}`, {cfg.labels.upper()} labels for the UPN chain; " if "upn" in cfg.chains else ""
    )
    L = [
        f"# Paper tables reproduced in {world}",
        "",
        f"Chains run: {', '.join(cfg.chains)}. {upn_part}{n_max} human demonstrations of {cfg.demo_steps} steps, "
        f"{cfg.walks} robot walks, {cfg.eval_episodes} evaluation episodes per distance (task seed {cfg.eval_seed}). "
        f"CPU time of the whole run: {stages.cpu_s / 3600:.2f} h (budget {cfg.budget_cpu_s / 3600:.2f} h). "
        "Ours (UPN) = cycle FDN + UPN on all demonstrations (the paper's headline rows use 100). "
        "Ours (map) = a place map of the same human demonstrations, labelled by a pixel IDM trained on the same "
        "robot walks, driven by the map policy (learning/nav/); no expert action or pose is used. "
        "Cells: paper (reached, the paper's protocol) / ours: stopped at the goal, the policy's own arrival "
        f"({'the goal state' if cfg.realism.is_exact else 'within one step and half a turn of the goal photo'}) "
        "[95 % Wilson interval] (reached beside it); – where a chain was not run.",
        "",
    ]
    L += [
        "## Table I: success rate by distance",
        "",
        "| distance | " + " | ".join(map(str, TABLE_I_DISTANCES)) + " |",
        "|---|" + "---|" * len(TABLE_I_DISTANCES),
    ]
    L.append(
        f"| {world}, ours (UPN) | "
        + " | ".join(f"{PAPER['I'][world][d]:.2f} % / {_ours(reports, main, d)}" for d in TABLE_I_DISTANCES)
        + " |"
    )
    L.append(
        f"| {world}, ours (map) | "
        + " | ".join(f"{PAPER['I'][world][d]:.2f} % / {_ours(reports, f'map_{n_max}', d)}" for d in TABLE_I_DISTANCES)
        + " |"
    )
    L += [
        "",
        f"## Table II: number of human demonstrations (distance {TABLE_II_DISTANCE})",
        "",
        "| demos | " + " | ".join(map(str, cfg.demos)) + " |",
        "|---|" + "---|" * len(cfg.demos),
    ]
    for chain, prefix in (("UPN", "ours"), ("map", "map")):
        L.append(
            f"| {world}, ours ({chain}) | "
            + " | ".join(
                f"{PAPER['II'][world].get(n, float('nan')):.2f} % / "
                f"{_ours(reports, f'{prefix}_{n}', TABLE_II_DISTANCE)}"
                for n in cfg.demos
            )
            + " |"
        )
    L += [
        "",
        "## Table III: FDN loss",
        "",
        "The map chain localises with pixels and uses no FDN, so this table is the UPN chain's.",
        "",
        "| distance | cycle (ours) | cycle+triplet | triplet |",
        "|---|---|---|---|",
    ]
    for d, row in sorted(PAPER["III"][world].items()):
        names = {"cycle": main, "cycle+triplet": "cycle+triplet", "triplet": "triplet"}
        L.append(
            f"| {world}, {d} steps | "
            + " | ".join(f"{row[k]:.2f} % / {_ours(reports, v, d)}" for k, v in names.items())
            + " |"
        )
    d4, row = PAPER["IV"][world]
    L += [
        "",
        "## Table IV: against UPN (same perspective, the upper bound) and UPN-PerspChange",
        "",
        "| distance | ours (UPN) | ours (map) | UPN | UPN-PerspChange |",
        "|---|---|---|---|---|",
    ]
    names = {"ours": main, "map": f"map_{n_max}", "UPN": "UPN", "UPN-PerspChange": "UPN-PerspChange"}
    L.append(
        f"| {world}, {d4} steps | "
        + " | ".join(f"{row['ours' if k == 'map' else k]:.2f} % / {_ours(reports, v, d4)}" for k, v in names.items())
        + " |"
    )
    L += ["", "## Stages (CPU seconds)", "", "| stage | CPU s | wall s |", "|---|---|---|"]
    L += [f"| {k} | {v['cpu_s']} | {v['wall_s']} |" for k, v in stages.done.items()]
    md = root / "tables.md"
    md.write_text("\n".join(L) + "\n")
    (root / "tables.json").write_text(
        json.dumps(
            {
                "world": world,
                "paper": {k: _jsonable(v, world) for k, v in PAPER.items()},
                "ours": reports,
                "stages": stages.done,
                "config": dataclasses.asdict(cfg),
            },
            indent=1,
            default=str,
        )
    )
    return md


def _jsonable(table: Any, world: str) -> Any:
    v = table[world]
    return json.loads(json.dumps(v, default=str)) if not isinstance(v, tuple) else {"distance": v[0], **v[1]}
