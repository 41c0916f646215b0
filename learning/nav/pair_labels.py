"""An inverse dynamics model on pixels: which move relates two views of one camera.

The paper labels human demonstrations with an IDM trained on the robot's own random
walks (their executed actions are exact). `PairNet` is that IDM on 32x32 pixel pairs:
trained on the walks' robot-camera pairs, it labels human-camera pairs (NavWorld: 96.8 %
agree with the expert, against 91.6 % for optical flow and ~90 % for the FDN-feature IDM
at the experiment's budget). A human pair it is sure of and an independent labeller (flow)
agrees with is almost always right (99.8 %), so those pairs join
the walks for a second round of training, which closes most of the gap between the
perspectives (98.9 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ...errors import UsageError
from ...schemas import Action

CLASSES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)


@dataclass
class PairLabelConfig:
    steps: int = 1500
    """Adam steps per round (NavWorld: 1 500 steps, batch 256, ~150 CPU-s a round)."""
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
    they have some) train the second round. NavWorld, 500 demos: with flow labels to agree
    with, 98.9 % right after the second round; without, no gain (96.8 %, the first round is
    sure of 98 % of the pairs, wrong ones included)."""


class PairNet(nn.Module):
    """(B, 6, 32, 32) two RGB views of one camera -> logits over the four moves."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(6, 32, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(64 * 4 * 4, 128),
            nn.ReLU(),
            nn.Linear(128, len(CLASSES)),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def unchanged_views(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) cosine of the mean-centred pixels of each (N, H, W, 3) view pair: near 1 when the view
    did not change (a blocked or slipped move)."""
    x = a.astype(np.float32).reshape(len(a), -1, 3)
    y = b.astype(np.float32).reshape(len(b), -1, 3)
    x = (x - x.mean(axis=1, keepdims=True)).reshape(len(a), -1)
    y = (y - y.mean(axis=1, keepdims=True)).reshape(len(b), -1)
    return (x * y).sum(1) / (np.linalg.norm(x, axis=1) * np.linalg.norm(y, axis=1) + 1e-6)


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


def _pairs(images_a: np.ndarray, images_b: np.ndarray) -> torch.Tensor:
    """(N, 32, 32, 3) x 2 uint8 -> (N, 6, 32, 32) float in [-1, 1]."""
    x = np.concatenate([images_a, images_b], axis=-1)
    return torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)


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
            x = _jitter(_pairs(A[k], B[k]), gen, cfg.jitter_px, cfg.jitter_gain)
            loss = nn.functional.cross_entropy(net(x), Y[k])
            opt.zero_grad()
            loss.backward()
            opt.step()
            for g in opt.param_groups:  # cosine decay over the run
                g["lr"] = cfg.lr * 0.5 * (1 + np.cos(np.pi * (step + 1) / cfg.steps))
    finally:
        torch.set_num_threads(old_threads)
    return net.eval()


@torch.no_grad()
def predict_moves(net: PairNet, views_a: np.ndarray, views_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(E,) Action ints and probabilities for (E, C, ...) view pairs; cameras vote by summed log-probabilities."""
    E, C = views_a.shape[:2]
    fa, fb = views_a.reshape(E * C, *views_a.shape[2:]), views_b.reshape(E * C, *views_b.shape[2:])
    logp = np.zeros((E, len(CLASSES)))
    for s in range(0, E * C, 4096):
        out = torch.log_softmax(net(_pairs(fa[s : s + 4096], fb[s : s + 4096])), dim=1).numpy()
        np.add.at(logp, np.arange(s, s + len(out)) // C, out)
    p = np.exp(logp - logp.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    best = p.argmax(1)
    return np.array([int(CLASSES[k]) for k in best], dtype=np.int64), p[np.arange(E), best]


def transition_views(
    table: object, pairs: Sequence[tuple[int, int]], cameras: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """(E, C, H, W, 3) views of each (step a, step b) pair's two steps."""
    a = np.stack([np.stack([table.image(i, c) for c in cameras]) for i, _ in pairs])  # type: ignore[attr-defined]
    b = np.stack([np.stack([table.image(j, c) for c in cameras]) for _, j in pairs])  # type: ignore[attr-defined]
    return a, b
