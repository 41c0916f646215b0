"""FDN losses: the paper's cycle loss (Section IV-A) and the TCN triplet baseline
(Section VI), alone or summed.

cycle:   |I_i^q - R(F(I_i^p), P(I_j^q))| + |I_j^p - R(F(I_j^q), P(I_i^p))|   (mean L1)
triplet: [ |F(I_i^p) - F(I_i^q)|^2 - |F(I_i^p) - F(n)|^2 + alpha ]_+ on L2-normalised
         features, n the semi-hard in-batch negative (TCN; margin 0.2), the
         paper's I_j^p being one of the candidates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch
import torch.nn.functional as F


class Disentangler(Protocol):
    def state(self, x: torch.Tensor) -> torch.Tensor: ...
    def perspective(self, x: torch.Tensor) -> torch.Tensor: ...
    def decode(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor: ...


@dataclass
class FDNLoss:
    loss: torch.Tensor
    cycle: torch.Tensor | None = None
    triplet: torch.Tensor | None = None
    pred_iq: torch.Tensor | None = None
    """R(F(I_i^p), P(I_j^q)): the prediction of I_i^q (paper Fig. 6, last column)."""
    pred_jp: torch.Tensor | None = None


def cycle_loss(
    model: Disentangler,
    ip: torch.Tensor,
    jq: torch.Tensor,
    iq: torch.Tensor,
    jp: torch.Tensor,
    f: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, prediction of I_i^q, prediction of I_j^p) for (B, 3, S, S) batches;
    `f`: F of cat([I_i^p, I_j^q]) when the caller has it already."""
    B = ip.shape[0]
    if f is None:
        f = model.state(torch.cat([ip, jq]))  # (2B, d): f_i, f_j
    g = model.perspective(torch.cat([ip, jq]))  # (2B, d): g^p, g^q
    # Swap the perspectives: state of i with perspective q, state of j with perspective p.
    pred = model.decode(f, torch.cat([g[B:], g[:B]]))  # (2B, 3, S, S)
    pred_iq, pred_jp = pred[:B], pred[B:]
    loss = (iq - pred_iq).abs().mean() + (jp - pred_jp).abs().mean()
    return loss, pred_iq, pred_jp


def semihard_triplet_loss(
    emb: torch.Tensor, labels: torch.Tensor, anchors: torch.Tensor, positives: torch.Tensor, margin: float
) -> torch.Tensor:
    """Mean triplet loss over `anchors` (indices into emb), each with its positive,
    against the semi-hard negative among all rows of another label: the nearest one
    farther than the positive, else (none farther) the farthest one."""
    d = torch.cdist(emb[anchors], emb).pow(2)  # (A, N) squared distances
    d_ap = d.gather(1, positives[:, None]).squeeze(1)  # (A,)
    neg = labels[None, :] != labels[anchors][:, None]  # (A, N)
    has_neg = neg.any(1)
    if not bool(has_neg.any()):
        return emb.sum() * 0.0
    inf = torch.finfo(d.dtype).max
    outside = neg & (d > d_ap[:, None])
    nearest_outside = torch.where(outside, d, torch.full_like(d, inf)).min(1).values
    farthest = torch.where(neg, d, torch.full_like(d, -inf)).max(1).values
    d_an = torch.where(outside.any(1), nearest_outside, farthest)
    per = F.relu(d_ap - d_an + margin)
    return per[has_neg].mean()


def fdn_loss(
    model: Disentangler,
    images: torch.Tensor,
    state_ids: torch.Tensor,
    *,
    kind: str,
    margin: float = 0.2,
    triplet_weight: float = 1.0,
) -> FDNLoss:
    """`images`: (B, 4, 3, S, S) = I_i^p, I_j^q, I_i^q, I_j^p; `state_ids`: (B, 2)."""
    ip, jq, iq, jp = images.unbind(1)
    B = ip.shape[0]
    if kind not in ("cycle", "triplet", "cycle+triplet"):
        raise ValueError(f"unknown FDN loss {kind!r}")
    out = FDNLoss(loss=images.new_zeros(()))
    f_all = model.state(torch.cat([ip, jq, iq, jp])) if "triplet" in kind else None  # (4B, d)
    if kind in ("cycle", "cycle+triplet"):
        f = None if f_all is None else f_all[: 2 * B]
        out.cycle, out.pred_iq, out.pred_jp = cycle_loss(model, ip, jq, iq, jp, f)
        out.loss = out.loss + out.cycle
    if f_all is not None:
        emb = F.normalize(f_all, dim=1)
        si, sj = state_ids[:, 0], state_ids[:, 1]
        labels = torch.cat([si, sj, si, sj])
        ar = torch.arange(B, device=images.device)
        anchors = torch.cat([ar, ar + B])  # I_i^p and I_j^q
        positives = torch.cat([ar + 2 * B, ar + 3 * B])  # I_i^q and I_j^p
        out.triplet = semihard_triplet_loss(emb, labels, anchors, positives, margin)
        out.loss = out.loss + triplet_weight * out.triplet
    return out
