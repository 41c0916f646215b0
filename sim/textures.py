"""Procedural textures: seeded numpy images, so a world needs no asset files.

A `TextureSpec` is a small, hashable recipe; `texture_image` turns it into the
same RGB image on every machine (numpy's PCG64 and cv2's resize are both
deterministic), which keeps every rendered view a pure function of the world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

RGB = tuple[int, int, int]


@dataclass(frozen=True)
class TextureSpec:
    """One texture recipe: a pattern `kind`, its colours, a seed and a size in pixels."""

    kind: str
    colors: tuple[RGB, ...]
    seed: int = 0
    size: int = 128
    count: int = 4
    """Pattern repeats per image (checks, stripes, planks, bricks, shapes, books)."""

    def to_json(self) -> dict[str, object]:
        return {
            "kind": self.kind,
            "colors": [list(c) for c in self.colors],
            "seed": self.seed,
            "size": self.size,
            "count": self.count,
        }


def _rgb(colors: tuple[RGB, ...], i: int) -> np.ndarray:
    return np.array(colors[i % len(colors)], dtype=np.float32)


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in [-1, 1]: a cells x cells random grid, cubic-upsampled."""
    grid = rng.uniform(-1.0, 1.0, (cells, cells)).astype(np.float32)
    return cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)


def _solid(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n = spec.size
    base = np.broadcast_to(_rgb(spec.colors, 0), (n, n, 3)).copy()
    return base * (1.0 + 0.06 * _smooth_noise(rng, n, 6))[..., None]


def _checker(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n, k = spec.size, max(1, spec.count)
    yy, xx = np.indices((n, n))
    parity = ((yy * k // n) + (xx * k // n)) % 2
    img = np.where(parity[..., None] == 0, _rgb(spec.colors, 0), _rgb(spec.colors, 1))
    return img * (1.0 + 0.04 * _smooth_noise(rng, n, 8))[..., None]


def _stripes(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n, k = spec.size, max(1, spec.count)
    band = (np.arange(n) * k * 2 // n) % len(spec.colors)
    img = np.stack([_rgb(spec.colors, int(b)) for b in band])[None, :, :].repeat(n, axis=0)
    return img * (1.0 + 0.05 * _smooth_noise(rng, n, 6))[..., None]


def _wood(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Planks along u with grain: per-plank tone, sinusoidal rings warped by noise."""
    n, k = spec.size, max(1, spec.count)
    yy, xx = np.indices((n, n)).astype(np.float32)
    plank = (yy * k // n).astype(int)
    tone = rng.uniform(0.85, 1.1, k)[plank]
    warp = _smooth_noise(rng, n, 5) * 6.0
    grain = 0.5 + 0.5 * np.sin((yy + warp) * (2 * np.pi * k * 3 / n) + xx * 0.02)
    c0, c1 = _rgb(spec.colors, 0), _rgb(spec.colors, 1)
    img = c0 * (1 - grain[..., None] * 0.35) + c1 * (grain[..., None] * 0.35)
    seams = (yy % (n / k)) < 1.0
    img = img * tone[..., None]
    img[seams] *= 0.6
    return img


def _carpet(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n = spec.size
    low = _smooth_noise(rng, n, 4)
    speckle = rng.uniform(-1, 1, (n, n)).astype(np.float32)
    c0, c1 = _rgb(spec.colors, 0), _rgb(spec.colors, 1)
    mix = np.clip(0.5 + 0.35 * low, 0, 1)[..., None]
    return (c0 * (1 - mix) + c1 * mix) * (1.0 + 0.12 * speckle)[..., None]


def _brick(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n, rows = spec.size, max(2, spec.count * 2)
    h = n / rows
    w = 2 * h
    yy, xx = np.indices((n, n)).astype(np.float32)
    row = (yy // h).astype(int)
    shifted = xx + (row % 2) * (w / 2)
    col = (shifted // w).astype(int)
    tone = rng.uniform(0.8, 1.15, (rows + 1, int(n / w) + 2))[row, col % (int(n / w) + 2)]
    img = _rgb(spec.colors, 0) * tone[..., None]
    mortar = ((yy % h) < 1.5) | ((shifted % w) < 1.5)
    img[mortar] = _rgb(spec.colors, 1)
    return img


def _tiles(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    n, k = spec.size, max(1, spec.count)
    yy, xx = np.indices((n, n))
    cell = n / k
    tone = rng.uniform(0.92, 1.06, (k, k))[(yy // cell).astype(int), (xx // cell).astype(int)]
    img = _rgb(spec.colors, 0) * tone[..., None]
    grout = ((yy % cell) < 2) | ((xx % cell) < 2)
    img[grout] = _rgb(spec.colors, 1)
    return img


def _dots(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Wallpaper: a regular grid of dots on a background."""
    n, k = spec.size, max(1, spec.count)
    yy, xx = np.indices((n, n)).astype(np.float32)
    cell = n / k
    cy = (yy % cell) - cell / 2
    cx = ((xx + (yy // cell % 2) * cell / 2) % cell) - cell / 2
    dot = (cx * cx + cy * cy) < (cell * 0.22) ** 2
    img = np.where(dot[..., None], _rgb(spec.colors, 1), _rgb(spec.colors, 0))
    return img * (1.0 + 0.03 * _smooth_noise(rng, n, 6))[..., None]


def _poster(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Salient shapes (discs and bars) on a background: landmarks for goal images."""
    n = spec.size
    img = np.broadcast_to(_rgb(spec.colors, 0), (n, n, 3)).copy()
    for i in range(max(1, spec.count)):
        color = tuple(float(c) for c in _rgb(spec.colors, 1 + i))
        cx, cy = (int(v) for v in rng.integers(n // 6, n - n // 6, 2))
        r = int(rng.integers(n // 10, n // 4))
        if rng.random() < 0.5:
            cv2.circle(img, (cx, cy), r, color, thickness=-1)
        else:
            cv2.rectangle(img, (cx - r, cy - r // 2), (cx + r, cy + r // 2), color, thickness=-1)
    cv2.rectangle(img, (0, 0), (n - 1, n - 1), (20.0, 20.0, 20.0), thickness=max(1, n // 32))
    return img


def _books(spec: TextureSpec, rng: np.random.Generator) -> np.ndarray:
    """Shelf front: `count` shelves of book spines in random colours and widths."""
    n, shelves = spec.size, max(1, spec.count)
    img = np.broadcast_to(_rgb(spec.colors, 0), (n, n, 3)).copy()
    h = n // shelves
    for s in range(shelves):
        x = 2
        top = s * h + 3
        while x < n - 3:
            w = int(rng.integers(3, 9))
            color = _rgb(spec.colors, 1 + int(rng.integers(0, max(1, len(spec.colors) - 1))))
            tall = int(rng.integers(h * 6 // 10, h - 3))
            img[top + (h - 3 - tall) : s * h + h - 2, x : min(n - 3, x + w - 1)] = color * rng.uniform(0.7, 1.2)
            x += w
        img[s * h : s * h + 2, :] = _rgb(spec.colors, 0) * 0.6
    return img


_KINDS: dict[str, Callable[[TextureSpec, np.random.Generator], np.ndarray]] = {
    "solid": _solid,
    "checker": _checker,
    "stripes": _stripes,
    "wood": _wood,
    "carpet": _carpet,
    "brick": _brick,
    "tiles": _tiles,
    "dots": _dots,
    "poster": _poster,
    "books": _books,
}
KINDS = tuple(_KINDS)


def texture_image(spec: TextureSpec) -> np.ndarray:
    """The (size, size, 3) uint8 RGB image of a recipe; equal specs give equal bytes."""
    if spec.kind not in _KINDS:
        raise ValueError(f"unknown texture kind {spec.kind!r} (expected one of {', '.join(KINDS)})")
    rng = np.random.default_rng(spec.seed)
    img = _KINDS[spec.kind](spec, rng)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
