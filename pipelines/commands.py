"""`legnav experiment paper` and `legnav demo`: argument parsing only; the pipelines are in
experiment.py and demo.py beside this module."""

from __future__ import annotations

import argparse
from typing import Any

from ..flags import add_flags, options_from
from ..sim.names import WORLD_NAMES as WORLDS
from .demo import DemoOptions
from .experiment import ExperimentOptions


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
    add_flags(exp, ExperimentOptions)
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
    add_flags(demo, DemoOptions)
    demo.set_defaults(func=_demo)


def _experiment(args: argparse.Namespace) -> int:
    from .experiment import run_paper

    opts = options_from(ExperimentOptions, args)
    cfg = opts.config()
    for w in WORLDS if opts.world == "both" else (opts.world,):
        md = run_paper(w, opts.output, cfg)
        print(f"wrote {md}")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    opts = options_from(DemoOptions, args)
    md = run_demo(opts.output, opts.config(), minutes=opts.minutes)
    print(md.read_text())
    return 0
