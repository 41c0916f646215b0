"""The feature disentanglement network (paper Section IV-A, Fig. 3).

F (state encoder) and P (perspective encoder) are CycleGAN ResNet encoders
(c7s1-ngf, d2ngf, d4ngf, n residual blocks) whose last map is flattened to a
d-dimensional vector; R (decoder) maps [f, g] back through a linear layer and
the CycleGAN decoder (n residual blocks, u2ngf, ungf, c7s1-3, tanh). Swish
(SiLU) everywhere the paper says "when necessary" (after every normalisation),
instance norm as CycleGAN. Deviation (docs/ARCHITECTURE.md, "Learning", presets): the `cpu` preset
average-pools the encoder map to 4x4 before the linear layer; `paper` flattens
the whole 32x32 map as written.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ...errors import LegnavError

LOSSES = ("cycle", "triplet", "cycle+triplet")


@dataclass(frozen=True)
class FDNConfig:
    """Model and optimiser settings of one FDN; saved in its checkpoint."""

    image_size: int = 64
    ngf: int = 32
    """Channels of the first conv (CycleGAN's ngf); 2x and 4x after each downsampling."""
    n_blocks: int = 3
    """Residual blocks in each encoder and in the decoder."""
    feature_dim: int = 256
    """d, the size of f and of g (paper: 256)."""
    pool: int | None = 4
    """Average-pool the encoder map to pool x pool before the FC; None flattens it whole."""
    loss: str = "cycle"
    """cycle (the paper's), triplet (TCN baseline) or cycle+triplet."""
    triplet_margin: float = 0.2
    triplet_weight: float = 1.0
    lr: float = 0.0035
    batch_size: int = 32

    def __post_init__(self) -> None:
        if self.loss not in LOSSES:
            raise LegnavError(f"--loss must be one of {', '.join(LOSSES)}; got {self.loss!r}")
        if self.image_size % 4 or self.image_size < 8:
            raise LegnavError(f"image size must be a multiple of 4 and >= 8, got {self.image_size}")
        if self.pool is not None and (self.pool < 1 or self.pool > self.image_size // 4):
            raise LegnavError(f"pool must be in 1..{self.image_size // 4}, got {self.pool}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FDNConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in names})


#: The presets of docs/ARCHITECTURE.md, "Learning". `tiny` is for tests and smoke runs only.
PRESETS: dict[str, FDNConfig] = {
    "cpu": FDNConfig(image_size=64, ngf=32, n_blocks=3, feature_dim=256, pool=4),
    "paper": FDNConfig(image_size=128, ngf=64, n_blocks=6, feature_dim=256, pool=None),
    "tiny": FDNConfig(image_size=32, ngf=8, n_blocks=1, feature_dim=32, pool=2),
}


def preset(name: str, **overrides: Any) -> FDNConfig:
    if name not in PRESETS:
        raise LegnavError(f"--preset must be one of {', '.join(PRESETS)}; got {name!r}")
    return dataclasses.replace(PRESETS[name], **{k: v for k, v in overrides.items() if v is not None})


def _norm_act(channels: int) -> list[nn.Module]:
    return [nn.InstanceNorm2d(channels), nn.SiLU()]


class ResBlock(nn.Module):
    """CycleGAN residual block: reflect-pad, 3x3 conv, norm, Swish, 3x3 conv, norm."""

    def __init__(self, ch: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.ReflectionPad2d(1), nn.Conv2d(ch, ch, 3), *_norm_act(ch),
            nn.ReflectionPad2d(1), nn.Conv2d(ch, ch, 3), nn.InstanceNorm2d(ch),
        )  # fmt: skip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


class Encoder(nn.Module):
    """Image (B, 3, S, S) in [-1, 1] -> (B, d). Used for both F and P."""

    def __init__(self, cfg: FDNConfig) -> None:
        super().__init__()
        c = cfg.ngf
        side = cfg.image_size // 4
        layers: list[nn.Module] = [nn.ReflectionPad2d(3), nn.Conv2d(3, c, 7), *_norm_act(c)]
        layers += [nn.Conv2d(c, 2 * c, 3, stride=2, padding=1), *_norm_act(2 * c)]
        layers += [nn.Conv2d(2 * c, 4 * c, 3, stride=2, padding=1), *_norm_act(4 * c)]
        layers += [ResBlock(4 * c) for _ in range(cfg.n_blocks)]
        if cfg.pool is not None and cfg.pool < side:
            layers.append(nn.AdaptiveAvgPool2d(cfg.pool))
            side = cfg.pool
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Linear(4 * c * side * side, cfg.feature_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(x).flatten(1))  # (B, d)


class Decoder(nn.Module):
    """R: (f, g) -> image (B, 3, S, S) in [-1, 1]."""

    def __init__(self, cfg: FDNConfig) -> None:
        super().__init__()
        c = cfg.ngf
        side = cfg.image_size // 4
        self.start = cfg.pool if cfg.pool is not None and cfg.pool < side else side
        self.channels = 4 * c
        self.fc = nn.Linear(2 * cfg.feature_dim, 4 * c * self.start * self.start)
        layers: list[nn.Module] = [*_norm_act(4 * c)]
        if self.start < side:
            layers += [
                nn.Upsample(size=(side, side), mode="nearest"),
                nn.Conv2d(4 * c, 4 * c, 3, padding=1),
                *_norm_act(4 * c),
            ]
        layers += [ResBlock(4 * c) for _ in range(cfg.n_blocks)]
        layers += [nn.ConvTranspose2d(4 * c, 2 * c, 3, stride=2, padding=1, output_padding=1), *_norm_act(2 * c)]
        layers += [nn.ConvTranspose2d(2 * c, c, 3, stride=2, padding=1, output_padding=1), *_norm_act(c)]
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(c, 3, 7), nn.Tanh()]
        self.conv = nn.Sequential(*layers)

    def forward(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        x = self.fc(torch.cat([f, g], dim=1)).view(-1, self.channels, self.start, self.start)
        return self.conv(x)


class FDN(nn.Module):
    """F, P and R. `state(x)` is the perspective-invariant feature everything downstream uses."""

    def __init__(self, cfg: FDNConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.F = Encoder(cfg)
        self.P = Encoder(cfg)
        self.R = Decoder(cfg)

    def state(self, x: torch.Tensor) -> torch.Tensor:
        return self.F(x)

    def perspective(self, x: torch.Tensor) -> torch.Tensor:
        return self.P(x)

    def decode(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        return self.R(f, g)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.F(x)


def to_input(images: torch.Tensor, device: torch.device | str) -> torch.Tensor:
    """uint8 (..., S, S, 3) -> float (..., 3, S, S) in [-1, 1] on `device`."""
    x = images.to(device, non_blocking=True)
    x = x.movedim(-1, -3).float()
    return x.div_(127.5).sub_(1.0)


def to_uint8(x: torch.Tensor) -> torch.Tensor:
    """float (..., 3, S, S) in [-1, 1] -> uint8 (..., S, S, 3) on the CPU (for viewing)."""
    return ((x.detach().clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8).movedim(-3, -1).cpu()


# -- loading (beside the model, so that inference imports no training code) ---------------------


def load_fdn(path: str | Path, device: torch.device | str = "cpu") -> tuple[FDN, dict[str, Any]]:
    """A trained FDN (`legnav train fdn`) in eval mode and its checkpoint payload; a bad file
    raises CheckpointError."""
    from .checkpoint import load_checkpoint

    payload = load_checkpoint(path, "fdn")
    fdn = FDN(FDNConfig.from_dict(payload["config"]))
    fdn.load_state_dict(payload["model"])
    return fdn.to(device).eval(), payload


def load_frozen_fdn(path: str | Path, device: torch.device | str = "cpu") -> FDN:
    """The FDN of a checkpoint in eval mode with frozen weights: what planners and the UPN's
    training encode with."""
    fdn, _ = load_fdn(path, device)
    for p in fdn.parameters():
        p.requires_grad_(False)
    return fdn.eval()
