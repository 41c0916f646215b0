"""Depth of a place from the human rig's cameras, which stand one above the other: a vertical
stereo rig with a half-metre baseline. For every pixel of the reference camera (the lowest), a
plane sweep finds the distance along its ray at which the other cameras see the same colour."""

from __future__ import annotations

import functools

import cv2
import numpy as np

from ..view_model import CameraModel, project, rays

#: Frames are decoded at this size for depth: at 32 px a 0.5 m baseline gives under 1 px of
#: disparity beyond 10 m; at 64 px twice that.
VIEW_SIZE = 64
#: Distances (m) the plane sweep tries along each ray.
SWEEP_DEPTHS = np.geomspace(0.25, 25.0, 40)


@functools.lru_cache(maxsize=16)
def _sweep_maps(reference: CameraModel, other: CameraModel, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where each reference pixel's ray, at each sweep depth, falls in the other camera: the remap
    grids (D*S, S) x and y, and (D, S*S) True where the point is behind it. The rig's geometry is
    the same at every place, so this is computed once per pair of cameras."""
    C, R = reference.pose(0.0, 0.0, 0.0)
    dirs = rays(size, reference) @ R  # world directions
    Co, Ro = other.pose(0.0, 0.0, 0.0)
    K = other.intrinsics(size)
    xs, ys, behind = [], [], []
    for t in SWEEP_DEPTHS:
        uv, z = project(C + t * dirs, Co, Ro, K)
        xs.append(uv[:, 0].astype(np.float32).reshape(size, size))
        ys.append(uv[:, 1].astype(np.float32).reshape(size, size))
        behind.append(z <= 0)
    return np.concatenate(xs), np.concatenate(ys), np.stack(behind)


def stereo_depth(images: dict[str, np.ndarray], cams: dict[str, CameraModel], reference: str) -> np.ndarray:
    """(S*S,) float32 distance along the reference camera's optical axis for each of its pixels:
    the sweep depth where the other cameras' colours agree best (5x5 box-summed absolute error)."""
    ref = np.asarray(images[reference], np.float32)
    S = ref.shape[0]
    D = len(SWEEP_DEPTHS)
    flat = ref.reshape(-1, 3)
    cost = np.zeros((D, S * S), np.float32)
    for name, img in images.items():
        if name == reference:
            continue
        mx, my, behind = _sweep_maps(cams[reference], cams[name], S)
        smp = cv2.remap(  # every sweep depth at once: the grids are stacked one depth under the other
            np.asarray(img, np.float32),
            mx,
            my,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(-1e3, -1e3, -1e3),
        ).reshape(D, S * S, 3)
        diff = np.abs(smp - flat)
        err = diff[:, :, 0] + diff[:, :, 1] + diff[:, :, 2]  # as .sum(axis=2) adds them, four times faster
        err[behind | (smp[:, :, 0] < -100)] = 200.0  # behind the camera or outside its picture
        for k in range(D):
            cost[k] += cv2.boxFilter(err[k].reshape(S, S), -1, (5, 5)).ravel()
    return SWEEP_DEPTHS[np.argmin(cost, axis=0)].astype(np.float32)
