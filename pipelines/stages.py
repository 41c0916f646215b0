"""The stages the pipelines share (`legnav experiment paper`, `legnav demo`): each runs once into
its output, is skipped when that output exists, and is timed in `stages.json`.

A stage function takes the `Stages` record, the stage's name and its output, and the pipeline's
`ExperimentConfig`; the pipeline decides the names and the folder layout.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .config import ExperimentConfig


class Stages:
    """Runs named stages once, recording their CPU time in `stages.json`."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.path = root / "stages.json"
        self.done: dict[str, dict[str, Any]] = json.loads(self.path.read_text()) if self.path.exists() else {}

    def run(self, name: str, output: Path, fn: Callable[[], Any]) -> dict[str, Any]:
        if name in self.done and output.exists():
            return self.done[name]
        t0, w0 = time.process_time(), time.perf_counter()
        result = fn()
        self.done[name] = {
            "cpu_s": round(time.process_time() - t0, 1),
            "wall_s": round(time.perf_counter() - w0, 1),
            "output": str(output),
            "result": result if isinstance(result, (dict, list)) else None,
        }
        self.path.write_text(json.dumps(self.done, indent=1, default=str))
        return self.done[name]

    @property
    def cpu_s(self) -> float:
        """CPU seconds of every stage recorded (this process's)."""
        return sum(v["cpu_s"] for v in self.done.values())


def save_config(path: Path, cfg: Any) -> Path:
    """The resolved configuration (a dataclass) as JSON at `path`, the realism as its spec too."""
    data = dataclasses.asdict(cfg)
    if hasattr(cfg, "realism"):
        data["realism_spec"] = cfg.realism.spec()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1, default=str) + "\n")
    return path


def collect_result(r: Any) -> dict[str, Any]:
    """A collector's summary: the episodes it wrote and its scalar counts."""
    if not dataclasses.is_dataclass(r) or isinstance(r, type):
        return {}
    scalars = {k: v for k, v in dataclasses.asdict(r).items() if isinstance(v, (int, float, str))}
    return {"episodes": len(getattr(r, "paths", ())), **scalars}


def demos_stage(
    stages: Stages, name: str, out: Path, world: Any, cfg: ExperimentConfig, *, n: int, rig: str = "human"
) -> dict[str, Any]:
    """`n` expert demonstrations of `cfg.demo_steps` steps from `rig`'s cameras into `out`."""
    from ..sim.collect import collect_demos

    return stages.run(
        name,
        out,
        lambda: collect_result(
            collect_demos(
                world,
                out,
                n=n,
                steps=cfg.demo_steps,
                seed=cfg.seed,
                rig=rig,
                workers=cfg.workers,
                realism=cfg.realism,
            )
        ),
    )


def walks_stage(stages: Stages, name: str, out: Path, world: Any, cfg: ExperimentConfig) -> dict[str, Any]:
    """`cfg.walks` robot random walks into `out` (seed `cfg.seed + 1`)."""
    from ..sim.collect import collect_walks

    return stages.run(
        name,
        out,
        lambda: collect_result(
            collect_walks(world, out, n=cfg.walks, seed=cfg.seed + 1, workers=cfg.workers, realism=cfg.realism)
        ),
    )


def flow_labels_stage(stages: Stages, name: str, marker: Path, logs: list[Path], cfg: ExperimentConfig) -> None:
    """Flow labels beside every log of `logs`; `marker` records that they are there."""
    from ..learning.labels.flow_labels import label_logs

    def flow() -> dict[str, Any]:
        result = {"steps": label_logs(logs, workers=cfg.workers)}
        marker.write_text(json.dumps(result))
        return result

    stages.run(name, marker, flow)


def map_stage(
    stages: Stages,
    name: str,
    path: Path,
    world_name: str,
    demos: list[Path],
    walks: Path,
    cfg: ExperimentConfig,
    *,
    walk_table: Callable[[], Any] | None = None,
) -> dict[str, Any]:
    """A place map of the flow-labelled `demos` at `path`, labelled by a pixel IDM trained on the
    `walks` (refined where it agrees with the flow labels). `walk_table`: the walks' step table
    when a pipeline builds several maps from one set of walks."""
    from ..learning.data.datasets import StepTable
    from ..learning.nav.mapping.map_build import MAP_FRAME_SIZE, build_place_map
    from ..learning.train.pair_net import PairLabelConfig
    from ..schemas import Source

    def build() -> dict[str, Any]:
        walk_steps = walk_table() if walk_table is not None else StepTable.load([walks], size=MAP_FRAME_SIZE)
        pmap = build_place_map(
            StepTable.load(demos, size=MAP_FRAME_SIZE),
            world=world_name,
            labels=(Source.FLOW,),
            walks=walk_steps,
            idm=PairLabelConfig(steps=cfg.map_idm_steps, seed=cfg.seed, threads=cfg.threads),
        )
        path.parent.mkdir(parents=True, exist_ok=True)
        pmap.save(path)
        return pmap.info

    return stages.run(name, path, build)
