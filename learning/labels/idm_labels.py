"""`legnav label idm`: label human demonstrations with the inverse dynamics model.

For each pair of consecutive steps of an episode, every chosen camera's frames
go through the frozen FDN's F and the IDM; the softmax probabilities are
averaged over the cameras, the argmax is the label and its probability the
confidence (paper Section IV-B: the IDM, trained on robot walks, applied to the
features of human demonstrations). `label_idm` is the command: it checks the logs,
loads the models, labels and writes each log's sidecar.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ...progress import progress_bar
from ...schemas import Action, Role, Source
from ..data.datasets import StepTable, transitions
from ..models.fdn import FDN
from ..models.idm import IDM
from ...log.labels import Label, check_unlocked, write_labels
from ..data.log_kinds import require_demonstrations
from ..options import LabelIDMOptions
from ..train.idm import encode_transitions, load_fdn_and_idm, predict


def idm_labels(
    table: StepTable,
    fdn: FDN,
    idm: IDM,
    *,
    cameras: Sequence[str] | None = None,
    device: torch.device,
    precision: str = "fp32",
    progress: bool = False,
) -> dict[int, list[Label]]:
    """log id -> labels, for every consecutive step pair seen by a camera.
    Default cameras: the rigs' human cameras (all cameras if none is declared)."""
    cams = list(cameras) if cameras else (table.cameras(Role.HUMAN) or table.cameras())
    items = transitions(table, cameras=cams, sources=None)
    out: dict[int, list[Label]] = {}
    if not items:
        return out
    enc = encode_transitions(fdn, table, items, device=device, precision=precision, progress=progress)
    probs = predict(idm, enc, device)  # (n, 5)
    summed: dict[int, torch.Tensor] = {}
    counts: dict[int, int] = {}
    for t, p in zip(items, probs):
        summed[t.step] = summed.get(t.step, torch.zeros(len(Action))) + p
        counts[t.step] = counts.get(t.step, 0) + 1
    for sid, total in summed.items():
        mean = total / counts[sid]
        s = table.steps[sid]
        out.setdefault(s.log_id, []).append(Label(s.index, s.stamp_ns, Action(int(mean.argmax())), float(mean.max())))
    return out


def label_idm(opts: LabelIDMOptions) -> tuple[int, int, int]:
    """`legnav label idm`: (steps labelled, logs labelled, logs). Refused before any work
    (a random walk, a log without a human camera, a log whose `label gui` is open)."""
    check_unlocked(require_demonstrations(opts.logs, command="label idm", human_camera=True, cameras=opts.cameras))
    fdn, idm, _, device, precision = load_fdn_and_idm(opts)
    table = StepTable.load(opts.logs, size=fdn.cfg.image_size, cache_dir=opts.cache_dir, progress=opts.progress)
    labels = idm_labels(
        table, fdn, idm, cameras=opts.cameras, device=device, precision=precision, progress=opts.progress
    )
    total = 0
    for log_id, path in enumerate(
        progress_bar(table.logs, desc="writing labels", unit="log", disable=not opts.progress, leave=False)
    ):
        labs = labels.get(log_id, [])
        if labs:
            write_labels(path, labs, Source.IDM, log_sha256=table.stores[log_id].sha256)
            total += len(labs)
    return total, sum(1 for k in labels if labels[k]), len(table.logs)
