"""`legnav label idm`: label human demonstrations with the inverse dynamics model.

For each pair of consecutive steps of an episode, every chosen camera's frames
go through the frozen FDN's F and the IDM; the softmax probabilities are
averaged over the cameras, the argmax is the label and its probability the
confidence (paper Section IV-B: the IDM, trained on robot walks, applied to the
features of human demonstrations).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from ..schemas import Action, Role
from .datasets import StepTable, transitions
from .fdn import FDN
from .idm import IDM
from .label_writer import Label
from .train_idm import encode_transitions, predict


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
        out.setdefault(s.log_id, []).append(
            Label(s.index, s.stamp_ns, Action(int(mean.argmax())), float(mean.max()))
        )
    return out
