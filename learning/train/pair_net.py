"""Training the pixel IDM (models/pair_net.py) on the robot's walks: views jittered in place and
brightness, so it labels a person's views too (learning/nav/mapping/pair_labels.py labels with it)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ...errors import UsageError
from ..models.pair_net import CLASSES, PairNet, pair_tensor


@dataclass
class PairLabelConfig:
    steps: int = 1500
    """Adam steps per round."""
    batch_size: int = 256
    lr: float = 2e-3
    seed: int = 0
    threads: int = 1
    slip_similarity: float = 0.95
    """A walk's move whose two views are this alike (cosine of mean-centred 32x32 pixels) is taken
    for a slip and left out (real moves: below 0.86; the same pose under sensor noise: above 0.99)."""
    jitter_px: int = 1
    """Each training view shifted by up to this many pixels (independently), and its brightness
    and contrast scaled by up to `jitter_gain`: a person's views are never taken exactly where the
    lattice says, nor with the robot's camera."""
    jitter_gain: float = 0.1
    sure: float = 0.99
    """First-round labels at least this probable (and agreeing with the logs' labels, where
    they have some) train the second round."""


def _jitter(x: torch.Tensor, gen: torch.Generator, px: int, gain: float) -> torch.Tensor:
    """(B, 6, H, W) pairs with each view shifted by up to `px` pixels and scaled in contrast and
    brightness by up to `gain`, independently (edges repeated)."""
    if px <= 0 and gain <= 0:
        return x
    B, _, H, W = x.shape
    out = torch.empty_like(x)
    for v in (0, 3):
        img = x[:, v : v + 3]
        if px > 0:
            pad = torch.nn.functional.pad(img, (px, px, px, px), mode="replicate")
            dx = torch.randint(0, 2 * px + 1, (B,), generator=gen)
            dy = torch.randint(0, 2 * px + 1, (B,), generator=gen)
            rows = (dy[:, None] + torch.arange(H)[None, :])[:, None, :, None].expand(B, 3, H, W + 2 * px)
            img = torch.gather(pad, 2, rows)
            cols = (dx[:, None] + torch.arange(W)[None, :])[:, None, None, :].expand(B, 3, H, W)
            img = torch.gather(img, 3, cols)
        if gain > 0:
            c = 1 + (torch.rand(B, 1, 1, 1, generator=gen) * 2 - 1) * gain
            m = (torch.rand(B, 1, 1, 1, generator=gen) * 2 - 1) * gain
            img = img * c + m
        out[:, v : v + 3] = img
    return out


def train_pair_net(
    sets: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], cfg: PairLabelConfig | None = None
) -> PairNet:
    """Train on (views_a, views_b, actions) sets: views (E, C, 32, 32, 3) uint8 of each
    transition's C cameras, actions (E,) Action ints; a batch draws rows and cameras
    uniformly from all sets together."""
    cfg = cfg or PairLabelConfig()
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cls_of = {int(a): k for k, a in enumerate(CLASSES)}
    flat = []
    for va, vb, acts in sets:
        y = np.array([cls_of.get(int(a), -1) for a in acts])
        keep = np.flatnonzero(y >= 0)
        C = va.shape[1]
        flat.append((va[keep].reshape(-1, *va.shape[2:]), vb[keep].reshape(-1, *vb.shape[2:]), np.repeat(y[keep], C)))
    A = np.concatenate([f[0] for f in flat])
    B = np.concatenate([f[1] for f in flat])
    Y = torch.from_numpy(np.concatenate([f[2] for f in flat]))
    if len(Y) == 0:
        raise UsageError("the IDM has no transition with a move to learn from")
    net = PairNet()
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    old_threads = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    try:
        net.train()
        for step in range(cfg.steps):
            k = rng.integers(len(Y), size=cfg.batch_size)
            x = _jitter(pair_tensor(A[k], B[k]), gen, cfg.jitter_px, cfg.jitter_gain)
            loss = nn.functional.cross_entropy(net(x), Y[k])
            opt.zero_grad()
            loss.backward()
            opt.step()
            for g in opt.param_groups:  # cosine decay over the run
                g["lr"] = cfg.lr * 0.5 * (1 + np.cos(np.pi * (step + 1) / cfg.steps))
    finally:
        torch.set_num_threads(old_threads)
    return net.eval()
