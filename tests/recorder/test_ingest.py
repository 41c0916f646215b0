"""`legnav ingest`: videos at 30, 29.97 and 60 fps and different sizes, cut at known
offsets from one continuous walk (rendered by the simulator, or a synthetic
panorama walk), come back as one log with the offsets recovered within a frame."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from legnav.cli import main
from legnav.recorder.cameras import SyntheticWalk
from legnav.recorder.align import mp4_creation_time
from legnav.recorder.ingest import IngestConfig, ingest
from legnav.log import LogReader, read_steps
from legnav.schemas import LogKind, messages, topics

NAMES = ("head", "chest", "waist")
FRAME_30 = 1 / 30


def _write_video(
    path: Path,
    fps: float,
    size: tuple[int, int],
    start_s: float,
    seconds: float,
    frame_at: Callable[[float], np.ndarray],
) -> Path:
    """Frames of the walk from world time `start_s`, at `fps`, resized to `size`."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    assert w.isOpened()
    for k in range(int(seconds * fps)):
        img = frame_at(start_s + k / fps)
        if img.shape[1::-1] != size:
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        w.write(img)
    w.release()
    return path


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


# -- a continuous walk in the simulator ------------------------------------------


def _sim_world():
    sim = pytest.importorskip("legnav.sim")
    if not hasattr(sim, "make_world"):
        pytest.skip("legnav.sim has no make_world yet")
    return sim.make_world("navworld", seed=0, image_size=128)


def _lattice_walk(world, seed: int, seconds: float) -> tuple[np.ndarray, list]:
    """A random walk over free lattice states, each held 0.3-0.8 s: (start times, states)."""
    from legnav.schemas import Action

    rng = np.random.default_rng(seed)
    free = world.states()
    state = free[int(rng.integers(len(free)))]
    times, states, t = [], [], 0.0
    while t < seconds:
        times.append(t)
        states.append(state)
        t += rng.uniform(0.3, 0.8)
        for _ in range(10):
            nxt, blocked = world.move(state, Action(int(rng.choice([0, 0, 0, 1, 2, 3]))))
            if not blocked:
                state = nxt
                break
    return np.asarray(times), states


def test_sim_walk_three_rates_and_sizes_offsets_within_one_frame(tmp_path: Path, capsys) -> None:
    world = _sim_world()
    times, states = _lattice_walk(world, seed=1, seconds=16.0)

    def index_at(t: float) -> int:
        return int(np.searchsorted(times, t, side="right")) - 1

    def frame(cam: str) -> Callable[[float], np.ndarray]:
        return lambda t: cv2.cvtColor(np.ascontiguousarray(world.render(states[index_at(t)], cam)), cv2.COLOR_RGB2BGR)

    # (camera, fps, size, world time of its first frame, length)
    cut = [
        ("head", 30.0, (128, 128), 0.0, 14.0),
        ("chest", 30000 / 1001, (160, 120), 1.37, 13.0),
        ("waist", 60.0, (96, 96), 2.51, 12.0),
    ]
    videos = [_write_video(tmp_path / f"{c}.mp4", fps, size, t0, n, frame(c)) for c, fps, size, t0, n in cut]
    out = tmp_path / "walk.mcap"
    code, stdout, err = _run(
        capsys,
        "ingest",
        *map(str, videos),
        "--names",
        ",".join(NAMES),
        "-o",
        str(out),
        "--size",
        "128x128",
        "--step-period",
        "0.5",
        "--mount",
        "head=1.6:25",
        "--json",
        "--quiet",
    )
    assert code == 0, err
    result = json.loads(stdout)
    for cam, (_, _, _, t0, _) in zip(result["cameras"], cut):
        assert abs(cam["offset_s"] - t0) < FRAME_30, cam
        assert cam["method"] in ("reference", "motion")
    assert [c["source_size"] for c in result["cameras"]] == ["128x128", "160x120", "96x96"]
    assert [c["fps"] for c in result["cameras"]] == [30.0, 29.97, 60.0]

    # Each step shows the same walk state from all three cameras: the log is aligned.
    renders = {
        c: [
            cv2.resize(cv2.cvtColor(np.ascontiguousarray(world.render(s, c)), cv2.COLOR_RGB2BGR), (128, 128)).astype(
                np.float32
            )
            for s in states
        ]
        for c in NAMES
    }
    steps = read_steps(out)
    lo = result["window_s"][0]
    assert len(steps) == result["steps"] >= 20
    checked = agree = 0
    for s in steps:
        t_world = lo + s.index * 0.5  # the head video starts at world time 0
        k = index_at(t_world)
        if min(abs(t_world - times[k]), abs(t_world - (times[k + 1] if k + 1 < len(times) else 1e9))) < 0.08:
            continue  # too close to a move to say which state a frame shows
        assert set(s.frames) == set(NAMES)
        seen = []
        for c in NAMES:
            img = cv2.imdecode(np.frombuffer(s.frames[c].data, np.uint8), cv2.IMREAD_COLOR).astype(np.float32)
            if c == "chest":  # 160x120 stored as a centre crop: compare like with like
                ref = [cv2.resize(cv2.resize(r, (160, 120))[:, 20:140], (128, 128)) for r in renders[c]]
            else:
                ref = renders[c]
            seen.append(int(np.argmin([np.mean(np.abs(img - r)) for r in ref])))
        checked += 1
        agree += all(states[i] == states[k] for i in seen)
    assert checked >= 15 and agree == checked

    with LogReader(out) as log:
        meta = log.metadata
    assert meta is not None and meta.kind == LogKind.HUMAN and meta.cameras() == list(NAMES)
    assert meta.camera("head").height_m == 1.6 and meta.camera("chest").width == 128  # type: ignore[union-attr]
    alignment = json.loads(meta.extra["alignment"])
    assert [a["method"] for a in alignment] == [c["method"] for c in result["cameras"]]


# -- a synthetic walk: no simulator needed ---------------------------------------------


def test_synthetic_walk_offsets_sizes_and_rate_cap(tmp_path: Path) -> None:
    walk = SyntheticWalk(11)
    cut = [(30.0, (192, 144), 0.0, 12.0), (30000 / 1001, (160, 90), 1.37, 10.0), (60.0, (128, 96), -0.81, 11.0)]
    videos = tuple(
        _write_video(
            tmp_path / f"{n}.mp4", fps, size, 5.0 + t0, dur, lambda t, v=v, s=size: walk.render(t, view=v, size=s)
        )
        for v, (n, (fps, size, t0, dur)) in enumerate(zip(NAMES, cut))
    )
    out = tmp_path / "walk.mcap"
    r = ingest(IngestConfig(videos, NAMES, out, size=(64, 64), max_fps=15.0, step_period_s=1.0, progress=False))
    for est, (_, _, t0, _) in zip(r.offsets, cut):
        assert abs(est.offset_s - t0) < FRAME_30, est
    assert r.offsets[1].confidence > 0.5 and r.offsets[2].confidence > 0.5
    assert r.window_s[0] == pytest.approx(1.37, abs=0.05) and r.window_s[1] == pytest.approx(
        11.0 - 0.81, abs=0.1
    )  # kept frames only
    assert r.speed > 1.0
    with LogReader(out) as log:
        stamps: dict[str, list[int]] = {}
        for m, msg in log.decoded():
            if (cam := topics.camera_of(m.topic)) is not None:
                stamps.setdefault(cam, []).append(messages.stamp_ns(msg))
                assert m.log_time_ns == messages.stamp_ns(msg)
                img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
                assert img.shape == (64, 64, 3)
    for cam, ts in stamps.items():
        rate = (len(ts) - 1) / ((ts[-1] - ts[0]) / 1e9)
        assert 14.0 <= rate <= 15.5, (cam, rate)  # --fps 15 caps 30 and 60 fps alike
        assert ts == sorted(ts)
    steps = read_steps(out)
    assert len(steps) == r.steps and all(set(s.frames) == set(NAMES) for s in steps)


# -- weak signal, manual offsets, creation times, errors ---------------------------------------


def _still_video(path: Path, seconds: float, fps: float, seed: int) -> Path:
    img = cv2.resize(np.random.default_rng(seed).integers(0, 255, (12, 16, 3), dtype=np.uint8), (160, 120))
    return _write_video(path, fps, (160, 120), 0.0, seconds, lambda t: img)


def test_weak_signal_falls_back_to_creation_times(tmp_path: Path, caplog, capsys) -> None:
    base = 1_750_000_000.0
    starts, lengths, fps = (0.0, 2.0, -1.5), (8.0, 7.0, 9.0), (30.0, 30.0, 60.0)
    videos = []
    for i, (t0, n, f) in enumerate(zip(starts, lengths, fps)):
        p = _still_video(tmp_path / f"{NAMES[i]}.mp4", n, f, seed=i)
        duration = (int(n * f) - 1) / f
        os.utime(p, (base + t0 + duration, base + t0 + duration))  # a camera closes its file at the end
        videos.append(p)
    out = tmp_path / "still.mcap"
    r = ingest(IngestConfig(tuple(videos), NAMES, out, progress=False, force=True))
    assert [e.method for e in r.offsets] == ["reference", "creation_time", "creation_time"]
    for est, t0 in zip(r.offsets, starts):
        assert est.offset_s == pytest.approx(t0, abs=1e-3)
    assert "motion signal weak" in caplog.text and "creation times" in caplog.text
    with LogReader(out) as log:
        first = min(m.log_time_ns for m in log.messages())
    assert first == pytest.approx((base + 2.0) * 1e9, abs=2e7)  # stamps on the cameras' clock
    # the files' modification times cannot place a video within a frame: refused unless forced
    out = tmp_path / "refused.mcap"
    capsys.readouterr()  # (what went before, through another test's handler)
    code, _, err = _run(capsys, "ingest", *map(str, videos), "--names", ",".join(NAMES), "-o", str(out), "--quiet")
    assert code == 2 and "chest.mp4: no confident offset" in err and "modification times" in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_manual_offsets_override(tmp_path: Path, capsys) -> None:
    walk = SyntheticWalk(2)
    videos = [
        _write_video(
            tmp_path / f"{n}.mp4", 30.0, (96, 72), 3.0, 6.0, lambda t, v=v: walk.render(t, view=v, size=(96, 72))
        )
        for v, n in enumerate(NAMES[:2])
    ]
    out = tmp_path / "walk.mcap"
    code, stdout, err = _run(
        capsys,
        "ingest",
        *map(str, videos),
        "--names",
        "head,chest",
        "-o",
        str(out),
        "--offsets",
        "0,0.5",
        "--json",
        "--quiet",
    )
    assert code == 0, err
    result = json.loads(stdout)
    assert [c["method"] for c in result["cameras"]] == ["manual", "manual"]
    assert [c["offset_s"] for c in result["cameras"]] == [0.0, 0.5]
    assert result["window_s"] == pytest.approx([0.5, 6.0 - 1 / 30], abs=1e-3)
    with LogReader(out) as log:
        first = {}
        for m, msg in log.decoded():
            cam = topics.camera_of(m.topic)
            if cam and cam not in first:
                first[cam] = messages.stamp_ns(msg)
    # head's frame 15 (0.5 s in) and chest's frame 0 share the window's first instant.
    assert abs(first["head"] - first["chest"]) < 1e6


def test_mp4_creation_time_is_read_from_the_header(tmp_path: Path) -> None:
    p = _still_video(tmp_path / "gopro.mp4", 1.0, 30.0, seed=0)
    data = bytearray(p.read_bytes())
    i = data.find(b"mvhd")
    assert i > 0
    version = data[i + 4]
    unix = 1_700_000_123
    if version == 0:
        data[i + 8 : i + 12] = struct.pack(">I", unix + 2_082_844_800)
    else:
        data[i + 8 : i + 16] = struct.pack(">Q", unix + 2_082_844_800)
    p.write_bytes(bytes(data))
    assert mp4_creation_time(p) == float(unix)
    assert mp4_creation_time(_still_video(tmp_path / "plain.mp4", 0.5, 30.0, seed=1)) is None  # 0 = not set


def test_bad_input_is_one_line(tmp_path: Path, capsys) -> None:
    walk = SyntheticWalk(0)
    a = _write_video(tmp_path / "a.mp4", 30.0, (64, 48), 0.0, 2.0, lambda t: walk.render(t, size=(64, 48)))
    b = _write_video(tmp_path / "b.mp4", 30.0, (64, 48), 0.0, 2.0, lambda t: walk.render(t, view=1, size=(64, 48)))
    text = tmp_path / "notes.mp4"
    text.write_text("not a video")
    o = str(tmp_path / "x.mcap")
    cases = [
        (["ingest", str(a), str(b), "--names", "head", "-o", o], "1 names for 2 videos"),
        (["ingest", str(a), str(text), "--names", "head,chest", "-o", o], "notes.mp4: a text file, not a video"),
        (["ingest", str(a), str(tmp_path / "gone.mp4"), "--names", "head,chest", "-o", o], "gone.mp4: no such video"),
        (["ingest", str(a), str(b), "--names", "head,chest", "-o", o, "--offsets", "0,x"], "--offsets"),
        (["ingest", str(a), str(b), "--names", "head,chest", "-o", o, "--offsets", "0,100"], "share 0.00 s"),
        (["ingest", str(a), str(b), "--names", "head,head", "-o", o], "its own name"),
        (["ingest", str(a), str(b), "--names", "head,chest", "-o", o, "--size", "0x5"], "--size"),
    ]
    for args, needle in cases:
        code, _, err = _run(capsys, *args, "--quiet")
        assert code == 2, (args, err)
        assert needle in err and err.startswith("legnav: error:"), (args, err)
        assert len(err.strip().splitlines()) == 1, err
    assert not Path(o).exists()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed (apt-get install -y ffmpeg)")
def test_gopro_like_h264_and_hevc_with_creation_time(tmp_path: Path) -> None:
    """What GoPros write: H.264 or HEVC in MP4 with `creation_time` in the header."""
    walk = SyntheticWalk(4)
    made = []
    for v, (name, codec, start, created) in enumerate(
        [("head", "libx264", 0.0, "2024-05-01T10:00:00Z"), ("chest", "libx265", 1.23, "2024-05-01T10:00:01Z")]
    ):
        src = _write_video(
            tmp_path / f"{name}.avi",
            60.0,
            (320, 180),
            start,
            8.0,
            lambda t, v=v: walk.render(t, view=v, size=(320, 180)),
        )
        dst = tmp_path / f"{name}.MP4"
        subprocess.run(
            [
                "ffmpeg",
                "-loglevel",
                "error",
                "-y",
                "-i",
                str(src),
                "-c:v",
                codec,
                "-pix_fmt",
                "yuv420p",
                "-metadata",
                f"creation_time={created}",
                str(dst),
            ],
            check=True,
            timeout=300,
        )
        made.append(dst)
    assert mp4_creation_time(made[0]) == 1714557600.0 and mp4_creation_time(made[1]) == 1714557601.0
    r = ingest(IngestConfig(tuple(made), ("head", "chest"), tmp_path / "gp.mcap", progress=False))
    assert r.offsets[1].method == "motion" and abs(r.offsets[1].offset_s - 1.23) < 1 / 60
    with LogReader(tmp_path / "gp.mcap") as log:
        first = min(m.log_time_ns for m in log.messages())
    assert abs(first / 1e9 - (1714557600.0 + r.window_s[0])) < 1e-3  # stamps on the head camera's clock
