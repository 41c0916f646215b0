"""The pixel IDM's network: which of the four moves relates two views of one camera."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ...schemas import Action

#: The moves the network tells apart, in the order of its logits.
CLASSES = (Action.FORWARD, Action.BACKWARD, Action.LEFT, Action.RIGHT)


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


def pair_tensor(images_a: np.ndarray, images_b: np.ndarray) -> torch.Tensor:
    """(N, 32, 32, 3) x 2 uint8 -> (N, 6, 32, 32) float in [-1, 1]."""
    x = np.concatenate([images_a, images_b], axis=-1)
    return torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(127.5).sub_(1.0)
