"""Where a view was taken relative to a keyframe with depth: direct photometric alignment.

A place of a map with depth (view_model.py) is a keyframe: its reference camera's picture and,
per pixel, the distance along the ray, from the human rig's stereo. Any other view of the same
scene (the goal photo from a person's camera, the robot's own view) can then be placed relative
to it to a centimetre, far finer than the lattice's cells: lift the keyframe's pixels to 3-D,
project them into the other camera at a candidate pose, and move the pose until the colours
they land on agree with their own (direct alignment, as DSO and LSD-SLAM do).

* **What is solved**: the query body's pose (dx, dy, dyaw) in the keyframe body's frame, the query
  camera's extra pitch and roll (a person's rig sways), and an affine brightness (another device,
  another time of day), by Levenberg-Marquardt on Huber-weighted residuals, coarse to fine over an
  image pyramid (16, 32, 64 px).
* **Several starts**: alignment converges only from within a few degrees, so the coarsest level
  tries a few heading starts and the lowest cost goes on; a whole lattice turn is the caller's
  (register against the keyframe as each turn would put it).
* **A score that can say no**: the result keeps its robust residual and the share of the
  keyframe's points that land in the view; a caller compares them across keyframes and
  hypotheses, since a texture alias can fit nearly as well as the truth.

One CPU core places a 64 px view in tens of milliseconds; nothing here is learnt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .view_model import CameraModel, rays


@dataclass(frozen=True)
class RegistrationConfig:
    """Pyramid, solver and robust-kernel settings (chosen on a validation seed)."""

    levels: tuple[int, ...] = (16, 32, 64)
    """Query image sizes, coarse to fine (px)."""
    iterations: int = 10
    """Levenberg-Marquardt iterations per level."""
    huber: float = 0.06
    """Huber threshold of a residual, in grey levels / 255."""
    yaw_starts_deg: tuple[float, ...] = (0.0, -6.0, 6.0, -12.0, 12.0)
    """Heading starts tried at the coarsest level (deg, added to the initial guess)."""
    max_depth_m: float = 12.0
    """Keyframe points further than this are left out (stereo depth is unsure there)."""
    min_points: int = 60
    """Fewer keyframe points in view than this: no registration."""
    blur_sigma_px: float = 0.8
    """Gaussian blur of the query at each level, so its colours vary smoothly with the pose."""
    normalise_frac: float = 0.0
    """Local contrast normalisation before alignment, its window as a share of the image size (0: off):
    subtracting the local mean and dividing by the local spread keeps the texture and drops the slow
    shading that another time of day or another device's exposure puts over it."""


@dataclass(frozen=True)
class Registration:
    """A view's pose relative to a keyframe, and how well it fits."""

    dx_m: float
    dy_m: float
    dyaw_rad: float
    """The query body's pose in the keyframe body's frame (x ahead, y to the left, yaw counter-clockwise)."""
    pitch_rad: float
    roll_rad: float
    """The query camera's pitch and roll beyond its mount's."""
    cost: float
    """Robust mean residual at the finest level (grey levels / 255); lower fits better."""
    coverage: float
    """Share of the keyframe's usable points that land inside the view."""

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.dx_m, self.dy_m, self.dyaw_rad)


def compose(base: tuple[float, float, float], rel: tuple[float, float, float]) -> tuple[float, float, float]:
    """The pose `rel` (in `base`'s frame) in `base`'s parent frame."""
    x, y, t = base
    c, s = math.cos(t), math.sin(t)
    return (x + c * rel[0] - s * rel[1], y + s * rel[0] + c * rel[1], math.remainder(t + rel[2], 2 * math.pi))


def relative(base: tuple[float, float, float], pose: tuple[float, float, float]) -> tuple[float, float, float]:
    """`pose` in `base`'s frame (the inverse of `compose`)."""
    dx, dy = pose[0] - base[0], pose[1] - base[1]
    c, s = math.cos(base[2]), math.sin(base[2])
    return (c * dx + s * dy, -s * dx + c * dy, math.remainder(pose[2] - base[2], 2 * math.pi))


def _normalise(g: np.ndarray, frac: float) -> np.ndarray:
    if frac <= 0:
        return g
    sigma = max(frac * g.shape[0], 0.5)
    mean = cv2.GaussianBlur(g, (0, 0), sigma)
    d = g - mean
    spread = np.sqrt(cv2.GaussianBlur(d * d, (0, 0), sigma))
    return (d / (spread + 0.02) * 0.1).astype(np.float32)


def _grey(img: np.ndarray) -> np.ndarray:
    x = np.asarray(img, np.float32)
    if x.ndim == 3:
        x = x @ np.array([0.299, 0.587, 0.114], np.float32)
    return x / 255.0 if x.max() > 1.5 else x


class Keyframe:
    """A picture with depth, lifted once into 3-D points in its body's frame at every pyramid level."""

    def __init__(
        self, colour: np.ndarray, depth: np.ndarray, camera: CameraModel, cfg: RegistrationConfig | None = None
    ) -> None:
        """`colour` (S, S, 3) or (S*S, 3) and `depth` (S*S,) distance along the optical axis (0: none)."""
        self.cfg = cfg or RegistrationConfig()
        flat = np.asarray(depth, np.float32).reshape(-1)
        S = int(round(math.sqrt(flat.size)))
        grey = _grey(np.asarray(colour).reshape(S, S, -1))
        d: np.ndarray = flat.reshape(S, S)
        self.camera, self.size = camera, S
        self.levels: list[tuple[np.ndarray, np.ndarray]] = []
        """Per level: (N, 3) points in the keyframe body's frame and their (N,) smoothed grey values."""
        for L in self.cfg.levels:
            gl: np.ndarray
            dl: np.ndarray
            if L == S:
                gl, dl = grey, d
            else:
                gl = cv2.resize(grey, (L, L), interpolation=cv2.INTER_AREA)
                valid = (d > 0).astype(np.float32)
                wsum = cv2.resize(valid, (L, L), interpolation=cv2.INTER_AREA)
                dl = cv2.resize(d * valid, (L, L), interpolation=cv2.INTER_AREA) / np.maximum(wsum, 1e-6)
                dl[wsum < 0.5] = 0
            g = cv2.GaussianBlur(gl.astype(np.float32), (0, 0), self.cfg.blur_sigma_px)
            g = _normalise(g, self.cfg.normalise_frac)
            dl = dl.reshape(-1)
            ok = (dl > 0.05) & (dl < self.cfg.max_depth_m)
            # points where the picture varies carry the pose; a flat wall only adds noise
            gx, gy = cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1)
            mag = np.hypot(gx, gy).reshape(-1)
            keep = ok & (mag >= np.quantile(mag[ok], 0.25)) if ok.any() else ok
            C, R = camera.pose(0.0, 0.0, 0.0)
            pts = (dl[:, None] * rays(L, camera)) @ R + C
            self.levels.append((pts[keep], g.reshape(-1)[keep]))
        self.usable = len(self.levels[-1][0])


def _rotation(camera: CameraModel, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera centre and world-to-camera rotation at body pose (x, y, yaw) with extra pitch and roll."""
    x, y, yaw, pitch, roll = (float(v) for v in pose)
    C, R = camera.pose(x, y, yaw)
    cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    Rp = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])  # about the camera's x (right): pitch down
    Rr = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])  # about its z (forward)
    return C, Rr @ Rp @ R


class _Query:
    """One view at every pyramid level, blurred, with its intrinsics."""

    def __init__(self, image: np.ndarray, camera: CameraModel, cfg: RegistrationConfig) -> None:
        grey = _grey(image)
        self.camera = camera
        self.levels = []
        for L in cfg.levels:
            g = cv2.resize(grey, (L, L), interpolation=cv2.INTER_AREA) if grey.shape[0] != L else grey
            g = cv2.GaussianBlur(g, (0, 0), cfg.blur_sigma_px)
            g = _normalise(g.astype(np.float32), cfg.normalise_frac)
            self.levels.append((g.astype(np.float32), camera.intrinsics(L), L))


def _sample(level: tuple[np.ndarray, np.ndarray, int], X: np.ndarray, camera: CameraModel, pose: np.ndarray):
    img, K, L = level
    C, R = _rotation(camera, pose)
    Xc = (X - C) @ R.T
    z = Xc[:, 2]
    w = np.maximum(z, 1e-3)
    u = K[0, 0] * Xc[:, 0] / w + K[0, 2]
    v = K[1, 1] * Xc[:, 1] / w + K[1, 2]
    inside = (z > 0.05) & (u >= 0) & (u <= L - 1) & (v >= 0) & (v <= L - 1)
    val = cv2.remap(
        img,
        u.astype(np.float32).reshape(1, -1),
        v.astype(np.float32).reshape(1, -1),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(-1)
    return val, inside


def _huber_weights(r: np.ndarray, k: float) -> np.ndarray:
    a = np.abs(r)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def _fit_brightness(q: np.ndarray, ref: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """a, b minimising sum w (a q + b - ref)^2 (another device, another light)."""
    sw = w.sum()
    if sw <= 0:
        return 1.0, 0.0
    mq, mr = (w * q).sum() / sw, (w * ref).sum() / sw
    var = (w * (q - mq) ** 2).sum() / sw
    a = float((w * (q - mq) * (ref - mr)).sum() / sw / var) if var > 1e-8 else 1.0
    a = min(max(a, 0.3), 3.0)
    return a, float(mr - a * mq)


def _cost(r: np.ndarray, k: float) -> float:
    a = np.abs(r)
    return float(np.mean(np.where(a <= k, 0.5 * a * a, k * (a - 0.5 * k))))


_STEPS = np.array([0.004, 0.004, 0.004, 0.004, 0.004])  # finite-difference steps: m, m, rad, rad, rad


def _solve_level(
    kf: Keyframe, k: int, level, camera: CameraModel, pose: np.ndarray, cfg: RegistrationConfig, iterations: int
) -> tuple[np.ndarray, float, float]:
    """LM at pyramid level `k` from `pose`; returns (pose, cost, coverage)."""
    X, ref = kf.levels[k]
    lam = 1e-2
    prior = np.array([0.0, 0.0, 0.0, 50.0, 50.0])  # pitch and roll stay near the mount's (a sway is a few deg)

    def evaluate(p: np.ndarray, mask: np.ndarray | None = None):
        val, inside = _sample(level, X, camera, p)
        m = inside if mask is None else mask
        if m.sum() < cfg.min_points:
            return None
        w0 = np.ones(int(m.sum()))
        a, b = _fit_brightness(val[m], ref[m], w0)
        r = a * val[m] + b - ref[m]
        w = _huber_weights(r, cfg.huber)
        a, b = _fit_brightness(val[m], ref[m], w)
        r = a * val[m] + b - ref[m]
        return r, m, (a, b), val

    cur = evaluate(pose)
    if cur is None:
        return pose, math.inf, 0.0
    r, mask, ab, _ = cur
    cost = _cost(r, cfg.huber) + 0.5 * float(prior @ pose**2) * 1e-3
    for _ in range(iterations):
        w = _huber_weights(r, cfg.huber)
        J = np.empty((len(r), 5))
        for j in range(5):
            dp = pose.copy()
            dp[j] += _STEPS[j]
            val, _ = _sample(level, X, camera, dp)
            J[:, j] = (ab[0] * val[mask] + ab[1] - ref[mask] - r) / _STEPS[j]
        H = J.T @ (J * w[:, None]) / len(r) + np.diag(prior) * 1e-3
        g = J.T @ (w * r) / len(r) + prior * pose * 1e-3
        improved = False
        for _ in range(4):
            try:
                delta = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
            except np.linalg.LinAlgError:
                break
            cand = pose + delta
            nxt = evaluate(cand)
            if nxt is not None:
                c2 = _cost(nxt[0], cfg.huber) + 0.5 * float(prior @ cand**2) * 1e-3
                if c2 < cost:
                    pose, cost, (r, mask, ab, _) = cand, c2, nxt
                    lam = max(lam / 3, 1e-5)
                    improved = True
                    break
            lam *= 4
        if not improved or np.abs(delta).max() < 1e-4:
            break
    coverage = float(mask.sum()) / max(len(X), 1)
    return pose, cost, coverage


def register(
    kf: Keyframe,
    image: np.ndarray,
    camera: CameraModel,
    *,
    guess: tuple[float, float, float] = (0.0, 0.0, 0.0),
    cfg: RegistrationConfig | None = None,
) -> Registration | None:
    """`image`, taken by `camera`, placed relative to keyframe `kf` from the initial `guess`
    (dx, dy, dyaw in the keyframe body's frame); None when too few points are in view."""
    cfg = cfg or kf.cfg
    q = _Query(image, camera, cfg)
    best: tuple[np.ndarray, float, float] | None = None
    for start in cfg.yaw_starts_deg:
        p0 = np.array([guess[0], guess[1], guess[2] + math.radians(start), 0.0, 0.0])
        p, c, cov = _solve_level(kf, 0, q.levels[0], camera, p0, cfg, cfg.iterations)
        if best is None or c < best[1]:
            best = (p, c, cov)
    assert best is not None
    pose, cost, cov = best
    if not math.isfinite(cost):
        return None
    for k, level in enumerate(q.levels[1:], start=1):
        pose, cost, cov = _solve_level(kf, k, level, camera, pose, cfg, cfg.iterations)
        if not math.isfinite(cost):
            return None
    return Registration(
        float(pose[0]),
        float(pose[1]),
        math.remainder(float(pose[2]), 2 * math.pi),
        float(pose[3]),
        float(pose[4]),
        cost,
        cov,
    )
