"""`legnav record`: video files stand in for live cameras (played at their own
rate, on their own threads), one of them dies mid-run, signals finalise the log,
and the live view streams into a real rerun recording."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from legnav.recorder.cameras import SyntheticWalk
from legnav.log import LogReader, read_steps
from legnav.schemas import LogKind, Role, messages, topics

SIZE = (160, 120)


def _video(path: Path, seconds: float, *, fps: float = 30.0, view: int = 0) -> Path:
    walk = SyntheticWalk(7)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, SIZE)
    for k in range(int(round(seconds * fps))):
        w.write(walk.render(k / fps, view=view, size=SIZE))
    w.release()
    return path


def _legnav(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "legnav", *args], capture_output=True, text=True, timeout=timeout)


def test_record_three_file_cameras_one_dies(tmp_path: Path) -> None:
    head = _video(tmp_path / "head.mp4", 4.0, view=0)
    chest = _video(tmp_path / "chest.mp4", 1.0, view=1)  # runs out after 1 s
    waist = _video(tmp_path / "waist.mp4", 4.0, view=2)
    out = tmp_path / "walk.mcap"
    r = _legnav(
        "record",
        "--camera",
        f"head={head}",
        "--camera",
        f"chest={chest}",
        "--camera",
        f"waist={waist}",
        "-o",
        str(out),
        "--size",
        "160x120",
        "--step-period",
        "0.5",
        "--duration",
        "2.5",
        "--mount",
        "head=1.65:20",
        "--mount",
        "waist=0.9",
        "--json",
        "--quiet",
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    cams = summary["cameras"]
    assert "camera chest stopped delivering" in r.stderr and "recording goes on" in r.stderr
    # Every frame of each file is either in the log or counted as dropped (the
    # machine may be loaded: a paced source loses a frame it could not grab in time).
    assert cams["chest"]["ended"] == "end of stream"
    assert cams["chest"]["frames"] + cams["chest"]["dropped"] == 30
    for name in ("head", "waist"):
        assert cams[name]["ended"] == ""
        assert 70 <= cams[name]["frames"] + cams[name]["dropped"] <= 77  # 30 fps for 2.5 s, paced like a camera
        assert cams[name]["frames"] >= 50  # most frames kept even on a loaded machine
    assert summary["steps"] == 5

    with LogReader(out) as log:
        assert not log.truncated
        meta = log.metadata
        assert meta is not None and meta.kind == LogKind.HUMAN
        assert [c.name for c in meta.rig] == ["head", "chest", "waist"]
        assert all(c.role == Role.HUMAN and (c.width, c.height) == SIZE for c in meta.rig)
        assert (meta.camera("head").height_m, meta.camera("head").pitch_deg) == (1.65, 20.0)  # type: ignore[union-attr]
        assert meta.camera("waist").height_m == 0.9  # type: ignore[union-attr]
        stamps: dict[str, list[int]] = {}
        for m, msg in log.decoded():
            cam = topics.camera_of(m.topic)
            if cam:
                stamps.setdefault(cam, []).append(messages.stamp_ns(msg))
                assert bytes(msg.data[:3]) == b"\xff\xd8\xff"
                assert m.log_time_ns >= messages.stamp_ns(msg)  # written after capture
    # One clock: every camera's frames sit on its 1/30 s grid, the gaps are the drops.
    for cam, ts in stamps.items():
        periods = np.diff(ts) / 1e9 * 30
        assert np.all(np.abs(periods - np.round(periods)) < 0.01), cam
        assert int(np.sum(np.round(periods) - 1)) == cams[cam]["dropped"], cam
    starts = [ts[0] for ts in stamps.values()]
    assert (max(starts) - min(starts)) / 1e9 < 0.1
    # The recording went on after chest died: later steps have head and waist only.
    steps = read_steps(out)
    assert len(steps) == 5
    assert set(steps[0].frames) == {"head", "chest", "waist"}
    assert set(steps[-1].frames) == {"head", "waist"}
    assert (stamps["head"][-1] - stamps["chest"][-1]) / 1e9 > 1.0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_finalises_the_log(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "walk.mcap"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "legnav",
            "record",
            "--camera",
            "head=synth:3",
            "--camera",
            "chest=synth:3",
            "--size",
            "64x48",
            "-o",
            str(out),
            "--step-period",
            "0.2",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not out.exists() or out.stat().st_size < 20_000):
            time.sleep(0.1)
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    if sig == signal.SIGINT:
        assert proc.returncode == 0, stderr
        assert "interrupted, log finalised" in stdout
    else:
        assert proc.returncode == 128 + signal.SIGTERM  # SystemExit from exit_on_signals, log closed
    with LogReader(out) as log:
        assert not log.truncated
        counts = log.message_counts()
    assert counts is not None and counts[topics.STEP] >= 1
    assert counts[topics.image_topic("head")] >= 5 and counts[topics.image_topic("chest")] >= 5


def test_live_view_streams_into_rerun(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from legnav.recorder.cameras import CameraConfig
    from legnav.recorder.record import RecordConfig, record

    out, rrd = tmp_path / "walk.mcap", tmp_path / "live.rrd"
    cams = tuple(CameraConfig(n, "synth:5", size=(64, 48)) for n in ("head", "chest"))
    summary = record(
        RecordConfig(out, cams, step_period_s=0.25, duration_s=1.0, view=str(rrd), view_hz=10, status=False)
    )
    assert summary.dropped == 0 and summary.steps == 4
    blobs: dict[str, int] = {}
    for chunk in RrdReader(rrd).stream().to_chunks():
        batch = chunk.to_record_batch()
        if "EncodedImage:blob" in batch.schema.names:
            blobs[chunk.entity_path] = blobs.get(chunk.entity_path, 0) + batch.num_rows
    assert set(blobs) == {"/camera/head", "/camera/chest"}
    for entity, n in blobs.items():
        assert 8 <= n <= 12, entity  # throttled to 10 Hz, while the log has every frame
    with LogReader(out) as log:
        counts = log.message_counts()
    assert counts is not None and counts[topics.image_topic("head")] >= 28


class _MjpegCamera:
    """An IP camera on 127.0.0.1: MJPEG over HTTP at 30 fps for `live_s`, then silent
    for `stall_s` with the connection open, then it hangs up."""

    def __init__(self, live_s: float, stall_s: float) -> None:
        import threading
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        walk = SyntheticWalk(9)

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - http.server's spelling
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                t0 = time.monotonic()
                k = 0
                while time.monotonic() - t0 < live_s:
                    ok, buf = cv2.imencode(".jpg", walk.render(k / 30, size=(64, 48)))
                    head = b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(buf)
                    self.wfile.write(head + buf.tobytes() + b"\r\n")
                    k += 1
                    time.sleep(max(0.0, t0 + k / 30 - time.monotonic()))
                time.sleep(stall_s)  # the camera freezes, the socket stays open

            def log_message(self, *args: object) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/video.mjpg"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_stream_camera_that_stalls_is_reported(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    from legnav.recorder.cameras import CameraConfig
    from legnav.recorder.record import RecordConfig, record

    ip = _MjpegCamera(live_s=1.0, stall_s=1.5)
    try:
        head = _video(tmp_path / "head.mp4", 5.0)
        cams = (CameraConfig("head", str(head), size=(64, 48)), CameraConfig("ip", ip.url, size=(64, 48)))
        out = tmp_path / "walk.mcap"
        summary = record(RecordConfig(out, cams, step_period_s=0.5, duration_s=3.5, stall_timeout_s=0.6, status=False))
    finally:
        ip.close()
    assert "camera ip: no frame for" in caplog.text  # reported while it hangs...
    assert "camera ip stopped delivering" in caplog.text  # ...and when it hangs up
    assert "camera head" not in caplog.text
    assert summary.cameras["ip"]["ended"].startswith("stopped delivering")
    assert 20 <= summary.cameras["ip"]["frames"] <= 34
    assert summary.cameras["head"]["frames"] + summary.cameras["head"]["dropped"] >= 100  # went on
    assert summary.steps == 7
    with LogReader(out) as log:
        ip_stamps = [messages.stamp_ns(msg) for _, msg in log.decoded([topics.image_topic("ip")])]
        head_stamps = [messages.stamp_ns(msg) for _, msg in log.decoded([topics.image_topic("head")])]
    assert (head_stamps[-1] - ip_stamps[-1]) / 1e9 > 1.5  # head kept recording after ip froze


def test_bad_input_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from legnav.cli import main

    not_video = tmp_path / "notes.txt"
    not_video.write_text("hello")
    cases = [
        (["--camera", f"head={not_video}"], "--camera head="),
        (["--camera", "head"], "expected NAME=SOURCE"),
        (["--camera", "he ad=synth:1"], "letters, digits"),
        (["--camera", "head=synth:1", "--camera", "head=synth:2"], "given twice"),
        (["--camera", "head=synth:1", "--size", "640by480"], "--size"),
        (["--camera", "head=synth:1", "--mount", "chest=1.2"], "--mount chest"),
        (["--camera", "head=synth:1", "--view", "here"], "--view"),
    ]
    for args, needle in cases:
        code = main(["record", *args, "-o", str(tmp_path / "x.mcap"), "--duration", "0.5", "--quiet"])
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        assert needle in err and err.startswith("legnav: error:"), (args, err)
        assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.mcap").exists()  # nothing was created for a bad rig


def test_one_video_as_two_cameras_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """One file under two names, a byte-identical copy, or a re-encoding (the same first picture)."""
    import shutil

    from legnav.cli import main

    v1 = _video(tmp_path / "v1.mp4", 1.0)
    copy = tmp_path / "copy.mp4"
    shutil.copyfile(v1, copy)
    again = tmp_path / "again.avi"  # the same frames, other bytes
    cap, w = cv2.VideoCapture(str(v1)), cv2.VideoWriter(str(again), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, SIZE)
    while (got := cap.read())[0]:
        w.write(got[1])
    cap.release()
    w.release()
    other = _video(tmp_path / "other.mp4", 1.0, view=1)
    out = tmp_path / "x.mcap"
    for second, needle in ((v1, "given for two cameras"), (copy, "byte-identical"), (again, "the same picture")):
        code = main(["record", "--camera", f"a={v1}", "--camera", f"b={second}", "-o", str(out), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and needle in err and str(second) in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    # two views of one walk are two cameras
    code = main(["record", "--camera", f"a={v1}", "--camera", f"b={other}", "-o", str(out), "--quiet"])
    assert code == 0 and out.exists()


def test_help_shows_an_example() -> None:
    for cmd in ("record", "ingest"):
        r = _legnav(cmd, "--help")
        assert r.returncode == 0 and f"legnav {cmd} " in r.stdout.split("Example:")[1]
