"""`legnav train imitation` and `legnav eval` (policies in the sim): argument parsing only; the
work is in the modules they import. (`legnav experiment` and `legnav demo`: pipelines/commands.py.)"""

from __future__ import annotations

import argparse
from typing import Any

from ..errors import UsageError
from ..flags import command_group
from ..flags import COUNT, LEARNING_RATE, LOGS_HELP, SEED, Float, Int, Numbers, output_file, output_folder
from ..sim.names import WORLD_NAMES as WORLDS
from ..sim.realism import PROFILES, REALISM_HELP, realism_flag


#: Optimal task distances in steps (an evaluation episode lasts ceil(1.5 d) steps).
_distances = Numbers(Int(1, 2000))
_BATCH = Int(1, 65536)


def register(sub: Any) -> None:
    _, train = command_group(sub, "train", "train models from log folders")
    p = train.add_parser(
        "imitation",
        help="train the UPN imitation model on labelled demonstrations",
        description=(
            "Train the UPN-style imitation model (latent dynamics + gradient-descent planner, "
            "paper Section IV-B) on demonstration logs. With --fdn it plans in the FDN's "
            "perspective-invariant state features (the paper's method); without it, in its own "
            "pixel latents (the UPN baselines).\n\nexample:\n  legnav train imitation --fdn fdn.pt "
            "logs/navworld/human -o upn.pt --labels idm --steps 3000"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help="demonstration " + LOGS_HELP)
    p.add_argument("-o", "--output", required=True, type=output_file, help="the UPN checkpoint to write")
    p.add_argument("--force", action="store_true", help="overwrite -o if it exists")
    p.add_argument("--fdn", help="FDN checkpoint whose state features the model plans in (omit: pixel UPN)")
    p.add_argument("--labels", default="expert", help="action source: expert, idm, gui or flow (default expert)")
    p.add_argument("--steps", type=COUNT, default=3000, help="training steps (default 3000)")
    p.add_argument("--batch-size", type=_BATCH, default=32, help="windows per step through the planner (default 32)")
    p.add_argument(
        "--prior-batch-size",
        type=_BATCH,
        default=256,
        help="windows per step for the plan prior and the other cheap heads (default 256)",
    )
    p.add_argument("--lr", type=LEARNING_RATE, default=1e-3)
    p.add_argument("--horizon", type=Int(1, 1000), default=10, help="longest plan H (default 10)")
    p.add_argument("--cameras", default="", help="comma-separated training cameras (default: the human ones)")
    p.add_argument("--image-size", type=Int(16, 512), default=64, help="image size without --fdn (default 64)")
    p.add_argument("--no-reverse", action="store_true", help="no time-reversed demonstrations")
    p.add_argument("--no-stay", action="store_true", help="no stay-in-place sequences")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), help="default: CUDA when present")
    p.add_argument("--cache-dir", help="decoded-frame cache (default ~/.cache/legnav/frames)")
    p.add_argument(
        "--learn-latent",
        action="store_true",
        help="with --fdn: plan in a learnt latent on top of the features, not in the feature space",
    )
    p.add_argument(
        "--plan-prior",
        action="store_true",
        help="start the planner from a learnt plan prior instead of zeros (UPNConfig.plan_prior; "
        "measured best with --inner-lr 0.05,0.025 on FDN features)",
    )
    p.add_argument(
        "--inner-lr",
        type=Numbers(Float(0, 100, lo_open=True), count=2),
        default=(0.5, 0.25),
        help="plan step size for the first and second half of the inner updates (default 0.5,0.25: UPN's)",
    )
    p.set_defaults(func=_train_imitation)

    eval_parser, _ = command_group(sub, "eval", "evaluate models and policies")
    _add_eval_options(eval_parser)


def _add_eval_options(p: argparse.ArgumentParser) -> None:
    p.description = (
        (p.description or "") + "\n\nWithout a sub-command, evaluate a navigation policy in the sim: start and goal "
        "at exactly optimal distance d, the goal image from a human camera, robot-camera observations, "
        "ceil(1.5 d) steps, success when the state equals the goal (under a realism: stopped within one step and "
        "half a turn of where the goal photo was taken, docs/REALISM.md). Every episode is recorded as an "
        "eval log (`legnav replay DIR`); DIR/report.md and report.json give success rates with 95 % "
        "intervals, DIR/strips/ the Figure-7 strips.\n\nexample:\n  legnav eval --world navworld --fdn fdn.pt "
        "--policy upn.pt --distance 2,5,10 --episodes 100 --seed 1000 -o eval/"
    )
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("--world", choices=WORLDS, help="the sim world to evaluate in")
    p.add_argument(
        "--policy",
        help="a place map (MAP.npz, `legnav map build`: the map policy), a UPN checkpoint, or `oracle` / "
        "`random` (scripted)",
    )
    p.add_argument("--fdn", help="the FDN the UPN plans in (default: the one it was trained with)")
    p.add_argument("--distance", type=_distances, default=(2, 5, 10), help="optimal distances (default 2,5,10)")
    p.add_argument("--episodes", type=Int(1, 1_000_000), default=100, help="episodes per distance (default 100)")
    p.add_argument("--seed", type=SEED, default=1000, help="task seed (default 1000)")
    p.add_argument("--world-seed", type=SEED, default=0, help="world layout seed (default 0: the canonical world)")
    p.add_argument("--image-size", type=Int(64, 128), default=64, choices=(64, 128), help="render size (default 64)")
    p.add_argument("--goal-camera", default="", help="comma-separated human cameras for goals (default all)")
    p.add_argument(
        "--realism", type=realism_flag, default=PROFILES["exact"], metavar="SPEC", help=REALISM_HELP + "; default exact"
    )
    p.add_argument("--name", help="policy name in the report (default: the checkpoint's stem)")
    p.add_argument("--no-record", action="store_true", help="do not write eval logs")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"))
    p.add_argument("-o", "--output", type=output_folder, help="output folder (logs, strips, report.md, report.json)")
    p.set_defaults(func=_eval_policy)


# -- handlers (heavy imports inside) -------------------------------------------------------


def _train_imitation(args: argparse.Namespace) -> int:
    from .models.imitation import UPNConfig
    from .train.imitation import ImitationTrainConfig, train_imitation

    cams = tuple(c for c in args.cameras.split(",") if c)
    cfg = ImitationTrainConfig(
        steps=args.steps,
        batch_size=args.batch_size,
        prior_batch_size=args.prior_batch_size,
        lr=args.lr,
        labels=args.labels.lower(),
        cameras=cams,
        reverse=not args.no_reverse,
        stay=not args.no_stay,
        seed=args.seed,
    )
    if args.output.exists() and not args.force:
        raise UsageError(f"-o {args.output}: already exists (pass --force to overwrite)")
    from .data.log_kinds import require_demonstrations

    require_demonstrations(args.logs, command="train imitation")
    mcfg = UPNConfig(
        horizon=args.horizon,
        image_size=args.image_size,
        learn_latent=args.learn_latent,
        plan_prior=args.plan_prior,
        inner_lr=tuple(args.inner_lr),
    )
    result = train_imitation(
        args.logs, args.output, fdn_path=args.fdn, model_cfg=mcfg, cfg=cfg, device=args.device, cache_dir=args.cache_dir
    )
    print(f"wrote {args.output}: " + ", ".join(f"{k}={v}" for k, v in result.items()))
    return 0


def _eval_policy(args: argparse.Namespace) -> int:
    if not args.world or not args.policy or not args.output:
        raise UsageError("`legnav eval` needs --world, --policy and -o (or a sub-command: `legnav eval --help`)")
    from ..sim import make_world
    from .evaluation.evaluate import EvalConfig, evaluate_policy, write_reports

    world = make_world(args.world, seed=args.world_seed, image_size=args.image_size)
    cams = tuple(c for c in args.goal_camera.split(",") if c)
    cfg = EvalConfig(
        distances=args.distance,
        episodes=args.episodes,
        seed=args.seed,
        goal_cameras=cams,
        record=not args.no_record,
        realism=args.realism,
    )
    from .policy import load_policy, policy_name

    policy = load_policy(args.policy, fdn=args.fdn, world=world, device=args.device, seed=args.seed)
    report = evaluate_policy(world, policy, cfg, args.output, name=args.name or policy_name(args.policy))
    md = write_reports(args.output, [report], cfg=cfg, title=f"Evaluation of {report.name} in {world.name}")
    print(md.read_text().split("\n\nSuccess rate")[0])
    print(f"\nwrote {md} and {md.with_suffix('.json')}")
    return 0
