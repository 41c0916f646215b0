"""A camera's own telemetry (GoPro GPMF, track `gpmd`): gyro, accelerometer, GPS and settings.

Read with `telemetry-parser` (the parser Gyroflow uses), chosen over the bindings of GoPro's
C parser because it names the camera model, rotates the samples into the camera's frame for
each model (HERO5 writes its gyro as z,x,y) and gives every sample a time on the track's
clock; the bindings return raw sensor axes and stop with an IndexError on a file without the
asked stream. The parser ignores the track's edit list, so a clip cut from a longer file (whose
telemetry starts with the payload before the cut) would put the gyro up to a second early: the
edit list is applied here (`track_start_s`).

A file without telemetry, or whose telemetry cannot be read or covers too little of the video,
gives None and one line saying why; the video is then ingested from its pictures alone.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from .align import mp4_boxes as _boxes

#: Telemetry that ends this much of the video early is called truncated and not used.
MIN_COVER = 0.9
#: GPMF settings kept in the log's metadata (the rest is per-sample or binary).
_SKIP_SETTINGS = {"CINF", "MUID", "LINF", "CASN", "TICK", "DVID"}


@dataclass(frozen=True)
class GpsFixes:
    """GPS5 samples: time (s, video clock), latitude / longitude (deg), altitude (m), fix (0, 2, 3)."""

    times_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    fix: np.ndarray
    dop: np.ndarray
    """Dilution of precision of each sample's payload (GPSP / 100)."""


@dataclass(frozen=True)
class Telemetry:
    """One file's IMU (camera frame, SI units) on the video's own clock, and what the file says about the camera."""

    model: str
    """Camera model, e.g. "GoPro HERO5 Black"."""
    gyro_times_s: np.ndarray  # (N,)
    gyro_rad_s: np.ndarray  # (N, 3)
    accel_times_s: np.ndarray  # (M,)
    accel_m_s2: np.ndarray  # (M, 3)
    gps: GpsFixes | None = None
    firmware: str = ""
    settings: dict[str, str] = field(default_factory=dict)

    @property
    def gyro_rate_hz(self) -> float:
        t = self.gyro_times_s
        return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 0.0

    @property
    def accel_rate_hz(self) -> float:
        t = self.accel_times_s
        return float((len(t) - 1) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else 0.0

    def accel_at(self, times_s: np.ndarray) -> np.ndarray:
        """Accelerometer interpolated to `times_s` (HERO5 samples it at half the gyro's rate)."""
        if len(self.accel_times_s) == 0:
            return np.zeros((len(times_s), 3))
        return np.stack([np.interp(times_s, self.accel_times_s, self.accel_m_s2[:, c]) for c in range(3)], axis=1)

    def summary(self) -> dict[str, Any]:
        """What the log's metadata says about this camera."""
        return {
            "model": self.model,
            "firmware": self.firmware,
            "gyro_samples": int(len(self.gyro_times_s)),
            "gyro_rate_hz": round(self.gyro_rate_hz, 2),
            "accel_samples": int(len(self.accel_times_s)),
            "accel_rate_hz": round(self.accel_rate_hz, 2),
            "gps_samples": 0 if self.gps is None else int(len(self.gps.times_s)),
            "settings": self.settings,
        }


def read_telemetry(path: Path, video_duration_s: float) -> tuple[Telemetry | None, str]:
    """(telemetry, "") or (None, why there is none to use)."""
    timing = track_timing(path, b"gpmd")
    if timing is None:
        return None, "no telemetry track (gpmd)"
    start = timing.start_s
    try:
        import telemetry_parser
    except ImportError:
        return None, "telemetry not read: the telemetry-parser package is not installed"
    try:
        parser = telemetry_parser.Parser(str(path))
        camera, name = str(parser.camera or ""), str(parser.model or "")
        model = name if name.startswith(camera) else f"{camera} {name}".strip()
        imu = parser.normalized_imu()
        groups = parser.telemetry()
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as e:  # damaged payloads: plain exceptions, or a Rust panic (pyo3's is a BaseException)
        return None, f"telemetry track unreadable ({str(e).splitlines()[0][:80] if str(e) else type(e).__name__})"
    g = [(s["timestamp_ms"], s["gyro"]) for s in imu if s.get("gyro") is not None]
    a = [(s["timestamp_ms"], s["accl"]) for s in imu if s.get("accl") is not None]
    if len(g) < 10:
        return None, f"telemetry track holds {len(g)} gyro samples"
    gt = payload_times(np.array([t for t, _ in g]) / 1000.0, groups, "Gyroscope", timing) - start
    gv = np.radians(np.array([v for _, v in g], dtype=np.float64))
    at = (
        payload_times(np.array([t for t, _ in a]) / 1000.0, groups, "Accelerometer", timing) - start
        if a
        else np.zeros(0)
    )
    av = np.array([v for _, v in a], dtype=np.float64) if a else np.zeros((0, 3))
    cover = float(min(gt[-1], video_duration_s) - max(gt[0], 0.0))
    if video_duration_s > 0 and cover < MIN_COVER * video_duration_s:
        return (
            None,
            f"telemetry truncated (gyro covers {max(cover, 0.0):.2f} s of the video's {video_duration_s:.2f} s)",
        )
    settings = _settings(groups)
    if model in ("", "GoPro") and settings.get("MINF"):  # a clip the parser cannot name from its layout
        model = settings["MINF"]
    firmware = mp4_firmware(path) or settings.pop("FMWR", "")
    settings.pop("FMWR", None)
    return Telemetry(
        model=model or "unknown camera",
        gyro_times_s=gt,
        gyro_rad_s=gv,
        accel_times_s=at,
        accel_m_s2=av,
        gps=_gps(groups, start),
        firmware=firmware,
        settings=settings,
    ), ""


def payload_times(parsed_s: np.ndarray, groups: list[dict[str, Any]], stream: str, timing: TrackTiming) -> np.ndarray:
    """Sample times spread evenly over each payload's own interval in the sample table.

    The parser spreads samples at one rate over the whole track, so two clips cut from one
    file disagree by several milliseconds on the same sample; payload by payload they agree.
    Kept as parsed when the payloads cannot be matched to the sample table one to one."""
    counts = [len(g[stream].get("Data") or []) for g in groups if g.get(stream, {}).get("Data")]
    if len(counts) != len(timing.sample_starts_s) or sum(counts) != len(parsed_s):
        return parsed_s
    durations = timing.sample_durations_s.copy()
    if len(counts) > 1:
        # The last payload is cut short when recording stops, but the sample table may still give it
        # a whole payload's length: its samples keep the rate of the others.
        rate = float(np.median(np.asarray(counts[:-1]) / durations[:-1]))
        if rate > 0:
            durations[-1] = min(durations[-1], counts[-1] / rate)
    parts = [t0 + dt * np.arange(n) / n for n, t0, dt in zip(counts, timing.sample_starts_s, durations)]
    return np.concatenate(parts)


def _fourcc(key: str) -> str:
    if key.startswith("0x") and len(key) == 10:
        try:
            return bytes.fromhex(key[2:]).decode("latin1")
        except ValueError:
            return key
    return key


def _settings(groups: list[dict[str, Any]]) -> dict[str, str]:
    """The camera's settings from the first payloads' device record (GoPro MAX and later write many)."""
    out: dict[str, str] = {}
    for group in groups[:3]:  # a cut clip may start with a payload that holds none
        for key, value in (group.get("Default") or {}).items():
            name = _fourcc(key)
            if name in _SKIP_SETTINGS or name == "Name" or name in out:
                continue
            if isinstance(value, (str, int, float)) and str(value) != "":
                out[name] = str(round(value, 4) if isinstance(value, float) else value)
    return out


def _gps(groups: list[dict[str, Any]], start_s: float) -> GpsFixes | None:
    """GPS5 samples, spread evenly over their payload (each payload is stamped at its start)."""
    rows: list[tuple[float, float, float, float, int, float]] = []
    stamps = [g["GPS"].get("TimestampUs") for g in groups if "GPS" in g]
    k = 0
    for g in groups:
        gps = g.get("GPS")
        if not gps or not gps.get("Data"):
            continue
        t0 = float(gps.get("TimestampUs", 0)) / 1e6
        t1 = float(stamps[k + 1]) / 1e6 if k + 1 < len(stamps) else t0 + 1.001
        k += 1
        scale = gps.get("Scale") or [1, 1, 1, 1, 1]
        fix = int(gps.get("0x47505346", 0))  # GPSF
        dop = float(gps.get("0x47505350", 9999)) / 100.0  # GPSP
        data = gps["Data"]
        for i, row in enumerate(data):
            t = t0 + (t1 - t0) * i / len(data) - start_s
            rows.append((t, row[0] / scale[0], row[1] / scale[1], row[2] / scale[2], fix, dop))
    if not rows:
        return None
    arr = np.array(rows, dtype=np.float64)
    return GpsFixes(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4].astype(np.int64), arr[:, 5])


# -- the container: edit lists, firmware -------------------------------------------------


def _child(f: IO[bytes], box: tuple[bytes, int, int], *path: bytes) -> tuple[bytes, int, int] | None:
    for kind in path:
        found = next((b for b in _boxes(f, box[1], box[2]) if b[0] == kind), None)
        if found is None:
            return None
        box = found
    return box


def _timescale(f: IO[bytes], box: tuple[bytes, int, int]) -> int:
    """Timescale of an mvhd or mdhd box."""
    f.seek(box[1])
    head = f.read(32)
    return struct.unpack(">I", head[20:24] if head[0] == 1 else head[12:16])[0] or 1


@dataclass(frozen=True)
class TrackTiming:
    """When a track's samples (for `gpmd`, one payload of about a second each) play."""

    start_s: float
    """Media time shown at presentation time 0 (the edit list's; 0.0 without one)."""
    sample_starts_s: np.ndarray
    """Media time of each sample, from the sample table (`stts`)."""
    sample_durations_s: np.ndarray


def track_start_s(path: Path, sample_kind: bytes) -> float | None:
    """Media time of the track whose sample entry is `sample_kind` that plays at presentation
    time 0, or None when the file has no such track."""
    timing = track_timing(path, sample_kind)
    return None if timing is None else timing.start_s


def track_timing(path: Path, sample_kind: bytes) -> TrackTiming | None:
    """The timing of the first track whose sample entry is `sample_kind`, or None."""
    try:
        with open(path, "rb") as f:
            end = f.seek(0, 2)
            moov = next((b for b in _boxes(f, 0, end) if b[0] == b"moov"), None)
            if moov is None:
                return None
            mvhd = _child(f, moov, b"mvhd")
            movie_scale = _timescale(f, mvhd) if mvhd else 1
            for trak in (b for b in _boxes(f, moov[1], moov[2]) if b[0] == b"trak"):
                stsd = _child(f, trak, b"mdia", b"minf", b"stbl", b"stsd")
                if stsd is None:
                    continue
                f.seek(stsd[1] + 8)
                if f.read(8)[4:8] != sample_kind:
                    continue
                mdhd = _child(f, trak, b"mdia", b"mdhd")
                scale = _timescale(f, mdhd) if mdhd else 1
                durations: list[float] = []
                stts = _child(f, trak, b"mdia", b"minf", b"stbl", b"stts")
                if stts is not None:
                    f.seek(stts[1] + 4)
                    (n,) = struct.unpack(">I", f.read(4))
                    for _ in range(min(n, 1 << 20)):
                        count, delta = struct.unpack(">II", f.read(8))
                        durations.extend([delta / scale] * min(count, 1 << 20))
                dur = np.asarray(durations, dtype=np.float64)
                starts = np.concatenate([[0.0], np.cumsum(dur)[:-1]]) if len(dur) else dur
                return TrackTiming(_edit_start(f, trak, scale, movie_scale), starts, dur)
    except (OSError, struct.error):
        return None
    return None


def _edit_start(f: IO[bytes], trak: tuple[bytes, int, int], scale: int, movie_scale: int) -> float:
    elst = _child(f, trak, b"edts", b"elst")
    if elst is None:
        return 0.0
    f.seek(elst[1])
    head = f.read(8)
    version, count = head[0], struct.unpack(">I", head[4:8])[0]
    delay = 0.0
    for _ in range(min(count, 64)):
        if version == 1:
            duration, media = struct.unpack(">Qq", f.read(16))
        else:
            duration, media = struct.unpack(">Ii", f.read(8))
        f.read(4)  # rate
        if media == -1:  # an empty edit: the track starts later
            delay += duration / movie_scale
            continue
        return media / scale - delay
    return -delay


def mp4_firmware(path: Path) -> str:
    """The firmware GoPro writes in `moov/udta/FIRM` (HERO5 and later), or ""."""
    try:
        with open(path, "rb") as f:
            end = f.seek(0, 2)
            moov = next((b for b in _boxes(f, 0, end) if b[0] == b"moov"), None)
            firm = _child(f, moov, b"udta", b"FIRM") if moov else None
            if firm is None:
                return ""
            f.seek(firm[1])
            text = f.read(min(64, firm[2] - firm[1]))
    except (OSError, struct.error):
        return ""
    return text.split(b"\0", 1)[0].decode("ascii", "replace").strip()


def quaternion_of(r: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + r[0, 0] - r[1, 1] - r[2, 2])) / 2.0, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] + r[1, 1] - r[2, 2])) / 2.0, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - r[0, 0] - r[1, 1] + r[2, 2])) / 2.0, r[1, 0] - r[0, 1])
    return x, y, z, w
