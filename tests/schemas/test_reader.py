"""LogReader / LogSet / per-step views, on legnav logs and on other tools' ros2 MCAPs."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from mcap.writer import Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as BagWriter
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from legnav.errors import NotALogError
from legnav.log import LogWriter
from legnav.log import LogReader, LogSet, expand_logs, labels_path, read_steps
from legnav.schemas import NO_ACTION, Action, LogKind, LogMetadata, Source, messages, topics

from logfactory import T0_NS


def test_log_set_expands_folders_recursively_and_skips_label_sidecars(walk_log, tmp_path: Path) -> None:
    a = walk_log("a.mcap", steps=2)
    (tmp_path / "sub").mkdir()
    b = walk_log("sub/b.mcap", steps=2)
    LogWriter(labels_path(a), LogMetadata(kind=LogKind.LABELS)).close()
    assert expand_logs([tmp_path]) == [a, b]
    assert expand_logs([a, tmp_path]) == [a, b], "a log named twice is read once"
    with pytest.raises(NotALogError, match="no .mcap logs"):
        (tmp_path / "empty").mkdir()
        expand_logs([tmp_path / "empty"])


def test_topic_filter_and_time_order_across_logs(walk_log) -> None:
    a = walk_log("a.mcap", steps=3)
    b = walk_log("b.mcap", steps=3, jitter_ns=1000)
    with LogSet([a, b]) as logs:
        steps = list(logs.messages([topics.STEP]))
        assert {m.topic for m in steps} == {topics.STEP} and len(steps) == 8
        times = [m.log_time_ns for m in logs.messages()]
        assert times == sorted(times)
    with LogReader(a) as r:
        window = list(r.messages(start_ns=T0_NS + 1_000_000_000, end_ns=T0_NS + 2_000_000_000))
        assert window and all(T0_NS + 1e9 <= m.log_time_ns < T0_NS + 2e9 for m in window)


def test_per_step_view_pairs_frames_when_a_camera_drops_one(walk_log) -> None:
    path = walk_log(steps=4, drop={(2, "chest")}, jitter_ns=20_000_000)
    steps = read_steps(path)
    assert [s.index for s in steps] == [0, 1, 2, 3, 4]
    assert set(steps[2].frames) == {"head", "waist"}, "the dropped frame must not be replaced by a neighbour's"
    for s in steps:
        for cam, frame in s.frames.items():
            assert abs(frame.stamp_ns - s.stamp_ns) <= 20_000_000
    with LogReader(path) as r:
        by_stamp = {m.log_time_ns: bytes(r.decode(m).data) for m in r.messages([topics.image_topic("chest")])}
    assert steps[3].frames["chest"].data == by_stamp[steps[3].frames["chest"].stamp_ns]
    assert [s.action().action for s in steps[:4]] == [Action.FORWARD] * 4 and steps[4].action() is None
    assert steps[1].pose == pytest.approx((0.2, 0.0, 0.0))


def test_tolerance_excludes_far_frames(walk_log) -> None:
    path = walk_log(steps=2, jitter_ns=300_000_000)  # head 0.3 s early, waist 0.3 s late
    steps = read_steps(path, tolerance_s=0.1)
    assert all(set(s.frames) == {"chest"} for s in steps)


def _write_labels(log: Path, labels: list[tuple[int, int, Source, int]]) -> None:
    """(log_time offset, step, source, action) tuples into the sidecar."""
    with LogWriter(labels_path(log), LogMetadata(kind=LogKind.LABELS)) as out:
        for dt, step, source, action in labels:
            t = T0_NS + 10_000_000_000 + dt
            out.write(topics.ACTION, messages.nav_action(t, step, action, source), log_time_ns=t)


def test_labels_merge_gui_over_idm_over_flow_newest_wins(walk_log) -> None:
    path = walk_log(steps=4)
    before = path.read_bytes()
    _write_labels(
        path,
        [
            (0, 0, Source.FLOW, Action.LEFT),
            (1, 0, Source.IDM, Action.RIGHT),
            (2, 1, Source.FLOW, Action.STAY),
            (3, 2, Source.GUI, Action.BACKWARD),
            (4, 2, Source.IDM, Action.LEFT),
            (5, 2, Source.GUI, Action.FORWARD),  # newer GUI label of step 2
            (6, 3, Source.GUI, Action.LEFT),
            (7, 3, Source.GUI, NO_ACTION),  # undo
            (8, 3, Source.FLOW, Action.RIGHT),
        ],
    )
    steps = read_steps(path)
    assert steps[0].label().source is Source.IDM and steps[0].label().action is Action.RIGHT
    assert steps[1].label().action is Action.STAY and steps[1].label().source is Source.FLOW
    assert steps[2].label().action is Action.FORWARD and steps[2].label().source is Source.GUI
    assert steps[3].label().source is Source.FLOW, "an undone GUI label falls back to the next source"
    assert steps[2].action().source is Source.EXPERT, "the log's own action comes first by default"
    assert steps[2].action([Source.IDM]).action is Action.LEFT
    assert path.read_bytes() == before


def test_truncated_log_reads_up_to_the_break_with_a_warning(walk_log, tmp_path: Path, caplog) -> None:
    full = walk_log(steps=30, chunk_size_bytes=8 * 1024)
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    with caplog.at_level(logging.WARNING, logger="legnav"):
        with LogReader(cut) as r:
            assert r.truncated
            n = sum(1 for _ in r.messages())
    assert "truncated" in caplog.text and str(cut) in caplog.text
    with LogReader(full) as r:
        total = sum(1 for _ in r.messages())
    assert 0 < n < total


def _custom_store():
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg("std_msgs/Header header\nfloat64 level\nstring note", "acme_msgs/msg/Gauge"))
    return store


def test_rosbag2_mcap_from_rosbags_opens_with_foreign_types_decoded(tmp_path: Path) -> None:
    store = _custom_store()
    bag = tmp_path / "bag"
    with BagWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        img = w.add_connection("/cam/compressed", "sensor_msgs/msg/CompressedImage", typestore=store)
        gauge = w.add_connection("/gauge", "acme_msgs/msg/Gauge", typestore=store)
        for i in range(3):
            t = T0_NS + i
            hdr = store.types["std_msgs/msg/Header"](
                stamp=store.types["builtin_interfaces/msg/Time"](sec=1, nanosec=i), frame_id=""
            )
            import numpy as np

            w.write(
                img,
                t,
                store.serialize_cdr(
                    store.types["sensor_msgs/msg/CompressedImage"](
                        header=hdr, format="jpeg", data=np.zeros(4, np.uint8)
                    ),
                    "sensor_msgs/msg/CompressedImage",
                ),
            )
            w.write(
                gauge,
                t,
                store.serialize_cdr(
                    store.types["acme_msgs/msg/Gauge"](header=hdr, level=float(i), note="ok"), "acme_msgs/msg/Gauge"
                ),
            )
    (mcap_file,) = expand_logs([bag])
    with LogReader(mcap_file) as r:
        assert r.metadata is None
        assert r.topics() == {"/cam/compressed": "sensor_msgs/msg/CompressedImage", "/gauge": "acme_msgs/msg/Gauge"}
        levels = [msg.level for m, msg in r.decoded(["/gauge"])]
        assert levels == [0.0, 1.0, 2.0]
        assert r.undecodable() == {}


def test_unknown_schema_encodings_are_listed_never_fatal(tmp_path: Path) -> None:
    path = tmp_path / "proto.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        sid = w.register_schema("acme.Pose", "protobuf", b"\x00\x01")
        cid = w.register_channel("/acme/pose", "protobuf", sid)
        sid2 = w.register_schema("acme_msgs/msg/Broken", "ros2msg", b"this is not a msg definition !!")
        cid2 = w.register_channel("/acme/broken", "cdr", sid2)
        for i in range(3):
            w.add_message(cid, log_time=i, data=b"\x08\x01", publish_time=i)
            w.add_message(cid2, log_time=i, data=b"\x00", publish_time=i)
        w.finish()
    with LogReader(path) as r:
        bad = r.undecodable()
        assert set(bad) == {"acme.Pose", "acme_msgs/msg/Broken"}
        assert "protobuf" in bad["acme.Pose"]
        assert len(list(r.messages())) == 6
        assert list(r.decoded()) == []
