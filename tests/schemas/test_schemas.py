from __future__ import annotations

import math

import numpy as np
import pytest

from legnav.schemas import (
    Action,
    CameraSpec,
    LogKind,
    LogMetadata,
    Outcome,
    Role,
    Source,
    deserialize,
    messages,
    msg_class,
    schema_text,
    serialize,
    topics,
)


def _roundtrip(msg, typename):
    back = deserialize(serialize(msg, typename), typename)
    assert serialize(back, typename) == serialize(msg, typename)
    return back


def test_every_legnav_message_round_trips() -> None:
    step = _roundtrip(messages.step(1_500_000_001, 7), topics.STEP_TYPE)
    assert step.index == 7 and step.header.stamp.sec == 1 and step.header.stamp.nanosec == 500_000_001
    act = _roundtrip(
        messages.nav_action(5, 3, Action.LEFT, Source.IDM, confidence=0.25, blocked=True), topics.ACTION_TYPE
    )
    assert (act.step, Action(act.action), Source(act.source), act.blocked) == (3, Action.LEFT, Source.IDM, True)
    assert act.confidence == pytest.approx(0.25)
    ep = _roundtrip(
        messages.episode(
            9,
            2,
            start=(0.2, 0.4, math.pi / 2),
            goal=(1.0, -0.2, 0.0),
            goal_camera="chest",
            optimal_distance=5,
            step_limit=8,
            steps_taken=6,
            outcome=Outcome.SUCCESS,
        ),
        topics.EPISODE_TYPE,
    )
    assert ep.goal_camera == "chest" and ep.start.theta == pytest.approx(math.pi / 2)
    assert Outcome(ep.outcome) is Outcome.SUCCESS and ep.optimal_distance == 5


def test_standard_messages_round_trip() -> None:
    img = _roundtrip(messages.compressed_image(3, b"\xff\xd8abc", "head"), topics.IMAGE_TYPE)
    assert bytes(img.data) == b"\xff\xd8abc" and img.format == "jpeg" and img.header.frame_id == "head"
    pose = _roundtrip(messages.pose_stamped(4, 1.0, 2.0, 0.75), topics.POSE_TYPE)
    assert messages.yaw_of(pose) == pytest.approx(0.75)
    info_cls = msg_class(topics.CAMERA_INFO_TYPE)
    info = info_cls(
        header=messages.header(1),
        height=64,
        width=64,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.eye(3).ravel(),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=msg_class("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
    back = _roundtrip(info, topics.CAMERA_INFO_TYPE)
    assert back.width == 64 and back.k[0] == 1.0


def test_enum_values_match_msg_constants() -> None:
    cls = msg_class(topics.ACTION_TYPE)
    for a in Action:
        assert getattr(cls, a.name) == a.value
    for s in Source:
        assert getattr(cls, s.name) == s.value
    ep = msg_class(topics.EPISODE_TYPE)
    for o in Outcome:
        assert getattr(ep, o.name) == o.value


def test_schema_text_appends_dependencies_like_rosbag2() -> None:
    text = schema_text(topics.ACTION_TYPE).decode()
    assert text.startswith("uint8 FORWARD=0")
    assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in text
    assert "MSG: builtin_interfaces/Time" in text


def test_metadata_record_round_trips_and_rejects_bad_kind() -> None:
    meta = LogMetadata(kind=LogKind.HUMAN, rig=(CameraSpec("head", Role.HUMAN, 1.5, 15.0, 640, 480),), seed=3)
    back = LogMetadata.from_record(meta.to_record())
    assert back == meta and back.schema_version == 1 and back.cameras(Role.HUMAN) == ["head"]
    with pytest.raises(ValueError, match="kind"):
        LogMetadata.from_record({"kind": "spaceship"})


def test_topic_helpers() -> None:
    assert topics.image_topic("head") == "/camera/head/image/compressed"
    assert topics.camera_of("/camera/head/image/compressed") == "head"
    assert topics.camera_of("/pose") is None
    with pytest.raises(ValueError):
        topics.image_topic("bad/name")
    assert Action.parse("Forward") is Action.FORWARD
    with pytest.raises(ValueError, match="unknown action"):
        Action.parse("jump")


@pytest.mark.parametrize(
    "frame_id,fmt,n", [("", "jpeg", 0), ("head", "jpeg", 5000), ("abc", "png", 7), ("robot_cam", "jpeg", 1)]
)
def test_fast_image_cdr_equals_rosbags(frame_id: str, fmt: str, n: int) -> None:
    from legnav.schemas.cdr import encode_compressed_image

    data = bytes(range(256)) * (n // 256) + bytes(n % 256)
    stamp = 1_700_000_123_456_789_012
    expected = serialize(messages.compressed_image(stamp, data, frame_id, fmt), topics.IMAGE_TYPE)
    assert encode_compressed_image(stamp, data, frame_id, fmt) == expected
