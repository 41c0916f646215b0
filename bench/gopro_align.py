"""Benchmark: alignment by the cameras' gyros against alignment by the pictures' motion, on real
GoPro clips (tests/recorder/fixtures/gopro), and the ingest's throughput before and after.

Error in frames on clips with known offsets. Each case is a reference clip and a second view of
the same walk: the second clip's frames cropped (the centre 60 %, as another camera's view would
differ), started `m` frames later (its first m frames and the gyro samples before them dropped,
its clock restarted at its new first frame), so the true offset is known to the sample. Cases:
the HERO5 clip against itself cropped and shifted, the MAX clip likewise, and the HERO5 clip
against the second fixture clip (the centre 640x400 of the source, cut 3.003 s later and
re-encoded) shifted the same way. Both methods get the same clips (`estimate_gyro_offset`,
`estimate_offset` of recorder/align.py).

Throughput: `ingest()` of the two HERO5 clips (12 video-seconds), in video-seconds per wall-clock
second and per CPU-second of the process (all threads; steadier than wall time on a shared
machine), medians of --repeat runs after a warm-up: before (the tree of --before-commit, exported
with `git archive`), after (telemetry read, IMU written, aligned by gyro) and after without
telemetry, each in a child process, on this machine in one run.

    python bench/gopro_align.py
    python bench/gopro_align.py --before-commit 93dc303 --repeat 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from legnav.recorder.align import (
    AlignConfig,
    GyroSignal,
    MotionMeter,
    MotionSignal,
    estimate_gyro_offset,
    estimate_offset,
    is_weak,
)
from legnav.recorder.telemetry import read_telemetry

ROOT = Path(__file__).resolve().parents[1]
GOPRO = ROOT / "tests" / "recorder" / "fixtures" / "gopro"
FPS = 30000 / 1001
SHIFTS = (0, 7, 15, 23, 31, 45)  # frames the second view starts later


def _frames(path: Path) -> tuple[list[np.ndarray], np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames, times = [], []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
        times.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0)
    cap.release()
    return frames, np.asarray(times)


def _crop(frame: np.ndarray, share: float = 0.6) -> np.ndarray:
    h, w = frame.shape[:2]
    ch, cw = int(h * share), int(w * share)
    return frame[(h - ch) // 2 : (h - ch) // 2 + ch, (w - cw) // 2 : (w - cw) // 2 + cw]


def _motion(frames: list[np.ndarray], times: np.ndarray) -> MotionSignal:
    meter = MotionMeter()
    for f, t in zip(frames, times):
        meter.add(f, float(t))
    return meter.signal()


def _clip(path: Path) -> dict[str, Any]:
    frames, times = _frames(path)
    tel, why = read_telemetry(path, float(times[-1]))
    assert tel is not None, f"{path}: {why}"
    return {"frames": frames, "times": times, "gyro": GyroSignal(tel.gyro_times_s, tel.gyro_rad_s)}


def _later(clip: dict[str, Any], m: int, crop: bool) -> dict[str, Any]:
    """The clip as a camera that started m frames later would have it (and, cropped, another view)."""
    t0 = float(clip["times"][m])
    frames = [(_crop(f) if crop else f) for f in clip["frames"][m:]]
    g = clip["gyro"]
    keep = g.times_s >= t0 - 1e-9
    return {
        "frames": frames,
        "times": clip["times"][m:] - t0,
        "gyro": GyroSignal(g.times_s[keep] - t0, g.rad_s[keep]),
    }


def accuracy() -> list[dict[str, Any]]:
    karma_a, karma_b, max_a = (_clip(GOPRO / n) for n in ("karma_a.mov", "karma_b_crop.mov", "max_a.mov"))
    cfg = AlignConfig()
    rows = []
    cases = [
        ("HERO5 clip vs itself, centre 60 %", karma_a, karma_a, 0.0, True),
        ("MAX clip vs itself, centre 60 %", max_a, max_a, 0.0, True),
        ("HERO5 clip vs the 640x400 re-encoded clip (+3.003 s)", karma_a, karma_b, 3.003, False),
    ]
    for label, ref, src, base, crop in cases:
        ref_motion = _motion(ref["frames"], ref["times"])
        for m in SHIFTS:
            other = _later(src, m, crop)
            truth = base + float(src["times"][m])
            gyro = estimate_gyro_offset(ref["gyro"], other["gyro"], cfg)
            t = time.perf_counter()
            motion_sig = _motion(other["frames"], other["times"])
            motion = estimate_offset(ref_motion, motion_sig, cfg)
            rows.append(
                {
                    "case": label,
                    "shift_frames": m,
                    "truth_s": round(truth, 5),
                    "gyro_error_frames": round((gyro.offset_s - truth) * FPS, 3),
                    "gyro_confidence": round(gyro.confidence, 3),
                    "gyro_weak": is_weak(gyro, cfg),
                    "motion_error_frames": round((motion.offset_s - truth) * FPS, 3),
                    "motion_confidence": round(motion.confidence, 3),
                    "motion_margin": round(motion.margin, 3),
                    "motion_weak": is_weak(motion, cfg),
                    "motion_s": round(time.perf_counter() - t, 3),
                }
            )
    return rows


#: Run in a child process against one tree: `ingest()` of the two HERO5 clips, a warm-up and then
#: REPEAT timed runs, each as (video s, wall s, process CPU s: every thread).
_RUNNER = """
import json, sys, tempfile, time
from pathlib import Path
from legnav.recorder.ingest import IngestConfig, ingest
videos, repeat, kw = json.loads(sys.argv[1]), int(sys.argv[2]), json.loads(sys.argv[3])
tmp = Path(tempfile.mkdtemp(prefix="legnav-bench-"))
rows = []
for k in range(repeat + 1):
    c0, w0 = time.process_time(), time.perf_counter()
    cfg = IngestConfig(tuple(Path(v) for v in videos), ("head", "chest"), tmp / f"o{k}.mcap", progress=False, **kw)
    r = ingest(cfg)
    if k:
        rows.append((r.video_s, time.perf_counter() - w0, time.process_time() - c0))
print(json.dumps(rows))
"""


def _ingest_runs(pythonpath: str | None, repeat: int, kw: dict[str, Any]) -> dict[str, Any]:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    videos = json.dumps([str(GOPRO / "karma_a.mov"), str(GOPRO / "karma_b_crop.mov")])
    run = subprocess.run(
        [sys.executable, "-c", _RUNNER, videos, str(repeat), json.dumps(kw)], capture_output=True, text=True, env=env
    )
    if run.returncode != 0:
        raise SystemExit(f"ingest failed ({pythonpath or 'this tree'}): {run.stderr.strip()[-500:]}")
    rows = json.loads(run.stdout.strip().splitlines()[-1])
    return {
        "video_s_per_s_wall": round(statistics.median(v / w for v, w, _ in rows), 2),
        "video_s_per_cpu_s": round(statistics.median(v / c for v, _, c in rows), 2),
        "wall_runs": [round(v / w, 2) for v, w, _ in rows],
    }


def throughput(before_commit: str, repeat: int) -> dict[str, Any]:
    """The same ingest in the tree of `before_commit` and in this one (with and without telemetry)."""
    with tempfile.TemporaryDirectory(prefix="legnav-bench-") as tmp:
        before = Path(tmp) / "before"
        (before / "legnav").mkdir(parents=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", before_commit], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(before / "legnav")], input=archive.stdout, check=True)
        return {
            "before": _ingest_runs(str(before), repeat, {}),
            "after": _ingest_runs(None, repeat, {}),
            "after_no_telemetry": _ingest_runs(None, repeat, {"telemetry": False}),
        }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--before-commit", default="93dc303", help="the tree to measure as before (default 93dc303)")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    rows = accuracy()
    for r in rows:
        print(json.dumps(r))
    for method in ("gyro", "motion"):
        errs = [abs(r[f"{method}_error_frames"]) for r in rows]
        weak = sum(r[f"{method}_weak"] for r in rows)
        print(
            json.dumps(
                {
                    "method": method,
                    "cases": len(rows),
                    "median_abs_error_frames": round(statistics.median(errs), 3),
                    "max_abs_error_frames": round(max(errs), 3),
                    "within_0.2_frame": sum(e < 0.2 for e in errs),
                    "called_weak": weak,
                }
            )
        )
    tp = throughput(args.before_commit, args.repeat)
    print(json.dumps({"throughput_video_s_per_s": tp, "load_avg_1min": round(os.getloadavg()[0], 2)}))


if __name__ == "__main__":
    main()
