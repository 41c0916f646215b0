"""`legnav ingest` on real GoPro clips (tests/recorder/fixtures/gopro, cut from two cameras' files):
the cameras' own telemetry lands in the log as Imu and NavSatFix, two views of one walk align by
their gyros within a fifth of a frame, and files that cannot be one session are refused."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from legnav.cli import main
from legnav.log import LogReader
from legnav.recorder.align import GyroSignal, estimate_gyro_offset, relative_rotation, rotation_angle_deg
from legnav.recorder.ingest import IngestConfig, ingest
from legnav.recorder.telemetry import TrackTiming, payload_times, read_telemetry, track_start_s
from legnav.schemas import messages, topics

pytest.importorskip("telemetry_parser", reason="telemetry-parser has wheels for CPython 3.10-3.12 only")

GOPRO = Path(__file__).parent / "fixtures" / "gopro"
KARMA_A, KARMA_B, MAX_A, MAX_SHORT = (
    GOPRO / n for n in ("karma_a.mov", "karma_b_crop.mov", "max_a.mov", "max_short_gpmd.mov")
)
FPS = 30000 / 1001


def _frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, f = cap.read()
        if not ok:
            return out
        out.append(f)


def _offset_by_shared_frames(a: Path, b: Path) -> float:
    """The offset (s) of b to a that their pictures give: b is the centre 640x400 of the 854x480
    source, a the whole source scaled to 428x240."""
    fa, fb = _frames(a), _frames(b)
    h, w = fa[0].shape[:2]
    cw, ch = round(w * 640 / 854), round(h * 400 / 480)
    x, y = (w - cw) // 2, (h - ch) // 2

    def small(img: np.ndarray) -> np.ndarray:
        return cv2.cvtColor(cv2.resize(img, (160, 100), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY).astype(float)

    crops = [small(f[y : y + ch, x : x + cw]) for f in fa]
    lags = []
    for j in range(0, 60, 6):  # each of b's frames against every frame of a: its lag in frames
        target = small(fb[j])
        lags.append(int(np.argmin([np.mean(np.abs(c - target)) for c in crops])) - j)
    values, counts = np.unique(lags, return_counts=True)
    assert counts.max() >= 0.8 * len(lags), lags  # the frames agree on one lag
    return float(values[np.argmax(counts)]) / FPS


def test_fixtures_telemetry_is_read_in_the_camera_frame_on_the_video_clock() -> None:
    a, why = read_telemetry(KARMA_A, 6.0)
    assert a is not None, why
    assert a.firmware == "HD5.02.02.00.00"  # a HERO5 Black's
    assert 390 < a.gyro_rate_hz < 405 and 190 < a.accel_rate_hz < 215
    assert track_start_s(KARMA_A, b"gpmd") == pytest.approx(1.001)  # the payload before the cut
    assert a.gyro_times_s[0] == pytest.approx(-1.001) and a.gyro_times_s[-1] > 5.9
    g = np.linalg.norm(a.accel_m_s2, axis=1)
    assert 8.0 < float(np.median(g)) < 11.5  # gravity, in m/s^2
    m, why = read_telemetry(MAX_A, 6.0)
    assert m is not None and m.model == "GoPro Max" and m.firmware.startswith("H19")
    assert m.gps is not None and len(m.gps.times_s) > 80
    assert 33.0 < float(np.median(m.gps.lat_deg)) < 33.3 and -117.4 < float(np.median(m.gps.lon_deg)) < -117.2


def test_samples_are_spread_over_their_own_payload_and_the_last_keeps_the_rate() -> None:
    """A HERO5's last payload holds 28 gyro samples, but its sample-table entry a whole 1.001 s."""
    groups = [{"Gyroscope": {"Data": [0] * n}} for n in (392, 399, 28)]
    timing = TrackTiming(0.0, np.array([0.0, 1.001, 2.002]), np.array([1.001, 1.001, 1.001]))
    parsed = np.linspace(0.0, 3.0, 819)  # the parser's: one rate over the whole track
    t = payload_times(parsed, groups, "Gyroscope", timing)
    assert t[392] == pytest.approx(1.001) and t[391] == pytest.approx(1.001 * 391 / 392)
    assert t[-1] - t[392 + 399] == pytest.approx(27 / 399 * 1.001, rel=0.02)  # ~68 ms, not ~1 s
    assert np.array_equal(payload_times(parsed[:-1], groups, "Gyroscope", timing), parsed[:-1])  # no match: as parsed


def _rotation(axis: tuple[float, float, float], deg: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def test_a_rotated_shifted_camera_gives_its_offset_and_rotation_from_the_gyro() -> None:
    """A second camera on the rig, mounted turned 35 deg and started 1.2345 s later (not a whole
    sample): the gyro's magnitude gives the offset, Kabsch on the aligned vectors the rotation."""
    tel, _ = read_telemetry(KARMA_A, 6.0)
    assert tel is not None
    ref = GyroSignal(tel.gyro_times_s, tel.gyro_rad_s)
    r_true = _rotation((0.3, -1.0, 0.4), 35.0)
    keep = tel.gyro_times_s >= 0.5
    # the same motion seen in b's frame (ref = R @ b), on b's clock that starts 1.2345 s later
    other = GyroSignal(tel.gyro_times_s[keep] - 1.2345, tel.gyro_rad_s[keep] @ r_true)
    est = estimate_gyro_offset(ref, other)
    assert est.method == "gyro" and est.confidence > 0.85  # (resampled at another phase: the vibration differs)
    assert abs(est.offset_s - 1.2345) < 0.001
    r = relative_rotation(ref, other, est.offset_s)
    assert rotation_angle_deg(r @ r_true.T) < 1.0
    assert abs(rotation_angle_deg(r) - 35.0) < 1.0


def test_two_views_of_one_walk_align_by_gyro_within_a_fifth_of_a_frame(tmp_path: Path, capsys) -> None:
    truth = _offset_by_shared_frames(KARMA_A, KARMA_B)
    assert truth == pytest.approx(3.003, abs=0.5 / FPS)
    out = tmp_path / "walk.mcap"
    code = main(["ingest", str(KARMA_A), str(KARMA_B), "--names", "head,chest", "-o", str(out), "--json", "--quiet"])
    std = capsys.readouterr()
    assert code == 0, std.err
    result = json.loads(std.out)
    chest = result["cameras"][1]
    assert chest["method"] == "gyro" and chest["confidence"] > 0.9
    assert abs(chest["offset_s"] - truth) * FPS < 0.2
    assert chest["rotation_to_first"]["angle_deg"] < 2.0  # one camera's two views: no rotation
    assert chest["telemetry"]["gyro_rate_hz"] > 390
    # the pictures alone do not align the cropped view: the gyro is what did
    pictures = ingest(
        IngestConfig(
            (KARMA_A, KARMA_B), ("head", "chest"), tmp_path / "p.mcap", progress=False, telemetry=False, force=True
        )
    )
    assert pictures.offsets[1].method != "gyro"
    # the IMU, read back by legnav's reader and by mcap's own with its ROS 2 decoder
    with LogReader(out) as log:
        types = log.topics()
        assert types[topics.imu_topic("head")] == topics.IMU_TYPE == types[topics.imu_topic("chest")]
        stamps = [messages.stamp_ns(msg) for m, msg in log.decoded([topics.imu_topic("chest")])]
        meta = log.metadata_records["legnav"]
    assert len(stamps) > 380 * (result["window_s"][1] - result["window_s"][0])
    assert np.all(np.diff(stamps) > 0)
    first_frame = None
    seen: dict[str, int] = {}
    with open(out, "rb") as f:
        for _schema, channel, message, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == topics.image_topic("head") and first_frame is None:
                first_frame = message.log_time
            if channel.topic == topics.imu_topic("head"):
                assert decoded.header.frame_id == "head" and decoded.orientation_covariance[0] == -1.0
                assert abs(decoded.angular_velocity.x) < 20 and abs(decoded.linear_acceleration.z) < 60
    assert seen[topics.imu_topic("chest")] == len(stamps) and abs(seen[topics.imu_topic("head")] - len(stamps)) < 10
    assert first_frame is not None and stamps[0] >= first_frame - 1e7  # the IMU of the shared window only
    telemetry = json.loads(meta["telemetry"])
    assert telemetry["head"]["firmware"] == "HD5.02.02.00.00"
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    rates = {t["topic"]: t["rate_hz"] for t in info["topics"]}
    assert 390 < rates[topics.imu_topic("chest")] < 405 and 29 < rates[topics.image_topic("chest")] < 31


def test_two_cameras_files_are_refused_as_one_session(tmp_path: Path, capsys) -> None:
    out = tmp_path / "two.mcap"
    code = main(["ingest", str(MAX_A), str(KARMA_A), "--names", "head,chest", "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "max_a.mov and" in err and "karma_a.mov cannot be one session" in err and "days apart" in err
    assert not out.exists()
    # --offsets says otherwise
    assert (
        main(
            ["ingest", str(MAX_A), str(KARMA_A), "--names", "head,chest", "-o", str(out), "--quiet", "--offsets", "0,0"]
        )
        == 0
    )


def test_one_video_twice_is_refused(tmp_path: Path, capsys) -> None:
    copy = tmp_path / "copy.mov"
    shutil.copyfile(KARMA_A, copy)
    o = str(tmp_path / "x.mcap")
    assert main(["ingest", str(KARMA_A), str(copy), "--names", "a,b", "-o", o, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "byte-identical" in err and "copy.mov" in err and len(err.strip().splitlines()) == 1
    # the same walk, re-encoded: other bytes, the same first picture
    assert main(["ingest", str(MAX_A), str(MAX_SHORT), "--names", "a,b", "-o", o, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "start with the same picture" in err and len(err.strip().splitlines()) == 1
    assert not Path(o).exists()


def test_truncated_telemetry_and_none_ingest_pictures_only(tmp_path: Path, capsys) -> None:
    out = tmp_path / "short.mcap"
    assert main(["ingest", str(MAX_SHORT), "--names", "head", "-o", str(out), "--quiet"]) == 0
    printed = capsys.readouterr()
    assert "pictures only: telemetry truncated (gyro covers 1.00 s" in printed.out
    assert "max_short_gpmd.mov (head): telemetry truncated" in printed.err
    with LogReader(out) as log:
        assert topics.imu_topic("head") not in log.topics() and topics.image_topic("head") in log.topics()
        assert "truncated" in json.loads(log.metadata_records["legnav"]["telemetry"])["head"]["none"]
    plain = tmp_path / "plain.mp4"
    w = cv2.VideoWriter(str(plain), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(60):
        w.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    w.release()
    assert main(["ingest", str(plain), "--names", "head", "-o", str(tmp_path / "p.mcap"), "--quiet"]) == 0
    assert "pictures only: no telemetry track (gpmd)" in capsys.readouterr().out
    # a damaged track: every payload's bytes after its DEVC key overwritten
    data = bytearray(MAX_A.read_bytes())
    at = [i for i in range(len(data) - 4) if data[i : i + 4] == b"DEVC"]
    assert len(at) >= 6
    for i in at:
        data[i + 8 : i + 400] = bytes(np.random.default_rng(i).integers(0, 256, 392, dtype=np.uint8))
    damaged = tmp_path / "damaged.mov"
    damaged.write_bytes(bytes(data))
    assert main(["ingest", str(damaged), "--names", "head", "-o", str(tmp_path / "d.mcap"), "--quiet"]) == 0
    assert "pictures only: telemetry track holds 0 gyro samples" in capsys.readouterr().out


def test_gps_and_camera_model_reach_the_log_and_a_ros2_bag_both_ways(tmp_path: Path) -> None:
    out = tmp_path / "max.mcap"
    assert main(["ingest", str(MAX_A), "--names", "head", "-o", str(out), "--quiet"]) == 0
    fix = topics.fix_topic("head")
    with LogReader(out) as log:
        assert log.topics()[fix] == topics.NAVSAT_TYPE
        lats = [msg.latitude for _, msg in log.decoded([fix])]
        tele = json.loads(log.metadata_records["legnav"]["telemetry"])["head"]
    assert len(lats) > 80 and 33.0 < lats[0] < 33.3
    assert tele["model"] == "GoPro Max" and tele["settings"]["EISE"] == "Y"
    bag, back = tmp_path / "bag", tmp_path / "back.mcap"
    assert main(["convert", str(out), "-o", str(bag)]) == 0
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns[topics.imu_topic("head")].msgtype == topics.IMU_TYPE and conns[fix].msgcount == len(lats)
        imu = next(reader.messages(connections=[conns[topics.imu_topic("head")]]))
        assert reader.deserialize(imu[2], topics.IMU_TYPE).header.frame_id == "head"
    assert main(["convert", str(bag), "-o", str(back)]) == 0
    with LogReader(out) as a, LogReader(back) as b:
        assert a.message_counts() == b.message_counts()
    doctor = shutil.which("pymcap-cli", path=str(Path(sys.executable).parent)) or shutil.which("pymcap-cli")
    if doctor:  # an independent reader of the MCAP (as Foxglove is) finds nothing wrong
        run = subprocess.run([doctor, "doctor", str(out)], capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stdout + run.stderr


def test_replay_plots_each_cameras_telemetry(tmp_path: Path) -> None:
    from simlogs import Rrd

    out = tmp_path / "walk.mcap"
    assert main(["ingest", str(KARMA_A), str(KARMA_B), "--names", "head,chest", "-o", str(out), "--quiet"]) == 0
    rrd_path = tmp_path / "walk.rrd"
    assert main(["replay", str(out), "--save", str(rrd_path), "--no-progress"]) == 0
    rrd = Rrd(rrd_path)
    with LogReader(out) as log:
        n = log.message_counts()[topics.imu_topic("chest")]
        first = next(msg for _, msg in log.decoded([topics.imu_topic("chest")]))
    gx = rrd.col("telemetry/chest/gyro/x", "Scalars:scalars")
    assert len(gx) == n and gx[0][0] == pytest.approx(first.angular_velocity.x)
    assert len(rrd.col("telemetry/head/accel/z", "Scalars:scalars")) > 1000
    assert len(rrd.col("cameras/human/head", "EncodedImage:blob")) > 80  # the pictures, on the same log time
    # the layout plots them beside the pictures
    from legnav.replay.rerun_replay import ReplayOptions, plan_replay

    plan = plan_replay([out], ReplayOptions(progress=False))
    assert sorted(plan.telemetry) == ["chest", "head"]
    views: list[tuple[str, str]] = []

    def walk(node) -> None:  # type: ignore[no-untyped-def]
        if hasattr(node, "items"):
            for item in node.items:
                walk(item)
        else:
            views.append((node.view_class, node.origin))

    walk(plan.blueprint().root)
    assert ("TimeSeries", "telemetry/chest/gyro") in views and ("TimeSeries", "telemetry/head/accel") in views
    assert ("2D", "cameras/human/chest") in views
