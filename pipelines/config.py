"""The configuration of `legnav experiment paper` and `legnav demo` (`ExperimentConfig`): its own module,
so that the stages (stages.py) and the pipeline that runs them (experiment.py) both import it and
neither imports the other."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..errors import UsageError
from ..flags import SEED, Duration, Int, Numbers, flag, name_list
from ..sim.realism import PROFILES, REALISM_HELP, Realism, realism_flag


def _chains(text: str) -> tuple[str, ...]:
    return tuple(name_list(text))


@dataclass
class ExperimentConfig:
    """Scale, seeds and budget of `legnav experiment paper` for one world (its flags are the fields
    with a flag; `legnav demo` is the preset `pipelines.demo.DEMO`)."""

    budget_cpu_s: float = flag(
        "--budget",
        default=7200.0,
        type=Duration(),
        help="CPU time for the whole run per world, e.g. 90m, 2h (default 2h)",
    )
    """CPU seconds for the whole run in one world."""
    preset: str = flag(default="cpu", help="FDN preset: cpu (default), paper, or tiny for smoke runs")
    """FDN preset (docs/ARCHITECTURE.md, "Learning"): cpu, or tiny for smoke runs."""
    demos: tuple[int, ...] = flag(
        default=(100, 300, 500),
        type=Numbers(Int(1, 1_000_000)),
        help="demonstration counts of Table II; the largest trains the main model (default 100,300,500)",
    )
    """Demonstration counts of Table II; the largest trains the main model."""
    demo_steps: int = 20
    """Optimal path length of every demonstration, in steps."""
    walks: int = 200
    """Robot random walks (the IDMs' training data)."""
    episodes: int | None = flag(
        default=None, type=Int(1, 1_000_000), help="evaluation episodes per distance (default: from the budget)"
    )
    """Evaluation episodes per distance; default 100 (30 under a one-hour budget)."""
    distances: tuple[int, ...] | None = None
    """Distances (steps) every policy is evaluated at; None: each paper table's."""
    labels: str = flag(default="idm", choices=("idm", "expert"), help="demonstration labels (default idm)")
    image_size: int = 64
    """Render size of the sim, pixels."""
    seed: int = flag(default=0, type=SEED)
    """Seed of the data (walks: seed + 1) and of every training run."""
    world_seed: int = 0
    """Layout and texture seed of the world (0: the canonical world)."""
    eval_seed: int = 1000
    """Task seed of the evaluations (`legnav eval --seed`)."""
    device: str | None = flag(default=None, choices=("auto", "cpu", "cuda"))
    chains: tuple[str, ...] = flag(
        default=("upn", "map"),
        type=_chains,
        help="chains to run: upn (the paper's FDN + IDM + UPN), map (place map + map policy), or both "
        "(default upn,map)",
    )
    """Which chains run: `upn` (the paper's FDN + IDM + UPN) and/or `map` (learning/nav)."""
    map_idm_steps: int = 1500
    """IDM steps per round of each map build."""
    workers: int = 1
    """Collector and flow-label processes (their outputs are the same for any number)."""
    threads: int = 1
    """Torch intra-op threads of each map build's IDM."""
    realism: Realism = flag(
        default=PROFILES["exact"],
        type=realism_flag,
        metavar="SPEC",
        help=REALISM_HELP + "; default exact (results of another go to OUT/<world>_<spec>/)",
    )
    """The sim's realism for data and evaluation (sim/realism.py); not exact: results go to
    OUT/<world>_<spec>/."""
    shares: dict[str, float] = dataclasses.field(
        default_factory=lambda: {
            "fdn_cycle": 0.22,
            "fdn_cycle+triplet": 0.10,
            "fdn_triplet": 0.10,
            "idm": 0.04,
            "upn_500": 0.08,
            "upn_300": 0.05,
            "upn_100": 0.04,
            "upn_ct": 0.05,
            "upn_t": 0.05,
            "upn_robot": 0.07,
            "upn_persp": 0.07,
        }
    )
    """Budget share of each training stage; evaluations take what is left."""

    def __post_init__(self) -> None:
        if self.budget_cpu_s <= 0:
            raise UsageError(f"--budget must be positive, got {self.budget_cpu_s} s")
        self.chains = tuple(self.chains)
        unknown = set(self.chains) - {"upn", "map"}
        if unknown or not self.chains:
            raise UsageError(f"--chains: choose from upn, map (got {', '.join(self.chains) or 'none'})")
        self.demos = tuple(sorted(int(n) for n in self.demos))

    @property
    def eval_episodes(self) -> int:
        return self.episodes or (100 if self.budget_cpu_s >= 3600 else 30)
