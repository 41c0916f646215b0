"""What a camera would see at a pose next to a place: depth from the human rig, views re-projected.

The human rig carries its cameras one above the other (waist, chest, head): a vertical stereo
rig with a half-metre baseline. So each place's depth is known from its own views: for every
pixel of the reference camera (the lowest), a plane sweep finds the distance along its ray at
which the other cameras see the same colour. With depth, a place's picture is a cloud of
coloured points in the map frame, and any camera at any nearby pose can be rendered from it
(a z-buffered splat): the robot's camera (lower, pitched differently) at the place itself, or
at a pose no person stood on, from the clouds of the places nearby.

Where a map has depth this takes the place of image warps (a turn's homography, a step's zoom):
it finds the robot's start more often, an unvisited one twice as often (docs/NAVIGATION.md).

Camera models (height, pitch, field of view) come from the logs' rig (the human cameras) and
from the robot's own mount; poses come from the map's lattice (odometry cell size and turn).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from .odometry import Odometry

#: A rendered view must cover this share of the picture to be compared at all.
MIN_COVERAGE = 0.3
#: Places whose point clouds a ViewModel keeps (each S*S*3 float64: 98 kB at 64 px).
POINTS_CACHED = 256


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera mounted above the pose, looking along its heading, pitched down."""

    height_m: float
    pitch_deg: float
    fov_deg: float = 75.0

    def intrinsics(self, size: int) -> np.ndarray:
        f = (size / 2) / math.tan(math.radians(self.fov_deg) / 2)
        c = (size - 1) / 2
        return np.array([[f, 0, c], [0, f, c], [0, 0, 1.0]])

    def pose(self, x_m: float, y_m: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Centre (3,) and world-to-camera rotation (3, 3) (x right, y down, z forward)."""
        p = math.radians(self.pitch_deg)
        f0, f1, f2 = math.cos(yaw) * math.cos(p), math.sin(yaw) * math.cos(p), -math.sin(p)
        n = math.sqrt(f1 * f1 + f0 * f0)  # as np.linalg.norm sums it: the same bits
        r0, r1 = f1 / n, -f0 / n  # right = forward x up, written out (np.cross costs ~30 us)
        down = (-f2 * r1, f2 * r0, f0 * r1 - f1 * r0)  # forward x right
        return np.array([x_m, y_m, self.height_m]), np.array([[r0, r1, 0.0], down, [f0, f1, f2]])


def rays(size: int, cam: CameraModel) -> np.ndarray:
    """(size*size, 3) camera-frame rays with z = 1, row-major pixels."""
    u, v = np.meshgrid(np.arange(size), np.arange(size))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(size * size)])
    return (np.linalg.inv(cam.intrinsics(size)) @ pix).T


def project(X: np.ndarray, C: np.ndarray, R: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) into a camera at centre C, rotation R, intrinsics K: pixel
    coordinates (N, 2) and depth along the optical axis (N,)."""
    u, v, z = _project(X, C, R, K)
    return np.stack([u, v], axis=1), z


def _project(X: np.ndarray, C: np.ndarray, R: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # X - C and the division a column at a time: numpy broadcasts over an axis of length 3
    # several times slower than it runs the 1-D operations, and every bit is the same.
    A = np.empty(X.shape, np.result_type(X, C))
    for j in range(3):
        np.subtract(X[:, j], C[j], out=A[:, j])
    Xc = A @ R.T
    p = Xc @ K.T
    w = np.maximum(p[:, 2], 1e-6)
    return p[:, 0] / w, p[:, 1] / w, Xc[:, 2]


class ViewModel:
    """Coloured point clouds of a map's places, rendered into any camera at any lattice pose."""

    def __init__(
        self, coords: np.ndarray, depth: np.ndarray, colour: np.ndarray, reference: CameraModel, odometry: Odometry
    ) -> None:
        """`depth` (P, S*S) and `colour` (P, S*S, 3): the reference camera's picture of each place."""
        self.coords, self.depth, self.colour = coords, depth, colour
        self.size = int(round(math.sqrt(depth.shape[1])))
        self.reference, self.odo = reference, odometry
        self._rays = rays(self.size, reference)
        self._points: OrderedDict[tuple[int, ...], np.ndarray] = OrderedDict()

    def points(self, place: int) -> np.ndarray:
        """(S*S, 3) the place's reference pixels in the map frame (metres). The last
        `POINTS_CACHED` asked for are kept (the places near a pose are asked for again for the
        poses beside it), keyed by the place's pose too: a map being verified moves its places."""
        key = (place, *(int(c) for c in self.coords[place]))
        cached = self._points.get(key)
        if cached is not None:
            self._points.move_to_end(key)
            return cached
        C, R = self.reference.pose(*self.odo.metric(self.coords[place]))
        d = self.depth[place].astype(np.float32)
        ray = np.empty(self._rays.shape)
        for j in range(3):  # d[:, None] * rays, a column at a time (the same bits, faster)
            np.multiply(d, self._rays[:, j], out=ray[:, j])
        X = ray @ R
        for j in range(3):
            X[:, j] += C[j]
        self._points[key] = X
        if len(self._points) > POINTS_CACHED:
            self._points.popitem(last=False)
        return X

    def cloud(self, places: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """The places' points (N, 3) in the map frame and their colours (N, 3) float32: what
        `render` draws, made once for all the cameras rendered from the same places."""
        X = np.concatenate([self.points(p) for p in places])
        return X, np.concatenate([self.colour[p] for p in places]).astype(np.float32)

    def render(
        self, pose: np.ndarray, cloud: tuple[np.ndarray, np.ndarray], camera: CameraModel, out_size: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(out_size, out_size, 3) float32 picture of `camera` at `pose` from a `cloud`, nearest
        point first, and its (out_size, out_size) bool mask of covered pixels."""
        S = self.size
        X, col = cloud
        C, R = camera.pose(*self.odo.metric(pose))
        fu, fv, z = _project(X, C, R, camera.intrinsics(S))
        u, v = np.round(fu).astype(np.int64), np.round(fv).astype(np.int64)
        sel = np.flatnonzero((z > 0.05) & (u >= 0) & (u < S) & (v >= 0) & (v < S))
        sel = sel[np.argsort(-z[sel])]  # far first: the nearest point is written last
        pix = v[sel] * S + u[sel]
        img = np.zeros((S, S, 3), np.float32)
        hit = np.zeros((S, S), np.uint8)
        rgb = np.dtype((np.void, 12))  # a pixel's three float32 moved as one item: 2.5x faster
        img.reshape(-1).view(rgb)[pix] = np.ascontiguousarray(col, np.float32).view(rgb).ravel()[sel]
        hit.reshape(-1)[pix] = 1
        grown = cv2.dilate(hit, np.ones((3, 3), np.uint8)) > 0  # close one-pixel cracks
        hole = grown & (hit == 0)
        img[hole] = cv2.dilate(img, np.ones((3, 3), np.uint8))[hole]
        if out_size != S:
            small = cv2.resize(img, (out_size, out_size), interpolation=cv2.INTER_AREA)
            cover = cv2.resize(grown.astype(np.float32), (out_size, out_size), interpolation=cv2.INTER_AREA) > 0.99
            return np.asarray(small, np.float32), np.asarray(cover, bool)
        return img, grown

    def feature(
        self, pose: np.ndarray, cloud: tuple[np.ndarray, np.ndarray], camera: CameraModel, size: int
    ) -> np.ndarray | None:
        """The rendered view as a pixel feature (features.PixelFeatures: channels mean-centred,
        unit length) over its covered pixels, zero elsewhere; None if it covers too little."""
        img, mask = self.render(pose, cloud, camera, size)
        if mask.mean() < MIN_COVERAGE:
            return None
        px = img.reshape(-1, 3)
        m = mask.ravel()
        px = px - px[m].mean(axis=0)
        px[~m] = 0.0
        f = px.ravel()
        return (f / (np.linalg.norm(f) + 1e-6)).astype(np.float32)
