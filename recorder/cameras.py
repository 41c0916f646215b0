"""Camera sources for `legnav record`: one capture thread per camera.

Each camera grabs on its own thread and stamps the frame on the one shared
clock (`time.time_ns`) the moment `grab()` returns (a paced source, a file or
a synthetic walk, is stamped at the instant it exposes each frame, on the same
clock); a second thread per camera
resizes and JPEG-encodes, so a slow encode never delays the next grab. A frame
the encoder cannot take in time is dropped and counted, never queued without
bound.

Sources: a device index (`0`), a video file (played at its own frame rate, so
it stands in for a live camera), a stream URL (`rtsp://...`), or a synthetic
walk (`synth:SEED`) for trying a rig without hardware.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import UsageError
from ..schemas import topics
from ..media import not_a_video, single_frame

log = logging.getLogger("legnav")

#: sink(camera, stamp_ns, jpeg, (width, height)) receives every encoded frame.
FrameSink = Callable[[str, int, bytes, tuple[int, int]], None]


@dataclass(frozen=True)
class CameraConfig:
    """One camera of a live rig."""

    name: str
    source: str
    """Device index, video file, URL, or `synth:SEED`."""
    fps: float = 30.0
    """Rate asked of devices (files play at their own rate)."""
    size: tuple[int, int] | None = (640, 480)
    """(width, height) frames are resized to; None keeps the source's size."""
    jpeg_quality: int = 90
    queue_frames: int = 8
    """Frames the encoder may fall behind before frames are dropped."""
    buffer_frames: int = 4
    """Frames the source holds while the capture thread is late (a V4L2 driver's
    ring, CAP_PROP_BUFFERSIZE; OpenCV asks for 4). More rides out a loaded
    machine at the cost of latency."""


def parse_camera(text: str) -> tuple[str, str]:
    """`head=0` -> ("head", "0"); raises UsageError naming the flag."""
    name, sep, source = text.partition("=")
    name, source = name.strip(), source.strip()
    if not sep or not name or not source:
        raise UsageError(f"--camera {text!r}: expected NAME=SOURCE, e.g. head=0 or chest=walk_chest.mp4")
    try:
        topics.check_camera_name(name)
    except ValueError as e:
        raise UsageError(f"--camera {text!r}: {e}") from None
    return name, source


def parse_size(text: str, flag: str = "--size") -> tuple[int, int]:
    """`640x480` -> (640, 480)."""
    w, sep, h = text.lower().partition("x")
    try:
        size = (int(w), int(h))
    except ValueError:
        size = (0, 0)
    if not sep or size[0] <= 0 or size[1] <= 0 or size[0] > 8192 or size[1] > 8192:
        raise UsageError(f"{flag} {text!r}: expected WIDTHxHEIGHT, e.g. 640x480")
    return size


@dataclass
class CameraStats:
    """What one camera has delivered so far (read by the status line)."""

    frames: int = 0
    dropped: int = 0
    """Frames lost in all (the next two, plus frames that failed to encode)."""
    dropped_source: int = 0
    """Lost before the grab: the camera's buffer overran (capture thread too late)."""
    dropped_queue: int = 0
    """Grabbed but thrown away: the encoder was `queue_frames` behind."""
    bytes: int = 0
    last_frame_monotonic: float = 0.0
    ended: str = ""
    """Why the source stopped delivering (empty while it runs)."""
    recent: list[float] = field(default_factory=list)
    """Monotonic capture times of the latest frames (for the fps shown)."""

    def fps(self, now: float, window_s: float = 2.0) -> float:
        times = [t for t in list(self.recent) if now - t <= window_s]
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(times[-1] - times[0], 1e-6)


# -- synthetic walk -----------------------------------------------------------


class SyntheticWalk:
    """A textured panorama seen by a walker who turns now and then, sways and
    bounces with an uneven gait.

    Every view with the same seed sees the same motion at the same time `t_s`
    (one body), from its own height and zoom, so multi-camera alignment has a
    real shared signal. Frames are a pure function of `t_s` (any t_s in
    [-60 s, 3600 s])."""

    def __init__(self, seed: int = 0, *, pano_width: int = 2048, pano_height: int = 512) -> None:
        rng = np.random.default_rng(seed)
        base = rng.random((pano_height // 16, pano_width // 16, 3)).astype(np.float32)
        pano = cv2.resize(base, (pano_width, pano_height), interpolation=cv2.INTER_CUBIC)
        fine = cv2.resize(
            rng.random((pano_height // 4, pano_width // 4, 3)).astype(np.float32), (pano_width, pano_height)
        )
        pano = 0.7 * pano + 0.3 * fine
        for _ in range(60):  # vertical edges: doors, shelves
            x = int(rng.integers(0, pano_width))
            w = int(rng.integers(4, 30))
            pano[:, x : x + w] = pano[:, x : x + w] * float(rng.uniform(0.3, 0.8))
        self.pano = np.clip(pano * 255, 0, 255).astype(np.uint8)
        # Turns: at random instants, a smooth change of heading over about a second.
        gaps = rng.uniform(1.0, 4.0, 4000)
        self._turn_t = -60.0 + np.cumsum(gaps)
        self._turn_d = rng.uniform(0.4, 1.2, len(gaps))
        self._turn_a = rng.choice([-1.0, 1.0], len(gaps)) * rng.uniform(np.radians(10), np.radians(90), len(gaps))
        self._turn_cum = np.concatenate([[0.0], np.cumsum(self._turn_a)])
        # Sway: a few incommensurate sinusoids (head and torso jitter).
        self._sway_f = rng.uniform(0.3, 2.5, 8)
        self._sway_a = rng.uniform(np.radians(0.3), np.radians(1.5), 8)
        self._sway_p = rng.uniform(0, 2 * np.pi, 8)
        self.gait_hz = float(rng.uniform(1.6, 2.0))
        self._gait_mod = rng.uniform(0.05, 0.2, 3), rng.uniform(0.1, 0.4, 3), rng.uniform(0, 2 * np.pi, 3)

    def yaw_rad(self, t_s: float) -> float:
        i = int(np.searchsorted(self._turn_t, t_s, side="right"))  # turns started by t_s
        yaw = float(self._turn_cum[max(0, i - 1)])
        if i > 0:
            u = min(1.0, (t_s - self._turn_t[i - 1]) / self._turn_d[i - 1])
            yaw += float(self._turn_a[i - 1]) * u * u * (3 - 2 * u)  # smoothstep
        return yaw + float(np.sum(self._sway_a * np.sin(2 * np.pi * self._sway_f * t_s + self._sway_p)))

    def gait_phase(self, t_s: float) -> float:
        a, f, p = self._gait_mod
        return 2 * np.pi * (self.gait_hz * t_s + float(np.sum(a / f * np.sin(2 * np.pi * f * t_s + p))))

    def render(self, t_s: float, *, view: int = 0, size: tuple[int, int] = (640, 480)) -> np.ndarray:
        """BGR frame of `view` (0, 1, 2, ...: lower views look from lower down)."""
        ph, pw = self.pano.shape[:2]
        width, height = size
        cx = (self.yaw_rad(t_s) / (2 * np.pi)) * pw
        g = self.gait_phase(t_s)
        bounce = 6.0 * math.sin(g) + 2.0 * math.sin(2 * g + 1.0)
        cy = ph / 2 + (view - 1) * 60.0 + bounce * (1 + 0.3 * view)
        zoom = (0.9 + 0.15 * view) * (1 + 0.02 * math.sin(g))
        src_w = pw / 6 / zoom  # horizontal field of view: 60 degrees
        scale = width / src_w
        m = np.array([[scale, 0, width / 2 - scale * cx], [0, scale, height / 2 - scale * cy]], dtype=np.float64)
        return cv2.warpAffine(self.pano, m, (width, height), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)


class _SyntheticCapture:
    """cv2.VideoCapture look-alike over a SyntheticWalk (grab/retrieve/get)."""

    def __init__(self, seed: int, view: int, fps: float, size: tuple[int, int]) -> None:
        self.walk = SyntheticWalk(seed)
        self.view, self.fps, self.size = view, fps, size
        self._t = 0.0

    def isOpened(self) -> bool:  # noqa: N802 - the cv2 spelling
        return True

    def grab(self) -> bool:
        self._t = time.time()
        return True

    def retrieve(self) -> tuple[bool, np.ndarray]:
        return True, self.walk.render(self._t, view=self.view, size=self.size)

    def get(self, prop: int) -> float:
        return {
            cv2.CAP_PROP_FPS: self.fps,
            cv2.CAP_PROP_FRAME_WIDTH: self.size[0],
            cv2.CAP_PROP_FRAME_HEIGHT: self.size[1],
        }.get(prop, 0.0)

    def release(self) -> None:
        pass


# -- capture ------------------------------------------------------------------


class Camera:
    """One live camera: opened at construction (bad sources fail before a log
    is created), then `start(sink)` runs its capture and encode threads."""

    def __init__(self, cfg: CameraConfig, *, view: int = 0, clock: Callable[[], int] = time.time_ns) -> None:
        self.cfg = cfg
        self.stats = CameraStats()
        self._clock = clock
        self._stop = threading.Event()
        self._queue: queue.Queue[tuple[int, float, np.ndarray] | None] = queue.Queue(maxsize=max(1, cfg.queue_frames))
        self._threads: list[threading.Thread] = []
        src = cfg.source
        self.is_file = Path(src).is_file()
        self.is_device = src.isdigit()
        if src.startswith("synth:"):
            try:
                seed = int(src[6:] or 0)
            except ValueError:
                raise UsageError(f"--camera {cfg.name}={src}: synth:SEED needs an integer seed") from None
            self._cap: object = _SyntheticCapture(seed, view, cfg.fps, cfg.size or (640, 480))
            self.paced = True
        else:
            if self.is_file and (what := not_a_video(src)) is not None:  # FFmpeg would open it anyway
                raise UsageError(f"--camera {cfg.name}={src}: {what}, not a camera or a video")
            cap = cv2.VideoCapture(int(src)) if self.is_device else cv2.VideoCapture(src)
            if not cap.isOpened():
                what = "no such device" if self.is_device else "cannot open (not a video file or reachable stream)"
                raise UsageError(f"--camera {cfg.name}={src}: {what}")
            if self.is_file and single_frame(src):
                cap.release()
                raise UsageError(f"--camera {cfg.name}={src}: a single frame (a still image), not a camera or a video")
            if self.is_device:
                cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter.fourcc(*"MJPG"))
                if cfg.size:
                    cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.size[0])
                    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.size[1])
                cap.set(cv2.CAP_PROP_FPS, cfg.fps)
                cap.set(cv2.CAP_PROP_BUFFERSIZE, cfg.buffer_frames)
            self._cap = cap
            self.paced = self.is_file
        get = self._cap.get  # type: ignore[attr-defined]
        native_fps = float(get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = (
            native_fps if (self.is_file and native_fps > 0) else (native_fps if 0 < native_fps <= 240 else cfg.fps)
        )
        src_size = (int(get(cv2.CAP_PROP_FRAME_WIDTH)), int(get(cv2.CAP_PROP_FRAME_HEIGHT)))
        self.size: tuple[int, int] = cfg.size or src_size

    @property
    def name(self) -> str:
        return self.cfg.name

    def start(self, sink: FrameSink) -> None:
        self._threads = [
            threading.Thread(target=self._capture_loop, name=f"legnav-cam-{self.name}", daemon=True),
            threading.Thread(target=self._encode_loop, args=(sink,), name=f"legnav-enc-{self.name}", daemon=True),
        ]
        self.stats.last_frame_monotonic = time.monotonic()
        for t in self._threads:
            t.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop grabbing, encode what is queued, release the source."""
        self._stop.set()
        deadline = time.monotonic() + timeout_s
        for t in self._threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))

    @property
    def alive(self) -> bool:
        return not self.stats.ended

    # The capture thread: grab, stamp, hand over.
    def _capture_loop(self) -> None:
        cap = self._cap
        period = 1.0 / self.fps
        t0 = time.monotonic()
        t0_ns = self._clock()
        k = 0  # paced sources: index of the next frame
        last_grab = 0.0
        try:
            while not self._stop.is_set():
                if self.paced and k == 0:
                    # The source streams from its first frame: opening a codec can be slow.
                    if not cap.grab():  # type: ignore[attr-defined]
                        self.stats.ended = "end of stream" if self.is_file else "stopped delivering (grab failed)"
                        return
                    t0, t0_ns = time.monotonic(), self._clock()
                if self.paced:
                    # A paced source is a camera that exposes frame k at t0 + k * period
                    # and holds the last few in its buffer, as a V4L2 driver does.
                    due = t0 + k * period
                    now = time.monotonic()
                    if k and now < due:
                        self._stop.wait(due - now)
                        continue
                    behind = int((now - due) / period) - self.cfg.buffer_frames
                    for _ in range(max(0, behind) if k else 0):
                        if not cap.grab():  # type: ignore[attr-defined]
                            self.stats.ended = "end of stream"
                            return
                        k += 1
                        self.stats.dropped += 1
                        self.stats.dropped_source += 1
                    if k and not cap.grab():  # type: ignore[attr-defined]
                        self.stats.ended = "end of stream" if self.is_file else "stopped delivering (grab failed)"
                        return
                    stamp = t0_ns + int(round(k * period * 1e9))
                    mono = t0 + k * period
                    k += 1
                else:
                    if not cap.grab():  # type: ignore[attr-defined]
                        self.stats.ended = "stopped delivering (grab failed)"
                        return
                    stamp = self._clock()
                    mono = time.monotonic()
                    # Devices report their real rate; streams often do not, so only devices count gaps.
                    if self.is_device and last_grab and (mono - last_grab) > 1.5 * period:
                        missed = max(0, int(round((mono - last_grab) / period)) - 1)
                        self.stats.dropped += missed
                        self.stats.dropped_source += missed
                    last_grab = mono
                ok, frame = cap.retrieve()  # type: ignore[attr-defined]
                if not ok or frame is None:
                    self.stats.ended = "stopped delivering (retrieve failed)"
                    return
                try:
                    self._queue.put_nowait((stamp, mono, frame))
                except queue.Full:
                    self.stats.dropped += 1
                    self.stats.dropped_queue += 1
        except cv2.error as e:
            self.stats.ended = f"stopped delivering ({e})"
        finally:
            if not self.stats.ended:
                self.stats.ended = "stopped"
            try:
                cap.release()  # type: ignore[attr-defined]
            finally:
                try:
                    self._queue.put(None, timeout=1.0)
                except queue.Full:  # the encoder has already gone
                    pass

    # The encode thread: resize, JPEG, sink.
    def _encode_loop(self, sink: FrameSink) -> None:
        params = [cv2.IMWRITE_JPEG_QUALITY, int(self.cfg.jpeg_quality)]
        while True:
            item = self._queue.get()
            if item is None:
                return
            stamp, grabbed, frame = item
            h, w = frame.shape[:2]
            if (w, h) != self.size:
                frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", frame, params)
            if not ok:
                self.stats.dropped += 1
                continue
            data = buf.tobytes()
            try:
                sink(self.name, stamp, data, self.size)
            except Exception as e:  # the log is closed or full: nothing more can be kept
                self.stats.ended = f"frame not written: {e}"
                self._stop.set()
                return
            st = self.stats
            st.frames += 1
            st.bytes += len(data)
            st.last_frame_monotonic = time.monotonic()
            st.recent.append(grabbed)
            if len(st.recent) > 256:
                del st.recent[:128]


def open_cameras(cfgs: list[CameraConfig]) -> list[Camera]:
    """Open every camera or none (a bad one releases those already open)."""
    names = [c.name for c in cfgs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise UsageError(f"--camera: name {sorted(dup)[0]!r} given twice")
    if not cfgs:
        raise UsageError("--camera: give at least one camera, e.g. --camera head=0")
    cams: list[Camera] = []
    try:
        for i, cfg in enumerate(cfgs):
            cams.append(Camera(cfg, view=i))
    except BaseException:
        for c in cams:
            c._cap.release()  # type: ignore[attr-defined]
        raise
    return cams
