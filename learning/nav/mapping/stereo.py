"""Depth of a place from the human rig's cameras, which stand one above the other: a vertical
stereo rig with a half-metre baseline. For every pixel of the reference camera (the lowest), a
plane sweep finds the distance along its ray at which the other cameras see the same colour."""

from __future__ import annotations

import cv2
import numpy as np

from ..view_model import CameraModel, project, rays

#: Frames are decoded at this size for depth: at 32 px a 0.5 m baseline gives under 1 px of
#: disparity beyond 10 m; at 64 px twice that.
VIEW_SIZE = 64
#: Distances (m) the plane sweep tries along each ray.
SWEEP_DEPTHS = np.geomspace(0.25, 25.0, 40)


def stereo_depth(images: dict[str, np.ndarray], cams: dict[str, CameraModel], reference: str) -> np.ndarray:
    """(S*S,) float32 distance along the reference camera's optical axis for each of its pixels:
    the sweep depth where the other cameras' colours agree best (5x5 box-summed absolute error)."""
    ref = np.asarray(images[reference], np.float32)
    S = ref.shape[0]
    rc = cams[reference]
    C, R = rc.pose(0.0, 0.0, 0.0)
    dirs = rays(S, rc) @ R  # world directions
    flat = ref.reshape(-1, 3)
    cost = np.zeros((len(SWEEP_DEPTHS), S * S), np.float32)
    for name, img in images.items():
        if name == reference:
            continue
        Co, Ro = cams[name].pose(0.0, 0.0, 0.0)
        K = cams[name].intrinsics(S)
        other = np.asarray(img, np.float32)
        for k, t in enumerate(SWEEP_DEPTHS):
            uv, z = project(C + t * dirs, Co, Ro, K)
            smp = cv2.remap(
                other,
                uv[:, 0].astype(np.float32).reshape(S, S),
                uv[:, 1].astype(np.float32).reshape(S, S),
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=(-1e3, -1e3, -1e3),
            ).reshape(-1, 3)
            err = np.abs(smp - flat).sum(axis=1)
            err[(z <= 0) | (smp[:, 0] < -100)] = 200.0  # behind the camera or outside its picture
            cost[k] += cv2.boxFilter(err.reshape(S, S), -1, (5, 5)).ravel()
    return SWEEP_DEPTHS[np.argmin(cost, axis=0)].astype(np.float32)
