"""The inverse dynamics model (paper Section IV-B): two consecutive FDN state
features -> the robot action that made the transition.

The FDN stays frozen: the IDM learns on features of robot random walks and is
applied to features of human demonstrations, which only works because F is
perspective-invariant. Features are standardised with the training frames'
mean and std (saved with the model) since F's output has no fixed scale.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from ...progress import progress_bar
from ...schemas import Action
from .device import autocast
from .fdn import FDN, to_input

N_ACTIONS = len(Action)


def cosine_lr_at(base: float, fraction: float, final_fraction: float) -> float:
    """The learning rate `fraction` (0..1) of the way through training."""
    t = min(max(fraction, 0.0), 1.0)
    return base * (final_fraction + (1 - final_fraction) * 0.5 * (1 + math.cos(math.pi * t)))


@dataclass(frozen=True)
class IDMConfig:
    feature_dim: int = 256
    hidden: int = 256
    lr: float = 0.0035
    """The paper's rate, decayed along a cosine to `final_lr_fraction` of it by the last step."""
    final_lr_fraction: float = 0.05
    batch_size: int = 32

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "IDMConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


class IDM(nn.Module):
    """MLP on [f_t, f_t+1, f_t+1 - f_t] (standardised) -> 5 action logits."""

    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, cfg: IDMConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, h = cfg.feature_dim, cfg.hidden
        self.register_buffer("mean", torch.zeros(d))
        self.register_buffer("std", torch.ones(d))
        self.net = nn.Sequential(
            nn.Linear(3 * d, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU(), nn.Linear(h, N_ACTIONS)
        )  # fmt: skip

    def set_normalisation(self, features: torch.Tensor) -> None:
        self.mean.copy_(features.mean(0))
        self.std.copy_(features.std(0).clamp_min(1e-6))

    def forward(self, f_t: torch.Tensor, f_next: torch.Tensor) -> torch.Tensor:
        a = (f_t - self.mean) / self.std
        b = (f_next - self.mean) / self.std
        return self.net(torch.cat([a, b, b - a], dim=1))  # (B, 5)


@torch.no_grad()
def encode_frames(
    fdn: FDN,
    images: Any,
    keys: Sequence[Any],
    *,
    device: torch.device,
    precision: str = "fp32",
    batch: int = 128,
    progress: bool = True,
) -> torch.Tensor:
    """F(I) for each key, as (len(keys), d) float32 on the CPU; `images(keys)` -> uint8 (B, S, S, 3)."""
    fdn.eval()
    out = torch.empty(len(keys), fdn.cfg.feature_dim)
    bar = progress_bar(total=len(keys), desc="encoding frames", unit="img", disable=not progress, leave=False)
    for k in range(0, len(keys), batch):
        chunk = keys[k : k + batch]
        x = to_input(torch.from_numpy(np.ascontiguousarray(images(chunk))), device)
        with autocast(device, precision):
            out[k : k + len(chunk)] = fdn.state(x).float().cpu()
        bar.update(len(chunk))
    bar.close()
    return out
