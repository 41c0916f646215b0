"""Safety rules and codecs of the robot link, without a network: freshness,
sequence, allowed and live controllers, the watchdog's stop times, and
payload validation; plus the camera adapter's velocity seam on a real video."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from legnav.errors import UsageError
from legnav.robot_link import codec, keys
from legnav.robot_link.camera_adapter import CameraAdapter
from legnav.robot_link.codec import Command, MalformedPayload, StopReason
from legnav.robot_link.safety import CommandGate, SafetyConfig, Verdict, Watchdog
from legnav.schemas import Action, Source, messages, serialize, topics

S = 1_000_000_000


def cmd(seq: int, stamp_ns: int, controller: str = "drive", session: str = "a") -> Command:
    return Command(Action.FORWARD, Source.TELEOP, seq, stamp_ns, controller, session)


def test_gate_freshness_sequence_and_controllers() -> None:
    gate = CommandGate(SafetyConfig(max_age_s=0.5, allowed_controllers=frozenset({"drive"})))
    now = 100 * S
    assert gate.check(cmd(0, now), now) is Verdict.NO_TOKEN  # not live yet
    gate.live.add(("drive", "a"))
    assert gate.check(cmd(0, now - S // 10), now) is Verdict.ACCEPT
    assert gate.check(cmd(0, now), now) is Verdict.SEQUENCE  # replayed
    assert gate.check(cmd(5, now - S), now) is Verdict.STALE  # 1 s old
    assert gate.check(cmd(5, now + S), now) is Verdict.STALE  # 1 s in the future
    assert gate.check(cmd(5, now), now) is Verdict.ACCEPT  # gaps are fine, only order matters
    assert gate.check(cmd(3, now), now) is Verdict.SEQUENCE
    assert gate.check(cmd(0, now, session="b"), now) is Verdict.NO_TOKEN  # a session whose token is not seen
    gate.live.add(("drive", "b"))
    assert gate.check(cmd(0, now, session="b"), now) is Verdict.ACCEPT  # a restarted controller
    gate.live.add(("other", "a"))
    assert gate.check(cmd(9, now, controller="other"), now) is Verdict.CONTROLLER  # live but not allowed
    open_gate = CommandGate(SafetyConfig(require_liveliness=False))
    assert open_gate.check(cmd(0, now, controller="anyone"), now) is Verdict.ACCEPT


def test_watchdog_stops_at_period_end_or_timeout() -> None:
    wd = Watchdog(action_period_s=1.0, command_timeout_s=1.0)
    assert wd.due(0.0) is None and wd.next_deadline() is None
    wd.commanded(Action.FORWARD, "drive", 10.0)
    assert wd.moving and wd.due(10.99) is None and wd.next_deadline() == 11.0
    assert wd.due(11.0) is StopReason.DONE
    wd.commanded(Action.LEFT, "drive", 10.5, "s1")  # a new command extends the motion
    assert wd.due(11.2) is None
    assert wd.controller_lost("other", "s1") is False and wd.controller_lost("drive", "s2") is False
    assert wd.controller_lost("drive", "s1") is True
    wd.stopped()
    assert wd.due(20.0) is None
    wd.commanded(Action.STAY, "drive", 30.0)
    assert not wd.moving
    short = Watchdog(action_period_s=1.0, command_timeout_s=0.4)  # a robot with a tighter leash
    short.commanded(Action.FORWARD, "drive", 0.0)
    assert short.due(0.39) is None and short.due(0.4) is StopReason.TIMEOUT


def test_safety_config_refuses_a_timeout_over_1s() -> None:
    with pytest.raises(UsageError, match="--command-timeout-s"):
        SafetyConfig(command_timeout_s=2.0)
    with pytest.raises(UsageError, match="--max-command-age-s"):
        SafetyConfig(max_age_s=0)


def test_command_codec_round_trip_and_rejects_bad_payloads() -> None:
    data = codec.encode_command(
        action=Action.RIGHT,
        source=Source.POLICY,
        sequence=42,
        stamp_ns=7 * S + 3,
        controller="drive",
        session="beef",
        confidence=0.25,
    )
    c = codec.decode_command(data)
    assert (c.action, c.source, c.sequence, c.stamp_ns, c.controller, c.session) == (
        Action.RIGHT,
        Source.POLICY,
        42,
        7 * S + 3,
        "drive",
        "beef",
    )
    assert c.confidence == pytest.approx(0.25)
    # a command is a plain NavAction: what the log stores
    assert (
        serialize(messages.nav_action(7 * S + 3, 42, Action.RIGHT, Source.POLICY, confidence=0.25), topics.ACTION_TYPE)
        != data
    )  # differs only by the frame_id

    def nav(action: int, source: int, frame_id: str = "drive/a") -> bytes:
        m = messages.nav_action(S, 1, Action.FORWARD, Source.TELEOP)
        m.action, m.source, m.header.frame_id = action, source, frame_id
        return serialize(m, topics.ACTION_TYPE)

    for bad in (
        b"",
        b"\x00\x01\x00\x00",
        b"\x01" * 64,
        data[:-4],
        nav(9, 1),
        nav(0, 7),
        nav(0, int(Source.EXPERT)),
        nav(0, 1, "no-session"),
        nav(0, 1, "/x"),
    ):
        with pytest.raises(MalformedPayload):
            codec.decode_command(bad)


def test_hand_rolled_cdr_equals_rosbags() -> None:
    """The link's payloads are the log schemas' CDR bytes, exactly."""
    from legnav.schemas import deserialize, msg_class

    stamp = 1_700_000_123 * S + 456_789
    for seq, action, source, conf, ctl in (
        (0, Action.FORWARD, Source.TELEOP, 1.0, "drive"),
        (2**31, Action.STAY, Source.POLICY, 0.3, "a-much-longer_id"),
    ):
        ours = codec.encode_command(
            action=action, source=source, sequence=seq, stamp_ns=stamp, controller=ctl, session="0f0f", confidence=conf
        )
        ref = messages.nav_action(stamp, seq, action, source, confidence=conf)
        ref.header.frame_id = f"{ctl}/0f0f"
        assert ours == serialize(ref, topics.ACTION_TYPE)
    for pose in ((0.0, 0.0, 0.0), (1.25, -3.5, 2.6), (-0.2, 7.0, -3.1)):
        ours = codec.encode_pose(stamp, pose)
        assert ours == serialize(messages.pose_stamped(stamp, *pose), topics.POSE_TYPE)
        t, back = codec.decode_pose(ours)
        assert t == stamp and back == pytest.approx(pose)
    st = codec.Status(
        stamp_ns=stamp,
        controller="x1",
        last_sequence=77,
        last_action=Action.RIGHT,
        last_source=Source.POLICY,
        moving=True,
        blocked=True,
        stop_reason=StopReason.MALFORMED,
        executed=9,
        rejected_stale=1,
        rejected_sequence=2,
        rejected_controller=3,
        malformed=4,
        rejected_no_token=5,
    )
    ref = msg_class(codec.STATUS_TYPE)(
        header=messages.header(stamp),
        controller="x1",
        last_sequence=77,
        last_action=3,
        last_source=2,
        moving=True,
        blocked=True,
        stop_reason=4,
        executed=9,
        rejected_stale=1,
        rejected_sequence=2,
        rejected_controller=3,
        malformed=4,
        rejected_no_token=5,
    )
    assert codec.encode_status(st) == serialize(ref, codec.STATUS_TYPE)
    frame = codec.encode_frame("robot", stamp, b"\xff\xd8" + bytes(range(200)))
    via_rosbags = deserialize(frame, topics.IMAGE_TYPE)
    f = codec.decode_frame(frame)
    assert (f.camera, f.stamp_ns, f.jpeg) == (via_rosbags.header.frame_id, stamp, bytes(via_rosbags.data))


def test_frame_and_status_codecs() -> None:
    f = codec.decode_frame(codec.encode_frame("robot", 3 * S + 9, b"\xff\xd8jpeg"))
    assert (f.camera, f.stamp_ns, f.jpeg) == ("robot", 3 * S + 9, b"\xff\xd8jpeg")
    st = codec.Status(
        stamp_ns=S,
        controller="drive",
        last_sequence=4,
        last_action=Action.LEFT,
        moving=True,
        stop_reason=StopReason.TIMEOUT,
        executed=5,
        rejected_stale=1,
        malformed=2,
    )
    assert codec.decode_status(codec.encode_status(st)) == st
    assert "malformed 2" in st.line()
    st.rejected_no_token = 3
    assert codec.decode_status(codec.encode_status(st)) == st and "ctl/token 1/0/0/3" in st.line()
    # a protocol-1 robot's status: the same fields without the last one, read as 0
    assert codec.decode_status(codec.encode_status(st)[:-4]).rejected_no_token == 0


def test_keys() -> None:
    assert keys.camera("laikago", "robot") == "legnav/laikago/camera/robot"
    assert keys.camera_name("laikago", "legnav/laikago/camera/head") == "head"
    assert keys.camera_name("laikago", "legnav/other/camera/head") is None
    assert keys.controller_of("laikago", keys.controller_alive("laikago", "drive", "9f3a")) == ("drive", "9f3a")
    assert keys.protocol1_controller_of("laikago", "legnav/laikago/controller/drive") == "drive"
    assert keys.protocol1_controller_of("laikago", keys.controller_alive("laikago", "drive", "9f3a")) is None
    assert keys.controller_of("laikago", "legnav/laikago/controller/drive") is None
    with pytest.raises(ValueError, match="robot id"):
        keys.cmd("a/b")


def test_camera_adapter_reads_video_and_hands_actions_to_the_velocity_seam(tmp_path: Path) -> None:
    video = tmp_path / "walk.avi"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (96, 72))
    for i in range(5):
        out.write(np.full((72, 96, 3), 40 * i, np.uint8))
    out.release()
    calls: list[tuple[float, float]] = []
    ad = CameraAdapter(
        str(video), lambda v, w: calls.append((v, w)), image_size=32, step_m=0.2, turn_deg=30, action_period_s=1.0
    )
    obs = [ad.capture() for _ in range(7)]  # past the end: the file loops
    assert all(len(o.frames) == 1 for o in obs)
    img = cv2.imdecode(np.frombuffer(obs[0].frames[0].jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (32, 32, 3)
    means = [float(cv2.imdecode(np.frombuffer(o.frames[0].jpeg, np.uint8), 0).mean()) for o in obs]
    assert means[5] == pytest.approx(means[0], abs=3) and means[4] > means[0] + 100
    ad.execute(Action.FORWARD)
    time.sleep(0.2)
    ad.execute(Action.LEFT)
    ad.stop()
    assert calls[0] == pytest.approx((0.2, 0.0)) and calls[1] == pytest.approx((0.0, np.radians(30)))
    assert calls[-1] == (0.0, 0.0)
    x, y, yaw = ad.pose()  # dead reckoning: ~0.2 s at 0.2 m/s forward
    assert 0.03 < x < 0.08 and abs(y) < 1e-6
    ad.close()
    with pytest.raises(UsageError, match="--camera .*nothing.avi: cannot open"):
        CameraAdapter(str(tmp_path / "nothing.avi"), lambda v, w: None)
