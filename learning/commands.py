"""`legnav train fdn|idm`, `legnav label idm|flow`, `legnav eval fdn|idm|labels`: parsing and
dispatch only. Each command's flags are the fields of its options dataclass (learning/options.py);
the work is in the module each handler imports, which returns what the handler prints."""

from __future__ import annotations

import argparse
import json
import logging
from collections.abc import Callable
from typing import Any

from ..flags import command_group
from ..flags import add_flags, options_from
from .options import (
    EvalFDNOptions,
    EvalIDMOptions,
    EvalLabelsOptions,
    LabelFlowOptions,
    LabelIDMOptions,
    TrainFDNOptions,
    TrainIDMOptions,
)

log = logging.getLogger("legnav")
_FMT = argparse.RawDescriptionHelpFormatter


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
    add_flags(p, TrainFDNOptions)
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
    add_flags(p, TrainIDMOptions)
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
    add_flags(p, LabelIDMOptions)
    p.set_defaults(func=_label_idm)

    p = label.add_parser(
        "flow", formatter_class=_FMT,
        help="label demonstrations from dense optical flow (source FLOW), no model",
        description=(
            "OpenCV Farneback flow between consecutive step frames, fitted with an affine model: expansion = "
            "forward,\ncontraction = backward, horizontal shift = a turn, little flow = stay; the cameras vote. "
            "Writes\n<log>.labels.mcap beside each log (source FLOW) and never modifies the log. Refused, before "
            "any work:\na random walk, a log with only robot cameras (unless --cameras), a log whose "
            "`label gui` is open.\n\n"
            "Example:\n  legnav label flow logs/navworld/human"
        ),
    )  # fmt: skip
    add_flags(p, LabelFlowOptions)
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
    add_flags(p, EvalFDNOptions)
    p.set_defaults(func=_eval_fdn)

    p = ev.add_parser(
        "idm",
        formatter_class=_FMT,
        help="IDM accuracy on held-out robot walks",
        description="Accuracy and confusion matrix on the walks' episodes the IDM did not train on.\n\n"
        "Example:\n  legnav eval idm --fdn fdn.pt --idm idm.pt logs/navworld/robot",
    )
    add_flags(p, EvalIDMOptions)
    p.set_defaults(func=_eval_idm)

    p = ev.add_parser(
        "labels",
        formatter_class=_FMT,
        help="label accuracy against the EXPERT actions of sim demonstrations",
        description="For each label source in the sidecars (gui, idm, flow): agreement with the EXPERT action "
        "of the same step,\ncoverage and the confusion matrix.\n\nExample:\n  legnav eval labels logs/navworld/human",
    )
    add_flags(p, EvalLabelsOptions)
    p.set_defaults(func=_eval_labels)


# -- handlers (heavy imports inside) -------------------------------------------------------


def _print(report: Any, as_json: bool, text: Callable[[Any], str]) -> int:
    print(json.dumps(report) if as_json else text(report))
    return 0


def _train_fdn(args: argparse.Namespace) -> int:
    from .train.fdn import train_fdn

    train_fdn(options_from(TrainFDNOptions, args))
    return 0


def _train_idm(args: argparse.Namespace) -> int:
    from .train.idm import train_idm

    result = train_idm(options_from(TrainIDMOptions, args))
    last = result.history[-1] if result.history else {}
    if "val_acc" in last:
        log.info("held-out accuracy %.3f at step %d", last["val_acc"], result.step)
    return 0


def _label_idm(args: argparse.Namespace) -> int:
    from .labels.idm_labels import label_idm

    total, labelled, logs = label_idm(options_from(LabelIDMOptions, args))
    print(f"labelled {total} steps in {labelled} of {logs} logs (source IDM)")
    return 0


def _label_flow(args: argparse.Namespace) -> int:
    from .labels.flow_labels import label_demonstrations

    total, logs = label_demonstrations(options_from(LabelFlowOptions, args))
    print(f"labelled {total} steps in {logs} logs (source FLOW)")
    return 0


def _eval_fdn(args: argparse.Namespace) -> int:
    opts = options_from(EvalFDNOptions, args)
    if opts.all_states or opts.pixels is not None:
        from .evaluation.feature_proxies import eval_all_states, format_report

        return _print(eval_all_states(opts), opts.json, lambda r: format_report(r["features"], r))
    from .evaluation.metrics import eval_fdn, format_fdn_eval

    return _print(eval_fdn(opts), opts.json, format_fdn_eval)


def _eval_idm(args: argparse.Namespace) -> int:
    from .evaluation.metrics import eval_idm, format_idm_eval

    opts = options_from(EvalIDMOptions, args)
    return _print(eval_idm(opts), opts.json, format_idm_eval)


def _eval_labels(args: argparse.Namespace) -> int:
    from .evaluation.metrics import eval_labels, format_label_eval

    opts = options_from(EvalLabelsOptions, args)
    return _print(eval_labels(opts), opts.json, format_label_eval)
