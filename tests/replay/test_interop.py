"""Other tools' data: a foreign MCAP cut short converts as far as it reads, a type
legnav does not know but whose schema the log embeds is carried into bags, and
legnav's logs pass an independent MCAP doctor."""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from rosbags.highlevel import AnyReader

from legnav.cli import main
from legnav.log import LogReader
from legnav.schemas import schema_text, serialize, messages, topics
from logfactory import T0_NS, jpeg_of, write_walk_log

BATTERY = "acme_msgs/msg/Battery"
BATTERY_MSG = b"float32 voltage\nuint8 percent\n"


def _battery_cdr(voltage: float, percent: int) -> bytes:
    return b"\x00\x01\x00\x00" + struct.pack("<fB", voltage, percent)


def write_foreign_mcap(path: Path, frames: int, *, battery: bool = True) -> Path:
    """A ros2 MCAP as another tool writes it: no legnav metadata, a camera on its own
    topic name, and a vendor type with its ros2msg schema."""
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048)
        w.start(profile="ros2", library="other tool")
        img = w.register_schema(topics.IMAGE_TYPE, "ros2msg", schema_text(topics.IMAGE_TYPE))
        cam = w.register_channel("/front/image_raw/compressed", "cdr", img)
        bat = (
            w.register_channel("/battery", "cdr", w.register_schema(BATTERY, "ros2msg", BATTERY_MSG)) if battery else 0
        )
        for i in range(frames):
            t = T0_NS + i * 100_000_000
            data = serialize(messages.compressed_image(t, jpeg_of(i), "front"), topics.IMAGE_TYPE)
            w.add_message(cam, t, data, t, i)
            if battery:
                w.add_message(bat, t, _battery_cdr(24.0 - i * 0.01, 90 - i % 50), t, i)
        w.finish()
    return path


def test_a_truncated_foreign_mcap_converts_up_to_the_break(tmp_path: Path, capsys) -> None:
    whole = write_foreign_mcap(tmp_path / "whole.mcap", 60, battery=False)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size * 2 // 3])
    out = tmp_path / "out.mcap"
    assert main(["convert", str(cut), "-o", str(out), "--no-progress"]) == 0, capsys.readouterr().err
    with LogReader(out) as r:
        n = sum(1 for _ in r.messages())
        assert not r.truncated and 10 < n < 60
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "out.mcap", "whole.mcap"]


def test_a_type_with_an_embedded_schema_is_carried_into_the_bag(tmp_path: Path, capsys) -> None:
    log = write_foreign_mcap(tmp_path / "run.mcap", 5)
    bag = tmp_path / "run_bag"
    assert main(["convert", str(log), "-o", str(bag), "--no-progress"]) == 0, capsys.readouterr().err
    assert "acme_msgs" not in capsys.readouterr().out.split("skipped")[-1]
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == "/battery"]
        assert conns and conns[0].msgtype == BATTERY
        raws = [raw for _, _, raw in reader.messages(connections=conns)]
        got = [reader.deserialize(raw, BATTERY) for raw in raws]
    assert [round(float(g.voltage), 2) for g in got] == [24.0, 23.99, 23.98, 23.97, 23.96]
    with LogReader(log) as r:
        assert [m.data for m in r.messages(["/battery"])] == [bytes(x) for x in raws]  # bytes unchanged


def _doctor() -> list[str] | None:
    exe = shutil.which("pymcap-cli", path=str(Path(sys.executable).parent)) or shutil.which("pymcap-cli")
    return [exe, "doctor"] if exe else None


@pytest.mark.skipif(_doctor() is None, reason="pymcap-cli is not installed (pip install pymcap-cli)")
def test_logs_pass_an_independent_mcap_doctor(tmp_path: Path, capsys) -> None:
    env_cache = tmp_path / "cache"
    sim = tmp_path / "sim"
    assert (
        main(
            [
                "sim",
                "demos",
                "-n",
                "1",
                "--steps",
                "2",
                "--image-size",
                "64",
                "-o",
                str(sim),
                "--quiet",
                "--cache-dir",
                str(env_cache),
            ]
        )
        == 0
    )
    recorded = tmp_path / "rec.mcap"
    assert (
        main(
            [
                "record",
                "--camera",
                "head=synth:1",
                "--size",
                "64x48",
                "-o",
                str(recorded),
                "--duration",
                "1.5",
                "--quiet",
            ]
        )
        == 0
    )
    cut = tmp_path / "cut.mcap"
    full = write_walk_log(tmp_path / "walk.mcap", steps=30, chunk_size_bytes=4096)
    cut.write_bytes(full.read_bytes()[:-2000])
    recovered = tmp_path / "recovered.mcap"
    assert main(["recover", str(cut), "-o", str(recovered)]) == 0
    foreign_recovered = tmp_path / "foreign_recovered.mcap"  # no metadata record to index
    assert main(["recover", str(write_foreign_mcap(tmp_path / "g.mcap", 3)), "-o", str(foreign_recovered)]) == 0
    converted = tmp_path / "converted.mcap"
    assert (
        main(["convert", str(write_foreign_mcap(tmp_path / "f.mcap", 5)), "-o", str(converted), "--no-progress"]) == 0
    )
    capsys.readouterr()
    for log in [*sim.glob("*.mcap"), recorded, recovered, foreign_recovered, converted]:
        out = subprocess.run([*_doctor(), str(log)], capture_output=True, text=True, timeout=120)  # type: ignore[misc]
        report = out.stdout + out.stderr
        assert out.returncode == 0 and "SUMMARY_OFFSET_WITHOUT_GROUP" not in report, (log, report)


def test_sim_logs_carry_camera_info(tmp_path: Path) -> None:
    """Foxglove's 3D panel projects a camera only with its CameraInfo: every sim camera has one."""
    out = tmp_path / "d"
    assert (
        main(
            [
                "sim",
                "demos",
                "-n",
                "1",
                "--steps",
                "2",
                "--image-size",
                "64",
                "--rig",
                "all",
                "-o",
                str(out),
                "--quiet",
                "--cache-dir",
                str(tmp_path / "cache"),
            ]
        )
        == 0
    )
    (log,) = out.glob("*.mcap")
    with LogReader(log) as r:
        infos = {m.topic: r.decode(m) for m in r.messages() if m.typename == topics.CAMERA_INFO_TYPE}
        cams = {c for t in r.topics() if (c := topics.camera_of(t))}
    assert set(infos) == {topics.camera_info_topic(c) for c in cams} and len(cams) == 4
    for msg in infos.values():
        fx, cx, fy, cy = msg.k[0], msg.k[2], msg.k[4], msg.k[5]
        assert (msg.width, msg.height) == (64, 64) and cx == cy == 32 and fx == fy
        assert abs(2 * np.degrees(np.arctan(32 / fy)) - 75.0) < 1e-6  # the rig's field of view


def test_replay_shows_image_topics_by_any_name(tmp_path: Path, capsys) -> None:
    """A foreign MCAP's CompressedImage and raw Image topics are replayed as cameras,
    not listed as "not shown"."""
    path = write_foreign_mcap(tmp_path / "other.mcap", 6, battery=False)
    raw = tmp_path / "raw.mcap"
    with open(raw, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="other tool")
        sid = w.register_schema(topics.RAW_IMAGE_TYPE, "ros2msg", schema_text(topics.RAW_IMAGE_TYPE))
        cid = w.register_channel("/usb_cam/image_raw", "cdr", sid)
        from legnav.schemas import msg_class

        for i in range(4):
            t = T0_NS + i * 100_000_000
            img = msg_class(topics.RAW_IMAGE_TYPE)(
                header=messages.header(t, "usb_cam"),
                height=8,
                width=8,
                encoding="rgb8",
                is_bigendian=0,
                step=24,
                data=np.full(8 * 8 * 3, 40 * i, np.uint8),
            )
            w.add_message(cid, t, serialize(img, topics.RAW_IMAGE_TYPE), t, i)
        w.finish()
    from legnav.replay.rerun_replay import ReplayOptions
    from legnav.replay.rerun_sinks import replay_save

    for log, camera, n in ((path, "front", 6), (raw, "usb_cam", 4)):
        stats = replay_save([log], tmp_path / f"{log.stem}.rrd", ReplayOptions(progress=False))
        assert stats.frames == {camera: n} and not stats.skipped, (stats.frames, stats.skipped)
        assert "not shown" not in stats.summary()


def test_action_lanes_show_each_steps_own_value(tmp_path: Path) -> None:
    """A lane does not keep showing an earlier step's action or label on a step that has
    none of its source (a label undone, the last step of an episode)."""
    from legnav.log.labels import Label, write_labels
    from legnav.log import read_steps
    from legnav.replay.rerun_replay import ReplayOptions
    from legnav.replay.rerun_sinks import replay_save
    from legnav.schemas import Action, Source
    from simlogs import Rrd

    log = write_walk_log(tmp_path / "walk.mcap", steps=5)  # EXPERT on steps 0-4, none on 5
    steps = read_steps(log, with_frames=False)
    write_labels(log, [Label(s.index, s.stamp_ns, Action.LEFT, 0.5) for s in steps[:2]], Source.IDM, log_sha256="x")
    out = tmp_path / "w.rrd"
    replay_save([log], out, ReplayOptions(progress=False))
    rrd = Rrd(out)
    for lane, want in (
        ("actions/idm", ["LEFT", "LEFT", "-", "-", "-", "-"]),
        ("actions/expert", ["FORWARD"] * 5 + ["-"]),
    ):
        got = dict(zip(rrd.col(lane, "step"), (s[0] for s in rrd.col(lane, "StateChange:state"))))
        assert [got.get(i) for i in range(6)] == want, (lane, got)
