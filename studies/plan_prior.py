"""Does a learnt plan prior help the UPN on FDN features? Side-by-side variants.

    python studies/plan_prior.py --experiment results/navworld --out /tmp/plan_prior

Trains UPN variants on one experiment's human demonstrations and cycle FDN (the
stages `legnav experiment paper` wrote: `data/human`, `models/fdn_cycle.pt`), each
with the same CPU-time limit on its training loop, then evaluates them on the same
tasks as `legnav eval` (task seed 1000, human-view goal, robot camera, limit
ceil(1.5 d)). Variants (UPNConfig fields):

* `upn`: the repo's UPN as the experiment trains it (planner starts from zeros);
* `prior`: plan prior, UPN's inner step sizes (0.5, 0.25);
* `prior_gentle`: plan prior, inner step sizes (0.05, 0.025);
* `prior_only`: the plan prior alone, no inner planning (a goal-conditioned
  behaviour-cloning policy: what the prior can do without M).

A trained variant is reused when its checkpoint exists under `--out`. Prints one
line per variant and a JSON line.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from legnav.learning.evaluation.evaluate import EvalConfig, evaluate_policy
from legnav.learning.models.imitation import UPNConfig
from legnav.learning.policy import load_policy
from legnav.learning.models.imitation import load_upn
from legnav.learning.train.imitation import ImitationTrainConfig, train_imitation
from legnav.sim import make_world

VARIANTS: dict[str, dict] = {
    "upn": {},
    "prior": {"plan_prior": True},
    "prior_gentle": {"plan_prior": True, "inner_lr": (0.05, 0.025)},
    "prior_only": {"plan_prior": True, "inner_steps": 0, "mpc_inner_steps": 0},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--experiment", required=True, help="an experiment's world folder, e.g. results/navworld")
    ap.add_argument("--out", required=True, help="folder for the variants' checkpoints")
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated subset of {','.join(VARIANTS)}")
    ap.add_argument("--labels", default="expert", help="demonstration labels (default expert)")
    ap.add_argument("--limit", type=float, default=400.0, help="CPU seconds per training loop (default 400)")
    ap.add_argument("--distance", default="2,5,10")
    ap.add_argument("--episodes", type=int, default=50)
    args = ap.parse_args()
    torch.set_num_threads(1)
    root, out = Path(args.experiment), Path(args.out)
    world_name = root.name
    logs = sorted(p for p in (root / "data" / "human").glob("*.mcap") if not p.name.endswith(".labels.mcap"))
    fdn = root / "models" / "fdn_cycle.pt"
    if not logs or not fdn.is_file():
        raise SystemExit(f"{root}: needs data/human/*.mcap and models/fdn_cycle.pt (run `legnav experiment paper`)")
    world = make_world(world_name, seed=0, image_size=64)
    ecfg = EvalConfig(
        distances=tuple(int(d) for d in args.distance.split(",")), episodes=args.episodes, seed=1000, record=False
    )
    rows = {}
    for name in args.variants.split(","):
        path = out / f"{name}.pt"
        if not path.exists():
            tcfg = ImitationTrainConfig(steps=1_000_000, labels=args.labels, seed=0, time_limit_s=args.limit)
            train_imitation(logs, path, fdn_path=fdn, model_cfg=UPNConfig(**VARIANTS[name]), cfg=tcfg, progress=False)
        train = load_upn(path)[1].get("metrics", {})
        t0 = time.process_time()
        rep = evaluate_policy(world, load_policy(path, fdn=fdn), ecfg, out / f"eval_{name}", name=name, progress=False)
        rows[name] = {
            "success": {s.distance: round(100 * s.success_rate, 1) for s in rep.summaries},
            "steps": train.get("steps"),
            "val_acc": train.get("val_acc"),
            "eval_cpu_s": round(time.process_time() - t0, 1),
        }
        print(name, rows[name], flush=True)
    world.close()
    print(json.dumps({"world": world_name, "episodes": args.episodes, "limit_s": args.limit, "variants": rows}))


if __name__ == "__main__":
    main()
