"""Benchmark: `legnav record` with 3 cameras x 30 fps at 640x480, and `legnav ingest` speed.

Three 640x480 30 fps video files of one synthetic walk stand in for the cameras
(played at their own rate, so they pace like live cameras). Measured side by
side in one run:

* record: frames kept and dropped per camera over the whole duration, the
  recorder's CPU share (process CPU time / wall time, all threads), and the
  CPU the same frames cost just to decode (what any camera source costs), so
  the recorder's own share (resize + JPEG + log) is the difference;
* ingest: the same three files into one aligned 128x128 log, in video-seconds
  per wall-clock second, and the offsets it recovered against the truth.

    python bench/record.py            # 60 s, about 3 minutes in all
    python bench/record.py --seconds 10
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2

from legnav.recorder.cameras import CameraConfig, SyntheticWalk
from legnav.recorder.ingest import IngestConfig, ingest
from legnav.recorder.record import RecordConfig, record
from legnav.log import LogReader
from legnav.schemas import messages, topics

NAMES = ("head", "chest", "waist")
SIZE = (640, 480)
FPS = 30.0
STARTS_S = (0.0, 0.8, 1.9)  # where each camera's file starts in the walk (ingest truth)


def make_videos(folder: Path, seconds: float) -> list[Path]:
    walk = SyntheticWalk(0)
    paths = []
    for view, (name, start) in enumerate(zip(NAMES, STARTS_S)):
        path = folder / f"{name}.mp4"
        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, SIZE)
        for k in range(int(seconds * FPS) + int(3 * FPS)):  # 3 s spare: the files outlast the recording
            w.write(walk.render(start + k / FPS, view=view, size=SIZE))
        w.release()
        paths.append(path)
    return paths


def decode_cpu_s(paths: list[Path], frames: int) -> float:
    """CPU seconds to decode `frames` frames of each file (the cost of the camera itself)."""
    c0 = time.process_time()
    for p in paths:
        cap = cv2.VideoCapture(str(p))
        for _ in range(frames):
            if not cap.grab() or cap.retrieve()[1] is None:
                break
        cap.release()
    return time.process_time() - c0


def missing_in_log(path: Path) -> dict[str, int]:
    """Per camera, frames absent between its first and last stamp in the log (a
    paced source stamps frame k at t0 + k/fps, so every gap is a lost frame)."""
    out = {}
    with LogReader(path) as log:
        for name in NAMES:
            stamps = [messages.stamp_ns(msg) for _, msg in log.decoded([topics.image_topic(name)])]
            span = round((stamps[-1] - stamps[0]) / 1e9 * FPS) + 1
            out[name] = span - len(stamps)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="legnav-bench-record-") as tmp:
        folder = Path(tmp)
        t0 = time.monotonic()
        videos = make_videos(folder, args.seconds)
        print(f"made {len(videos)} videos in {time.monotonic() - t0:.1f} s", file=sys.stderr)

        cams = tuple(CameraConfig(n, str(p), fps=FPS, size=SIZE) for n, p in zip(NAMES, videos))
        rec = record(RecordConfig(folder / "rec.mcap", cams, step_period_s=1.0, duration_s=args.seconds, status=False))
        frames = {n: c["frames"] for n, c in rec.cameras.items()}
        missing = missing_in_log(folder / "rec.mcap")
        decode = decode_cpu_s(videos, int(max(frames.values())))

        ing = ingest(IngestConfig(tuple(videos), NAMES, folder / "ing.mcap", size=(128, 128), progress=False))
        truth = [s - STARTS_S[0] for s in STARTS_S]
        cores = os.cpu_count() or 1
        out = {
            "bench": "record",
            "cameras": len(NAMES),
            "fps": FPS,
            "size": f"{SIZE[0]}x{SIZE[1]}",
            "duration_s": round(rec.duration_s, 2),
            "frames": frames,
            "expected_frames_per_camera": int(args.seconds * FPS),
            "dropped": rec.dropped,
            "missing_in_log": missing,
            "recorder_cpu_share_one_core": round(rec.cpu_s / rec.duration_s, 3),
            "recorder_cpu_share_machine": round(rec.cpu_s / rec.duration_s / cores, 3),
            "decode_only_cpu_share_one_core": round(decode / rec.duration_s, 3),
            "recorder_cpu_over_decode_cpu": round(rec.cpu_s / decode, 2) if decode > 0 else None,
            "log_mib_per_s": round(rec.size_bytes / 2**20 / rec.duration_s, 2),
            "ingest_video_s": round(ing.video_s, 1),
            "ingest_video_s_per_s": round(ing.speed, 2),
            "ingest_offset_error_ms": [round(1000 * (e.offset_s - t), 2) for e, t in zip(ing.offsets, truth)],
            "cores": cores,
            "load_avg_1min_at_end": round(os.getloadavg()[0], 2),
        }
    print(json.dumps(out))
    return 0 if rec.dropped == 0 and not any(missing.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
