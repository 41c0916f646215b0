"""Time alignment of videos filmed on one body.

Cameras strapped to one walker see the same motion at the same instants: the
same turns (global horizontal image shift, by phase correlation) and the same
bursts of change (frame-difference energy). Each video's motion signal is
turned into a rate on a common uniform grid, and each file's offset to the
reference (the first file) is the lag whose normalised cross-correlation over
the overlap is most significant (Fisher z times the square root of the
overlap, so a short chance overlap does not win). When the peak is weak or
ambiguous, the files' creation timestamps decide instead.

The vertical shift is left out on purpose: the gait bounce is periodic, so it
correlates equally well one stride off, and on lattice jumps it is noise.

Offsets are in seconds on the reference's clock: a frame at time `t` into
file `i` happened at `t + offset_s[i]`; the reference has offset 0.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import cv2
import numpy as np

MP4_EPOCH_TO_UNIX_S = 2_082_844_800  # 1904-01-01 to 1970-01-01

#: Width of the grayscale thumbnail the motion signal is measured on.
THUMB_WIDTH = 64
THUMB_HEIGHT = 48


@dataclass(frozen=True)
class MotionSignal:
    """Per-frame motion of one video: `values[k]` is the motion between frame
    k-1 and frame k (columns: horizontal shift in image widths, and mean
    absolute difference of the grey thumbnails), `times_s[k]` the time of frame k."""

    times_s: np.ndarray  # (K,)
    values: np.ndarray  # (K, 2); row 0 is zero (no previous frame)

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0]) if len(self.times_s) > 1 else 0.0


class MotionMeter:
    """Feed a video's frames in order; `signal()` returns its MotionSignal."""

    def __init__(self) -> None:
        self._prev: np.ndarray | None = None
        self._window = cv2.createHanningWindow((THUMB_WIDTH, THUMB_HEIGHT), cv2.CV_32F)
        self._times: list[float] = []
        self._values: list[tuple[float, float]] = []

    def add(self, frame_bgr: np.ndarray, time_s: float) -> None:
        small = cv2.resize(frame_bgr, (THUMB_WIDTH, THUMB_HEIGHT), interpolation=cv2.INTER_AREA)
        gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY).astype(np.float32) / 255.0
        if self._prev is None:
            row = (0.0, 0.0)
        else:
            (dx, _dy), _ = cv2.phaseCorrelate(self._prev, gray, self._window)
            energy = float(np.mean(np.abs(gray - self._prev)))
            row = (dx / THUMB_WIDTH, energy)
        self._prev = gray
        self._times.append(float(time_s))
        self._values.append(row)

    def signal(self) -> MotionSignal:
        return MotionSignal(np.asarray(self._times, dtype=np.float64), np.asarray(self._values, dtype=np.float64))


@dataclass(frozen=True)
class AlignConfig:
    """How offsets are estimated."""

    rate_hz: float = 200.0
    """Grid the motion rates are binned on before correlating."""
    highpass_s: float = 1.0
    """Slow trends longer than this are removed (scene content, lighting)."""
    min_overlap_s: float = 3.0
    """Lags whose overlap is shorter than this (or a quarter of the shorter file) are not considered."""
    max_lag_s: float | None = None
    """Search window around zero; None searches every lag with enough overlap."""
    min_confidence: float = 0.3
    """Below this peak correlation the signal is called weak."""
    min_margin: float = 0.15
    """The peak's significance must beat the best peak further than `exclusion_s`
    away by this fraction (1 - rival / peak)."""
    exclusion_s: float = 0.25
    gyro_rate_hz: float = 1000.0
    """Grid the gyro rates are resampled on (sub-frame: a 30 fps frame is 33 grid steps)."""
    gyro_min_overlap_s: float = 1.0
    """Gyro lags whose overlap is shorter than this (or a quarter of the shorter track) are not considered."""
    gyro_min_confidence: float = 0.6
    """Below this peak correlation of the gyros' rates the gyro alignment counts as weak."""


@dataclass(frozen=True)
class OffsetEstimate:
    """One file's offset to the reference and how it was found."""

    offset_s: float
    method: str
    """"reference", "gyro", "motion", "creation_time" or "manual"."""
    confidence: float
    """Peak normalised correlation (1.0 for the reference and manual offsets)."""
    margin: float = 0.0
    """1 - (significance of the best competing peak) / (significance of the peak)."""
    motion_offset_s: float | None = None
    """What the file's own correlation with the reference said, also when overruled."""
    via: tuple[int, ...] = ()
    """Files (by position) the offset was chained through, after the reference."""


def rate_grid(sig: MotionSignal, rate_hz: float, highpass_s: float) -> np.ndarray:
    """Motion rates binned on a uniform grid from the video's first frame, (N, C).

    Each frame's motion is spread evenly over the interval since the previous
    frame, so videos at 30, 29.97 and 60 fps give comparable rates."""
    t = sig.times_s
    if len(t) < 3:
        return np.zeros((0, sig.values.shape[1]))
    rel = t - t[0]
    n = int(np.floor(rel[-1] * rate_hz))
    edges = np.arange(n + 1) / rate_hz
    out = np.empty((n, sig.values.shape[1]))
    for c in range(sig.values.shape[1]):
        cum = np.cumsum(sig.values[:, c])  # cumulative motion at each frame time
        at_edges = np.interp(edges, rel, cum)
        out[:, c] = np.diff(at_edges) * rate_hz
    # Smooth over about a frame, then remove slow trends.
    out = _box(out, max(1, int(round(rate_hz / 60.0))))
    k = max(3, int(round(highpass_s * rate_hz)) | 1)
    return out - _box(out, k)


def _box(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving average along axis 0 (edges use the available samples)."""
    if k <= 1 or len(x) == 0:
        return x
    kernel = np.ones(k)
    num = np.stack([np.convolve(x[:, c], kernel, mode="same") for c in range(x.shape[1])], axis=1)
    den = np.convolve(np.ones(len(x)), kernel, mode="same")[:, None]
    return num / den


def _xcorr(a: np.ndarray, b: np.ndarray, nfft: int) -> np.ndarray:
    """c[k] = sum_m a[m + k] * b[m] for k in (-len(b), len(a)), index k + len(b) - 1."""
    fa = np.fft.rfft(a, nfft)
    fb = np.fft.rfft(b, nfft)
    c = np.fft.irfft(fa * np.conj(fb), nfft)
    return np.concatenate([c[nfft - (len(b) - 1) :], c[: len(a)]])


def correlation_by_lag(
    ref: np.ndarray, other: np.ndarray, min_overlap: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pearson correlation of `ref[m + k]` with `other[m]` over each lag's overlap,
    averaged over channels; lags with too little overlap are -inf.
    Returns (lags in samples, correlation, overlap in samples)."""
    la, lb = len(ref), len(other)
    nfft = 1 << int(np.ceil(np.log2(la + lb)))
    ones_a, ones_b = np.ones(la), np.ones(lb)
    n = np.rint(_xcorr(ones_a, ones_b, nfft))
    lags = np.arange(-(lb - 1), la)
    total = np.zeros(len(lags))
    used = 0
    valid = n >= max(min_overlap, 2)
    nn = np.where(valid, n, 1.0)
    for c in range(ref.shape[1]):
        a, b = ref[:, c], other[:, c]
        if np.std(a) < 1e-12 or np.std(b) < 1e-12:
            continue
        cross = _xcorr(a, b, nfft)
        sa, saa = _xcorr(a, ones_b, nfft), _xcorr(a * a, ones_b, nfft)
        sb, sbb = _xcorr(ones_a, b, nfft), _xcorr(ones_a, b * b, nfft)
        var = np.maximum(saa - sa * sa / nn, 0.0) * np.maximum(sbb - sb * sb / nn, 0.0)
        # Near-silent overlaps (a still camera) must not look perfectly correlated.
        floor = 1e-9 * max(float(np.sum(a * a)), 1e-30) * max(float(np.sum(b * b)), 1e-30)
        r = (cross - sa * sb / nn) / np.sqrt(np.maximum(var, floor))
        total += np.clip(r, -1.0, 1.0)
        used += 1
    if used == 0:
        return lags, np.full(len(lags), -np.inf), n
    corr = total / used
    corr[~valid] = -np.inf
    return lags, corr, n


def _correlation_peak(
    lags: np.ndarray, corr: np.ndarray, score: np.ndarray, exclusion: float
) -> tuple[float, float, float] | None:
    """The best-scoring lag refined to a fraction of a step by a parabola through its neighbours, its
    correlation, and its margin over the best rival lag further than `exclusion` (in lags) from it; None
    where no lag scores."""
    i = int(np.argmax(score))
    peak = float(corr[i])
    if not np.isfinite(peak):
        return None
    frac = 0.0
    if 0 < i < len(corr) - 1 and np.isfinite(corr[i - 1]) and np.isfinite(corr[i + 1]):
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            frac = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
    away = (np.abs(lags - lags[i]) > exclusion) & np.isfinite(score)
    rival = float(np.max(score[away])) if np.any(away) else 0.0
    margin = float(1.0 - max(rival, 0.0) / score[i]) if score[i] > 0 else 0.0
    return float(lags[i] + frac), peak, margin


def estimate_offset(ref: MotionSignal, other: MotionSignal, cfg: AlignConfig = AlignConfig()) -> OffsetEstimate:
    """Offset of `other` relative to `ref` from their motion signals alone."""
    a = rate_grid(ref, cfg.rate_hz, cfg.highpass_s)
    b = rate_grid(other, cfg.rate_hz, cfg.highpass_s)
    if len(a) < 4 or len(b) < 4:
        return OffsetEstimate(0.0, "motion", 0.0)
    min_overlap = int(max(cfg.min_overlap_s * cfg.rate_hz, 0.25 * min(len(a), len(b))))
    min_overlap = min(min_overlap, min(len(a), len(b)))
    lags, corr, overlap = correlation_by_lag(a, b, min_overlap)
    if cfg.max_lag_s is not None:
        corr = np.where(np.abs(lags) <= cfg.max_lag_s * cfg.rate_hz, corr, -np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.arctanh(np.clip(corr, -0.999, 0.999)) * np.sqrt(overlap)
    score[~np.isfinite(corr)] = -np.inf
    found = _correlation_peak(lags, corr, score, cfg.exclusion_s * cfg.rate_hz)
    if found is None:
        return OffsetEstimate(0.0, "motion", 0.0)
    lag, peak, margin = found
    lag_s = lag / cfg.rate_hz
    # Grids start at each file's first frame; offsets are between file clocks.
    offset = float(lag_s + ref.times_s[0] - other.times_s[0])
    return OffsetEstimate(offset, "motion", peak, margin=margin, motion_offset_s=offset)


@dataclass(frozen=True)
class GyroSignal:
    """A camera's angular velocity (rad/s, its own frame) at `times_s` on its video's clock."""

    times_s: np.ndarray  # (N,)
    rad_s: np.ndarray  # (N, 3)


def _gyro_grid(g: GyroSignal, rate_hz: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(grid start, |omega| high-passed on the grid (n, 1), omega on the grid (n, 3))."""
    t0 = float(g.times_s[0])
    n = int(np.floor((g.times_s[-1] - t0) * rate_hz)) + 1
    grid = t0 + np.arange(n) / rate_hz
    vec = np.stack([np.interp(grid, g.times_s, g.rad_s[:, c]) for c in range(3)], axis=1)
    mag = np.linalg.norm(vec, axis=1)[:, None]
    return t0, mag - _box(mag, max(3, int(round(rate_hz)) | 1)), vec


def estimate_gyro_offset(ref: GyroSignal, other: GyroSignal, cfg: AlignConfig = AlignConfig()) -> OffsetEstimate:
    """Offset of `other` relative to `ref` from their gyros: the lag that best correlates the
    magnitudes of their angular velocities (the same on every camera of one rigid body, whatever
    its mounting), refined to a fraction of a grid step by a parabola through the peak."""
    if len(ref.times_s) < 10 or len(other.times_s) < 10:
        return OffsetEstimate(0.0, "gyro", 0.0)
    rate = cfg.gyro_rate_hz
    ta, a, _ = _gyro_grid(ref, rate)
    tb, b, _ = _gyro_grid(other, rate)
    min_overlap = int(max(cfg.gyro_min_overlap_s * rate, 0.25 * min(len(a), len(b))))
    min_overlap = min(min_overlap, len(a), len(b))
    lags, corr, overlap = correlation_by_lag(a, b, min_overlap)
    if cfg.max_lag_s is not None:
        corr = np.where(np.abs(lags / rate + ta - tb) <= cfg.max_lag_s, corr, -np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.arctanh(np.clip(corr, -0.999, 0.999)) * np.sqrt(overlap)
    score[~np.isfinite(corr)] = -np.inf
    found = _correlation_peak(lags, corr, score, cfg.exclusion_s * rate)
    if found is None:
        return OffsetEstimate(0.0, "gyro", 0.0)
    lag, peak, margin = found
    offset = float(lag / rate + ta - tb)
    return OffsetEstimate(offset, "gyro", peak, margin=margin)


def relative_rotation(ref: GyroSignal, other: GyroSignal, offset_s: float, rate_hz: float = 200.0) -> np.ndarray:
    """Rotation R (3x3) that takes `other`'s gyro vectors into `ref`'s frame (ref ~ R @ other),
    over their overlap once `other` is shifted by `offset_s`: Kabsch's least-squares rotation."""
    lo = max(float(ref.times_s[0]), float(other.times_s[0]) + offset_s)
    hi = min(float(ref.times_s[-1]), float(other.times_s[-1]) + offset_s)
    if hi - lo < 0.5:
        return np.eye(3)
    t = np.arange(lo, hi, 1.0 / rate_hz)
    a = np.stack([np.interp(t, ref.times_s, ref.rad_s[:, c]) for c in range(3)], axis=1)
    b = np.stack([np.interp(t - offset_s, other.times_s, other.rad_s[:, c]) for c in range(3)], axis=1)
    u, _, vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def rotation_angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def align(
    signals: Sequence[MotionSignal],
    *,
    creation_times_s: Sequence[float | None] | None = None,
    gyros: Sequence[GyroSignal | None] | None = None,
    cfg: AlignConfig = AlignConfig(),
) -> list[OffsetEstimate]:
    """Offsets of every video to the first.

    A pair of files that both carry a gyro is aligned by it; the pictures' motion decides a
    pair without two gyros, or whose gyros do not agree on a lag.

    Every pair of files is correlated; a file's offset follows the chain of
    confident pairs from the reference whose weakest link is strongest (a
    maximum-bottleneck tree, grown as Prim's algorithm grows one), so a file
    whose own correlation with the reference is ambiguous can still be placed
    through a third camera. A file no confident chain reaches falls back to
    the difference of creation timestamps (when known)."""
    n = len(signals)
    if n == 0:
        return []
    created = list(creation_times_s) if creation_times_s is not None else [None] * n
    gyro = list(gyros) if gyros is not None else [None] * n
    pair: dict[tuple[int, int], OffsetEstimate] = {}
    for i in range(n):
        for j in range(i + 1, n):
            gi, gj = gyro[i], gyro[j]
            by_gyro = estimate_gyro_offset(gi, gj, cfg) if gi is not None and gj is not None else None
            if by_gyro is not None and not is_weak(by_gyro, cfg):
                pair[(i, j)] = by_gyro
                continue
            by_motion = estimate_offset(signals[i], signals[j], cfg)
            if by_gyro is not None and is_weak(by_motion, cfg):  # neither is confident: keep the gyro's word
                pair[(i, j)] = by_gyro
            else:
                pair[(i, j)] = by_motion

    def edge(u: int, v: int) -> tuple[float, OffsetEstimate]:
        """(offset of v relative to u, the pair's estimate)."""
        est = pair[(min(u, v), max(u, v))]
        return (est.offset_s if u < v else -est.offset_s), est

    out: dict[int, OffsetEstimate] = {0: OffsetEstimate(0.0, "reference", 1.0)}
    while True:
        best: tuple[float, int, int] | None = None  # (bottleneck margin, from, to)
        for u in out:
            for v in range(n):
                if v in out:
                    continue
                _, est = edge(u, v)
                if is_weak(est, cfg):
                    continue
                width = min(est.margin, out[u].margin if u else 1.0)
                if best is None or width > best[0]:
                    best = (width, u, v)
        if best is None:
            break
        _, u, v = best
        off, est = edge(u, v)
        base = out[u]
        out[v] = OffsetEstimate(
            base.offset_s + off,
            est.method,
            min(est.confidence, base.confidence),
            min(est.margin, base.margin) if u else est.margin,
            motion_offset_s=edge(0, v)[0],
            via=(*base.via, u) if u else (),
        )
    for k in range(1, n):
        if k in out:
            continue
        direct = edge(0, k)[1]
        if created[0] is not None and created[k] is not None:
            out[k] = OffsetEstimate(
                float(created[k] - created[0]),  # type: ignore[operator]
                "creation_time",
                direct.confidence,
                direct.margin,
                motion_offset_s=direct.offset_s,
            )
        else:
            out[k] = direct  # weak, and nothing better: the caller warns
    return [out[k] for k in range(n)]


def is_weak(est: OffsetEstimate, cfg: AlignConfig = AlignConfig()) -> bool:
    """True when the evidence (gyro or picture motion) for this estimate was below the thresholds."""
    if est.method == "gyro":
        return est.confidence < cfg.gyro_min_confidence or est.margin < cfg.min_margin
    return est.method == "creation_time" or (
        est.method == "motion" and (est.confidence < cfg.min_confidence or est.margin < cfg.min_margin)
    )


# -- creation timestamps -------------------------------------------------------


def mp4_creation_time(path: Path) -> float | None:
    """Unix time from the MP4/MOV `moov/mvhd` box (GoPro writes it), or None."""
    try:
        with open(path, "rb") as f:
            end = os.fstat(f.fileno()).st_size
            box = _find_box(f, 0, end, b"moov")
            if box is None:
                return None
            mvhd = _find_box(f, box[0], box[1], b"mvhd")
            if mvhd is None:
                return None
            f.seek(mvhd[0])
            head = f.read(12)
            if len(head) < 8:
                return None
            created = struct.unpack(">Q", head[4:12])[0] if head[0] == 1 else struct.unpack(">I", head[4:8])[0]
    except OSError:
        return None
    return float(created - MP4_EPOCH_TO_UNIX_S) if created else None


def mp4_boxes(f: IO[bytes], start: int, end: int) -> list[tuple[bytes, int, int]]:
    """(type, payload start, payload end) of each box in [start, end)."""
    out = []
    pos = start
    while pos + 8 <= end:
        f.seek(pos)
        head = f.read(8)
        if len(head) < 8:
            break
        size, typ = struct.unpack(">I", head[:4])[0], head[4:]
        header = 8
        if size == 1:
            size = struct.unpack(">Q", f.read(8))[0]
            header = 16
        elif size == 0:
            size = end - pos
        if size < header:
            break
        out.append((typ, pos + header, min(pos + size, end)))
        pos += size
    return out


def _find_box(f: IO[bytes], start: int, end: int, kind: bytes) -> tuple[int, int] | None:
    """(payload start, payload end) of the first box `kind` in [start, end)."""
    return next(((s, e) for typ, s, e in mp4_boxes(f, start, end) if typ == kind), None)


def creation_time(path: Path, duration_s: float) -> tuple[float | None, str]:
    """When recording started: the MP4 header's creation time, else the file's
    modification time less its duration (a camera closes the file at the end)."""
    t = mp4_creation_time(path)
    if t is not None:
        return t, "mp4 creation_time"
    try:
        return path.stat().st_mtime - duration_s, "file mtime - duration"
    except OSError:
        return None, "unknown"
