"""`legnav experiment paper` and `legnav demo`: argument parsing only; the pipelines are in
experiment.py and demo.py beside this module."""

from __future__ import annotations

import argparse
from typing import Any

from ..flags import SEED, Duration, Float, Int, Numbers, output_folder
from ..sim.names import WORLD_NAMES as WORLDS
from ..sim.realism import PROFILES, REALISM_HELP, realism_flag


def register(sub: Any) -> None:
    exp = sub.add_parser(
        "experiment",
        help="run a whole experiment of the paper",
        description=(
            "Run the paper's whole chain in simulation: demonstrations and robot walks, the FDN "
            "(cycle, cycle+triplet, triplet), the IDM and its labels, UPN imitation, the baselines "
            "(same-perspective UPN, UPN-PerspChange), 100/300/500 demonstrations, and every "
            "evaluation, within a CPU-time budget; writes Tables I-IV beside the paper's numbers."
            "\n\nexample:\n  legnav experiment paper --world navworld -o results/ --budget 2h"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    exp.add_argument("name", choices=("paper",), help="the experiment (paper: Tables I-IV)")
    exp.add_argument("--world", default="navworld", choices=(*WORLDS, "both"))
    exp.add_argument("-o", "--output", required=True, type=output_folder, help="results folder")
    exp.add_argument(
        "--budget",
        type=Duration(),
        default=7200.0,
        help="CPU time for the whole run per world, e.g. 90m, 2h (default 2h)",
    )
    exp.add_argument(
        "--episodes", type=Int(1, 1_000_000), help="evaluation episodes per distance (default: from the budget)"
    )
    exp.add_argument("--preset", default="cpu", help="FDN preset: cpu (default), paper, or tiny for smoke runs")
    exp.add_argument(
        "--demos",
        default=(100, 300, 500),
        type=Numbers(Int(1, 1_000_000)),
        help="demonstration counts of Table II; the largest trains the main model (default 100,300,500)",
    )
    exp.add_argument("--labels", default="idm", choices=("idm", "expert"), help="demonstration labels (default idm)")
    exp.add_argument(
        "--chains",
        default="upn,map",
        help="chains to run: upn (the paper's FDN + IDM + UPN), map (place map + map policy), or both "
        "(default upn,map)",
    )
    exp.add_argument("--seed", type=SEED, default=0)
    exp.add_argument(
        "--realism",
        type=realism_flag,
        default=PROFILES["exact"],
        metavar="SPEC",
        help=REALISM_HELP + "; default exact (results of another go to OUT/<world>_<spec>/)",
    )
    exp.add_argument("--device", choices=("auto", "cpu", "cuda"))
    exp.set_defaults(func=_experiment)

    demo = sub.add_parser(
        "demo",
        help="the best chain end to end on NavWorld (about 10 minutes on a CPU)",
        description=(
            "Collect the paper's data in NavWorld (500 human demonstrations, 200 robot walks), build a "
            "place map (a pixel IDM trained on the walks labels the demonstrations), and evaluate the "
            "map policy against the oracle and a random policy; ends with a success-rate table, "
            "DIR/report.md (with the `legnav eval` command that reproduces its row) and DIR/eval.rrd."
            "\n\nexample:\n  legnav demo -o demo/"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    demo.add_argument(
        "-o", "--output", required=True, type=output_folder, help="folder for logs, models, report and .rrd"
    )
    demo.add_argument(
        "--minutes",
        type=Float(0, 10**5, lo_open=True),
        default=9.0,
        help="the wall time the report is measured against (default 9)",
    )
    demo.add_argument("--seed", type=SEED, default=0)
    demo.add_argument(
        "--realism",
        type=realism_flag,
        default=PROFILES["real"],
        metavar="SPEC",
        help=REALISM_HELP + "; default real (exact for the deterministic sim)",
    )
    demo.set_defaults(func=_demo)


def _experiment(args: argparse.Namespace) -> int:
    from .experiment import ExperimentConfig, run_paper

    worlds = WORLDS if args.world == "both" else (args.world,)
    cfg = ExperimentConfig(
        budget_cpu_s=args.budget,
        episodes=args.episodes,
        seed=args.seed,
        device=args.device,
        preset=args.preset,
        demos=args.demos,
        labels=args.labels,
        chains=tuple(c.strip() for c in args.chains.split(",") if c.strip()),
        realism=args.realism,
    )
    for w in worlds:
        md = run_paper(w, args.output, cfg)
        print(f"wrote {md}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    md = run_demo(args.output, minutes=args.minutes, seed=args.seed, realism=args.realism)
    print(md.read_text())
    return 0
