"""`legnav train fdn|idm`, `legnav label idm|flow`, `legnav eval fdn|idm|labels`:
argument parsing only; the work is in the modules each handler imports."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ..cli import command_group
from ..errors import CheckpointError, UsageError
from ..flags import COUNT, FRACTION, LEARNING_RATE, LOGS_HELP, SEED, THREADS, Duration, Float, Int, output_file

if TYPE_CHECKING:
    import numpy as np

log = logging.getLogger("legnav")
_FMT = argparse.RawDescriptionHelpFormatter


def _cameras(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


def _common(p: argparse.ArgumentParser, *, cameras_help: str) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help=LOGS_HELP)
    p.add_argument("--cameras", type=_cameras, help=cameras_help)
    p.add_argument("--cache-dir", type=Path, metavar="DIR",
                   help="decoded-frame cache (default $LEGNAV_CACHE_DIR/frames or ~/.cache/legnav/frames)")
    p.add_argument("--device", default="auto", help="auto (CUDA when present, default), cpu or cuda")
    p.add_argument("--precision", default="auto",
                   help="auto (bf16 autocast where the CPU/GPU has bf16 matrix units, else fp32), bf16 or fp32")
    p.add_argument("--threads", type=THREADS, metavar="N",
                   help="CPU threads for torch (default: one per core; 1 is faster on a busy machine)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _training(p: argparse.ArgumentParser, *, steps: int) -> None:
    p.add_argument("-o", "--output", type=output_file, required=True, metavar="MODEL.pt", help="checkpoint to write")
    p.add_argument("--steps", type=COUNT, default=steps, help=f"total optimisation steps (default {steps}); "
                   "with --resume, train until this many")
    p.add_argument("--resume", action="store_true", help="continue the checkpoint at -o from its saved step")
    p.add_argument("--force", action="store_true", help="overwrite -o and start again")
    p.add_argument("--val-fraction", type=FRACTION, default=0.1, help="episodes held out (default 0.1), by a hash "
                   "of the episode, saved in the checkpoint")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--batch-size", type=Int(1, 65536), help="global batch (default 32, split over torchrun ranks)")
    p.add_argument("--lr", type=LEARNING_RATE, help="Adam learning rate (default 0.0035, the paper's)")
    p.add_argument("--rerun", type=output_file, metavar="OUT.rrd", help="save loss curves (and FDN Figure 6 grids) to OUT.rrd")
    p.add_argument("--time-limit", type=Duration(), metavar="T",
                   help="stop and save after this much training time (1800, 30m, 1.5h)")
    p.add_argument("--cpu-time-limit", type=Duration(), metavar="T",
                   help="stop and save once training has used this much CPU time (all threads)")


def register(sub: Any) -> None:
    _, train = command_group(sub, "train", "train models from log folders")
    p = train.add_parser(
        "fdn", formatter_class=_FMT,
        help="train the feature disentanglement network on aligned multi-camera demos",
        description=(
            "Train the FDN (state encoder F, perspective encoder P, decoder R; paper Section IV-A) on "
            "time-aligned\nframes of several cameras. Losses: cycle (the paper's), triplet (TCN baseline), "
            "cycle+triplet.\nPresets: cpu (64 px, ngf 32, 3 blocks, pooled to 4x4), paper (128 px, ngf 64, "
            "6 blocks; GPU).\nAlso runs under torchrun --nproc_per_node=N (DDP: gloo on CPU, nccl on GPU).\n\n"
            "Example:\n  legnav train fdn logs/navworld/human -o fdn.pt --preset cpu --loss cycle --steps 1000 "
            "--rerun fdn.rrd\n  torchrun --nproc_per_node=2 -m legnav train fdn logs/navworld/human -o fdn.pt"
        ),
    )  # fmt: skip
    _common(p, cameras_help="comma-separated training cameras (default: the rigs' human cameras; the robot "
            "camera stays unseen, zero-shot)")
    _training(p, steps=1000)
    p.add_argument("--preset", help="cpu (default) or paper; tiny is for tests")
    p.add_argument("--loss", help="cycle (default), triplet or cycle+triplet")
    p.add_argument("--figure-every", type=COUNT, default=100, metavar="N", help="Figure 6 grid every N steps (default 100)")
    p.add_argument("--checkpoint-every", type=COUNT, default=200, metavar="N", help="save every N steps (default 200)")
    p.set_defaults(func=_train_fdn)

    p = train.add_parser(
        "idm", formatter_class=_FMT,
        help="train the inverse dynamics model on robot random walks",
        description=(
            "Train the IDM: (F(I_t), F(I_t+1)) -> the action between them, on robot random walks, with the "
            "FDN frozen.\nBlocked moves (they look like STAY) are left out.\n\n"
            "Example:\n  legnav train idm --fdn fdn.pt logs/navworld/robot -o idm.pt --steps 3000"
        ),
    )  # fmt: skip
    p.add_argument("--fdn", type=Path, required=True, metavar="FDN.pt", help="the trained FDN (frozen)")
    _common(p, cameras_help="comma-separated cameras (default: the rigs' robot cameras)")
    _training(p, steps=3000)
    p.add_argument("--hidden", type=Int(1, 65536), default=256, help="MLP width (default 256)")
    p.set_defaults(func=_train_idm)

    _, label = command_group(sub, "label", "label the actions of human demonstrations (GUI, IDM, optical flow)")
    p = label.add_parser(
        "idm", formatter_class=_FMT,
        help="label demonstrations with the inverse dynamics model (source IDM)",
        description=(
            "Write <log>.labels.mcap beside each log with the IDM's action and confidence for every step that "
            "has a next\nstep, averaged over the human cameras. The log itself is never modified; other "
            "sources' labels in an\nexisting sidecar are kept. Refused, before any work: a random walk, a log "
            "with only robot cameras\n(unless --cameras), a log whose `label gui` is open.\n\n"
            "Example:\n  legnav label idm --fdn fdn.pt --idm idm.pt logs/navworld/human"
        ),
    )  # fmt: skip
    p.add_argument("--fdn", type=Path, required=True, metavar="FDN.pt")
    p.add_argument("--idm", type=Path, required=True, metavar="IDM.pt")
    _common(p, cameras_help="comma-separated cameras to label from (default: the human cameras)")
    p.set_defaults(func=_label_idm)

    p = label.add_parser(
        "flow", formatter_class=_FMT,
        help="label demonstrations from dense optical flow (source FLOW), no model",
        description=(
            "OpenCV Farneback flow between consecutive step frames, fitted with an affine model: expansion = "
            "forward,\ncontraction = backward, horizontal shift = a turn, little flow = stay; the cameras vote. "
            "Writes\n<log>.labels.mcap beside each log (source FLOW) and never modifies the log. Refused, before "
            "any work:\na random walk, a log with only robot cameras (unless --cameras), a log whose `label gui` is open.\n\n"
            "Example:\n  legnav label flow logs/navworld/human"
        ),
    )  # fmt: skip
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help=LOGS_HELP)
    p.add_argument("--cameras", type=_cameras, help="comma-separated cameras (default: the human cameras)")
    p.add_argument("--max-side", type=Int(16, 4096), default=128, help="downscale frames to this many pixels first (default 128)")
    p.add_argument("--stay-fraction", type=Float(0, 1, lo_open=True), default=None, help="median flow below this fraction of the width is STAY")
    p.add_argument("--turn-ratio", type=Float(0, 1000, lo_open=True), default=None, help="a turn when shift > ratio x expansion")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_label_flow)

    _, ev = command_group(sub, "eval", "evaluate models and policies")
    p = ev.add_parser(
        "fdn", formatter_class=_FMT,
        help="FDN perspective invariance (top-1 retrieval among K states) and reconstruction error",
        description=(
            "On the held-out episodes (those the checkpoint did not train on): for each camera pair, the share "
            "of states\nwhose F from the query camera is nearest (cosine) to its own F from the gallery camera "
            "among K distinct\nstates (chance 1/K); and the L1 of R(F(I_i^p), P(I_j^q)) against I_i^q.\n\n"
            "Example:\n  legnav eval fdn --fdn fdn.pt logs/navworld/human --k 50\n\n"
            "--all-states (logs of every camera: legnav sim demos --rig all): each held-out robot frame's nearest\n"
            "neighbour among the human frames of all other episodes (exact state, within one move; per human camera\n"
            "and pooled), a ridge probe features -> pose (R^2 of x, y, heading; median position error) and img/s;\n"
            "held out: episodes with index % 5 == 0 (less any the FDN trained on). --pixels N scores NxN\n"
            "mean-centred unit pixels instead of an FDN, the baseline a feature must beat.\n"
            "  legnav eval fdn --all-states --fdn fdn.pt logs/navworld/all\n"
            "  legnav eval fdn --all-states --pixels 32 logs/navworld/all"
        ),
    )  # fmt: skip
    p.add_argument("--fdn", type=Path, metavar="FDN.pt", help="the FDN to evaluate (required, except with --pixels)")
    p.add_argument("--all-states", action="store_true", help="proxy metrics among all states (see above)")
    p.add_argument("--pixels", type=Int(2, 256), metavar="N",
                   help="with --all-states: score NxN mean-centred unit-length pixels instead of --fdn")
    p.add_argument("--ridge", type=Float(0, 1e6, lo_open=True), metavar="LAMBDA",
                   help="with --all-states: the probe's ridge strength (default: chosen on training episodes)")
    _common(p, cameras_help="comma-separated gallery cameras (default: the training cameras)")
    p.add_argument("--query-camera", help="query camera (default: the robot camera if the logs have it, "
                   "else each gallery camera against the others)")
    p.add_argument("--k", type=Int(2, 100_000), default=50, help="candidates per retrieval (default 50)")
    p.add_argument("--samples", type=Int(1, 1_000_000), default=256, help="reconstruction samples (default 256)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=_eval_fdn)

    p = ev.add_parser(
        "idm", formatter_class=_FMT, help="IDM accuracy on held-out robot walks",
        description="Accuracy and confusion matrix on the walks' episodes the IDM did not train on.\n\n"
        "Example:\n  legnav eval idm --fdn fdn.pt --idm idm.pt logs/navworld/robot",
    )
    p.add_argument("--fdn", type=Path, required=True, metavar="FDN.pt")
    p.add_argument("--idm", type=Path, required=True, metavar="IDM.pt")
    _common(p, cameras_help="comma-separated cameras (default: the IDM's training cameras)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_eval_idm)

    p = ev.add_parser(
        "labels", formatter_class=_FMT, help="label accuracy against the EXPERT actions of sim demonstrations",
        description="For each label source in the sidecars (gui, idm, flow): agreement with the EXPERT action "
        "of the same step,\ncoverage and the confusion matrix.\n\nExample:\n  legnav eval labels logs/navworld/human",
    )
    p.add_argument("logs", nargs="+", metavar="LOG_OR_DIR", help=LOGS_HELP)
    p.add_argument("--source", help="only this source (gui, idm or flow)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_eval_labels)


# -- handlers (heavy imports inside) -------------------------------------------------------


def _train_fdn(args: argparse.Namespace) -> int:
    from .train_fdn import TrainFDNOptions, train_fdn

    train_fdn(TrainFDNOptions(
        logs=args.logs, output=args.output, preset=args.preset, loss=args.loss, steps=args.steps,
        cameras=args.cameras, val_fraction=args.val_fraction, seed=args.seed, batch_size=args.batch_size,
        lr=args.lr, cache_dir=args.cache_dir, rerun=args.rerun, figure_every=args.figure_every,
        checkpoint_every=args.checkpoint_every, resume=args.resume, force=args.force,
        time_limit_s=args.time_limit, cpu_time_limit_s=args.cpu_time_limit, device=args.device, precision=args.precision, threads=args.threads,
        progress=not args.quiet,
    ))  # fmt: skip
    return 0


def _train_idm(args: argparse.Namespace) -> int:
    from .train_idm import TrainIDMOptions, train_idm

    result = train_idm(TrainIDMOptions(
        logs=args.logs, fdn=args.fdn, output=args.output, steps=args.steps, cameras=args.cameras,
        val_fraction=args.val_fraction, seed=args.seed, batch_size=args.batch_size, lr=args.lr,
        hidden=args.hidden, cache_dir=args.cache_dir, rerun=args.rerun, resume=args.resume, force=args.force,
        time_limit_s=args.time_limit, cpu_time_limit_s=args.cpu_time_limit, device=args.device, precision=args.precision, threads=args.threads,
        progress=not args.quiet,
    ))  # fmt: skip
    last = result.history[-1] if result.history else {}
    if "val_acc" in last:
        log.info("held-out accuracy %.3f at step %d", last["val_acc"], result.step)
    return 0


def _models(args: argparse.Namespace) -> tuple[Any, Any, dict[str, Any], Any, str]:
    """(fdn, idm, idm payload, device, precision), checking the IDM was trained on this FDN."""
    from .device import pick_device, resolve_precision
    from .frame_cache import file_sha256
    from .fdn import load_fdn
    from .device import set_threads
    from .train_idm import load_idm

    set_threads(args.threads)
    device = pick_device(prefer=args.device)
    fdn, _ = load_fdn(args.fdn, device)
    idm, payload = load_idm(args.idm, device)
    if payload.get("fdn_sha256") != file_sha256(args.fdn):
        raise CheckpointError(
            f"{args.idm}: trained on the features of another FDN ({payload.get('fdn_path')}), not {args.fdn}"
        )
    return fdn, idm, payload, device, resolve_precision(args.precision, device)


def _label_idm(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..schemas import Source
    from .datasets import StepTable
    from .idm_labels import idm_labels
    from .label_writer import check_unlocked, write_labels
    from .log_kinds import require_demonstrations

    check_unlocked(require_demonstrations(args.logs, command="label idm", human_camera=True, cameras=args.cameras))
    fdn, idm, _, device, precision = _models(args)
    table = StepTable.load(args.logs, size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=not args.quiet)
    labels = idm_labels(table, fdn, idm, cameras=args.cameras, device=device, precision=precision, progress=not args.quiet)
    total = 0
    for log_id, path in enumerate(tqdm(table.logs, desc="writing labels", unit="log", disable=args.quiet, leave=False)):
        labs = labels.get(log_id, [])
        if labs:
            write_labels(path, labs, Source.IDM, log_sha256=table.stores[log_id].sha256)
            total += len(labs)
    print(f"labelled {total} steps in {sum(1 for k in labels if labels[k])} of {len(table.logs)} logs (source IDM)")
    return 0


def _label_flow(args: argparse.Namespace) -> int:
    import dataclasses

    from .flow_labels import FlowConfig, label_logs
    from .label_writer import check_unlocked
    from .log_kinds import require_demonstrations

    overrides = {"max_side": args.max_side, "stay_fraction": args.stay_fraction, "turn_ratio": args.turn_ratio}
    cfg = dataclasses.replace(FlowConfig(), **{k: v for k, v in overrides.items() if v is not None})
    logs = require_demonstrations(args.logs, command="label flow", human_camera=True, cameras=args.cameras)
    check_unlocked(logs)
    total = label_logs(logs, cameras=args.cameras, cfg=cfg, progress=not args.quiet)
    print(f"labelled {total} steps in {len(logs)} logs (source FLOW)")
    return 0


def _eval_fdn(args: argparse.Namespace) -> int:
    if args.all_states or args.pixels is not None:
        return _eval_fdn_all_states(args)
    if args.fdn is None:
        raise UsageError("--fdn is required (or --all-states --pixels N)")
    from ..schemas import Role
    from .datasets import Split, StepTable
    from .device import pick_device, resolve_precision
    from .metrics import fdn_reconstruction, fdn_retrieval
    from .device import set_threads
    from .fdn import load_fdn

    set_threads(args.threads)
    device = pick_device(prefer=args.device)
    precision = resolve_precision(args.precision, device)
    fdn, payload = load_fdn(args.fdn, device)
    table = StepTable.load(args.logs, size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=not args.quiet)
    held = Split.from_dict(payload["split"]).held_out(table.episodes())
    if not held:
        raise UsageError(f"every episode of {' '.join(args.logs)} was used to train {args.fdn}; give held-out logs")
    have = table.cameras()
    gallery = args.cameras or [c for c in payload["cameras"] if c in have]
    robots = [c for c in table.cameras(Role.ROBOT) if c not in gallery]
    query = args.query_camera or (robots[0] if robots else None)
    for c in gallery + ([query] if query else []):
        if c not in have:
            raise UsageError(f"camera {c!r} is not in the logs (they have {', '.join(have)})")
    pairs = [(query, g) for g in gallery] if query else [(a, b) for a in gallery for b in gallery if a != b]
    results = [
        fdn_retrieval(fdn, table, episodes=held, query_camera=q, gallery_camera=g, k=args.k, device=device, precision=precision)
        for q, g in pairs
    ]
    recon = fdn_reconstruction(fdn, table, episodes=held, cameras=gallery, n=args.samples, device=device, precision=precision)
    out = {
        "fdn": str(args.fdn), "loss": fdn.cfg.loss, "held_out_episodes": len(held), "k": args.k,
        "retrieval": [{"query": r.query_camera, "gallery": r.gallery_camera, "top1": r.top1, "queries": r.queries,
                       "states": r.states, "chance": r.chance} for r in results],
        "mean_top1": sum(r.top1 for r in results) / len(results),
        "reconstruction": recon,
    }  # fmt: skip
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{args.fdn} ({fdn.cfg.loss} loss), {len(held)} held-out episodes")
    print(f"top-1 retrieval among K={args.k} states (chance {1 / args.k:.3f}):")
    for r in results:
        print(f"  {r.query_camera:>8} -> {r.gallery_camera:<8} {r.top1:.3f}  ({r.queries} queries over {r.states} states)")
    print(f"  mean {out['mean_top1']:.3f}")
    print(
        f"reconstruction L1 (pixels in [0,1]): {recon['l1']:.4f}; copying I_i^p: {recon['copy_state_image_l1']:.4f}; "
        f"copying I_j^q: {recon['copy_perspective_image_l1']:.4f} ({recon['samples']} samples)"
    )
    return 0


def _eval_fdn_all_states(args: argparse.Namespace) -> int:
    from .datasets import Split, StepTable
    from .device import pick_device, resolve_precision, set_threads
    from .feature_proxies import all_states_report, default_held_out, fdn_encoder, format_report

    if not args.all_states:
        raise UsageError("--pixels needs --all-states")
    if (args.fdn is None) == (args.pixels is None):
        raise UsageError("--all-states: give --fdn FDN.pt or --pixels N (one of them)")
    set_threads(args.threads)
    train = None
    if args.pixels is not None:
        from .nav.features import PixelFeatures

        table = StepTable.load(args.logs, size=args.pixels, cache_dir=args.cache_dir, progress=not args.quiet)
        encode: Callable[[np.ndarray], np.ndarray] = PixelFeatures(args.pixels).encode
        name = f"pixels {args.pixels}x{args.pixels}"
        held = default_held_out(table.episodes())
    else:
        from .fdn import load_fdn

        device = pick_device(prefer=args.device)
        fdn, payload = load_fdn(args.fdn, device)
        table = StepTable.load(args.logs, size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=not args.quiet)
        held = Split.from_dict(payload["split"]).held_out(default_held_out(table.episodes()))
        if not held:
            raise UsageError(f"{args.fdn} trained on every held-out episode (index % 5 == 0) of these logs; "
                             "train it on the others")
        encode = fdn_encoder(fdn, device=device, precision=resolve_precision(args.precision, device))
        name = f"{args.fdn} ({payload.get('preset')}, {fdn.cfg.loss} loss)"
        hist = payload.get("history") or []
        train = {"step": payload.get("step"), "cpu_s": payload.get("train_cpu_s"), "wall_s": payload.get("train_wall_s"),
                 "img_per_s": hist[-1].get("img_s") if hist else None}
        if train["img_per_s"] is None:
            train = None
    report = all_states_report(table, encode, held_out=held, ridge=args.ridge, human_cameras=args.cameras)
    report = {"features": name, **report, **({"train": train} if train else {})}
    print(json.dumps(report) if args.json else format_report(name, report))
    return 0


def _eval_idm(args: argparse.Namespace) -> int:
    from .datasets import Split, StepTable
    from .metrics import format_confusion, idm_accuracy

    fdn, idm, payload, device, precision = _models(args)
    table = StepTable.load(args.logs, size=fdn.cfg.image_size, cache_dir=args.cache_dir, progress=not args.quiet)
    held = Split.from_dict(payload["split"]).held_out(table.episodes())
    if not held:
        raise UsageError(f"every episode of {' '.join(args.logs)} was used to train {args.idm}; give held-out logs")
    cameras = args.cameras or list(payload["cameras"])
    result = idm_accuracy(fdn, idm, table, episodes=held, cameras=cameras, device=device, precision=precision)
    if args.json:
        print(json.dumps({"idm": str(args.idm), "held_out_episodes": len(held), **result.to_dict()}))
        return 0
    print(f"{args.idm}: accuracy {result.accuracy:.3f} on {result.n} held-out transitions ({len(held)} episodes)")
    print(format_confusion(result))
    return 0


def _eval_labels(args: argparse.Namespace) -> int:
    from ..schemas import LABEL_PRIORITY, Source
    from .metrics import format_confusion, label_accuracy

    if args.source:
        try:
            sources: tuple[Source, ...] = (Source.parse(args.source),)
        except ValueError as e:
            raise UsageError(f"--source: {e}") from None
    else:
        sources = LABEL_PRIORITY
    results = label_accuracy(args.logs, sources)
    if not results:
        names = ", ".join(s.name.lower() for s in sources)
        raise UsageError(f"no {names} labels in {' '.join(args.logs)} (run `legnav label idm` or `legnav label flow`)")
    if args.json:
        print(json.dumps({k: v.to_dict() for k, v in results.items()}))
        return 0
    for name, c in results.items():
        print(f"{name}: accuracy {c.accuracy:.3f} against EXPERT on {c.n} steps (coverage {c.coverage:.2f})")
        print(format_confusion(c))
    return 0
