"""View features for localisation: small mean-centred pixels, or an FDN's state features.

Measured on these machines (studies/RESULTS.md, "Navigation proxies"), 32x32 mean-centred
pixels find a robot view's pose among human views about as well as a small FDN
trained for minutes, at no training cost; both plug into the same map and filter
through `encode(images) -> (N, D)` unit vectors.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from ...errors import LegnavError


class PixelFeatures:
    """(size x size) RGB, each channel mean-centred per image, unit length."""

    def __init__(self, size: int = 32) -> None:
        self.size = int(size)

    @property
    def dim(self) -> int:
        return self.size * self.size * 3

    def spec(self) -> dict[str, Any]:
        return {"kind": "pixels", "size": self.size}

    def encode(self, images: np.ndarray) -> np.ndarray:
        """(N, H, W, 3) uint8 -> (N, D) float32 unit vectors."""
        imgs = np.asarray(images)
        if imgs.ndim == 3:
            imgs = imgs[None]
        if imgs.shape[1] != self.size or imgs.shape[2] != self.size:
            interp = cv2.INTER_AREA if imgs.shape[1] > self.size else cv2.INTER_LINEAR
            imgs = np.stack([cv2.resize(im, (self.size, self.size), interpolation=interp) for im in imgs])
        px = imgs.astype(np.float32).reshape(len(imgs), -1, 3)
        px -= px.mean(axis=1, keepdims=True)
        x = px.reshape(len(imgs), -1)
        x /= np.linalg.norm(x, axis=1, keepdims=True) + 1e-6
        return x


def features_from_spec(spec: dict[str, Any]) -> PixelFeatures:
    """The feature extractor a map was built with."""
    if spec.get("kind", "pixels") == "pixels":
        return PixelFeatures(int(spec.get("size", 32)))
    raise LegnavError(f"the map's features are of unknown kind {spec.get('kind')!r} (this legnav knows pixels)")
