"""`legnav convert`: bags written by rosbags (ROS 2 sqlite3 and mcap, ROS 1) become
legnav logs and go back to ROS 2 bags with equal counts and identical JPEG bytes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from logfactory import jpeg_of
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from legnav.cli import main
from legnav.errors import LegnavError, LogError, UsageError
from legnav.log import LogReader, read_steps
from legnav.convert.bags import (
    ConvertOptions,
    bag_message_counts,
    camera_name,
    convert,
    parse_map,
    plan_routes,
)
from legnav.schemas import topics

T0 = 1_700_000_000 * 1_000_000_000
N = 6  # messages per topic
JPEG_TOPIC = "/usb_cam/image_raw/compressed"
RAW_TOPIC = "/front/image_raw"


def _fill_bag(writer, store, *, ros1: bool) -> dict[str, list[bytes]]:
    """Write the same content to a ROS 1 or ROS 2 bag; returns the JPEGs written per topic."""
    T = store.types
    ser = store.serialize_ros1 if ros1 else store.serialize_cdr

    def header(i: int):
        stamp = T["builtin_interfaces/msg/Time"](sec=T0 // 10**9 + i, nanosec=0)
        if ros1:
            return T["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="cam")
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="cam")

    def add(topic: str, typ: str):
        return writer.add_connection(topic, typ, typestore=store)

    c_jpeg = add(JPEG_TOPIC, "sensor_msgs/msg/CompressedImage")
    c_raw = add(RAW_TOPIC, "sensor_msgs/msg/Image")
    c_info = add("/front/camera_info", "sensor_msgs/msg/CameraInfo")
    c_odom = add("/odom", "nav_msgs/msg/Odometry")
    c_other = add("/chatter", "std_msgs/msg/String")
    c_imu = add("/front/imu", "sensor_msgs/msg/Imu")  # the front camera's own (beside its image topic)
    c_fix = add("/front/gps/fix", "sensor_msgs/msg/NavSatFix")
    c_robot_imu = add("/imu/data", "sensor_msgs/msg/Imu")  # beside no camera
    jpegs = []
    geo = "geometry_msgs/msg/"
    for i in range(N):
        t = T0 + i * 10**9
        jpeg = jpeg_of(100 + i)
        jpegs.append(jpeg)
        msg = T["sensor_msgs/msg/CompressedImage"](header=header(i), format="jpeg", data=np.frombuffer(jpeg, np.uint8))
        writer.write(c_jpeg, t, ser(msg, "sensor_msgs/msg/CompressedImage"))
        img = np.full((8, 10, 3), 40 * i % 255, np.uint8)
        raw = T["sensor_msgs/msg/Image"](
            header=header(i), height=8, width=10, encoding="rgb8", is_bigendian=0, step=30, data=img.reshape(-1)
        )
        writer.write(c_raw, t + 1, ser(raw, "sensor_msgs/msg/Image"))
        eye = np.eye(3).reshape(-1)
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        mats = {"D": np.zeros(5), "K": eye, "R": eye, "P": np.zeros(12)}
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(i),
            height=8,
            width=10,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **{(k if ros1 else k.lower()): v for k, v in mats.items()},
        )
        writer.write(c_info, t + 2, ser(info, "sensor_msgs/msg/CameraInfo"))
        pose = T[geo + "Pose"](
            position=T[geo + "Point"](x=0.5 * i, y=0.0, z=0.0),
            orientation=T[geo + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        twist = T[geo + "Twist"](
            linear=T[geo + "Vector3"](x=0.0, y=0.0, z=0.0), angular=T[geo + "Vector3"](x=0.0, y=0.0, z=0.0)
        )
        odom = T["nav_msgs/msg/Odometry"](
            header=header(i),
            child_frame_id="base",
            pose=T[geo + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T[geo + "TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )
        writer.write(c_odom, t + 3, ser(odom, "nav_msgs/msg/Odometry"))
        writer.write(c_other, t + 4, ser(T["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
        vec = T[geo + "Vector3"]
        imu = T["sensor_msgs/msg/Imu"](
            header=header(i),
            orientation=T[geo + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.r_[-1.0, np.zeros(8)],
            angular_velocity=vec(x=0.1 * i, y=-0.2, z=0.3),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=vec(x=0.0, y=0.0, z=9.81),
            linear_acceleration_covariance=np.zeros(9),
        )
        writer.write(c_imu, t + 5, ser(imu, "sensor_msgs/msg/Imu"))
        writer.write(c_robot_imu, t + 5, ser(imu, "sensor_msgs/msg/Imu"))
        fix = T["sensor_msgs/msg/NavSatFix"](
            header=header(i),
            status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
            latitude=33.1 + 1e-5 * i,
            longitude=-117.3,
            altitude=-23.0,
            position_covariance=np.zeros(9),
            position_covariance_type=0,
        )
        writer.write(c_fix, t + 6, ser(fix, "sensor_msgs/msg/NavSatFix"))
    return {JPEG_TOPIC: jpegs}


def make_ros2_bag(path: Path, storage: StoragePlugin) -> dict[str, list[bytes]]:
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=storage) as w:
        return _fill_bag(w, store, ros1=False)


def make_ros1_bag(path: Path) -> dict[str, list[bytes]]:
    store = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(path) as w:
        return _fill_bag(w, store, ros1=True)


def _jpegs_in_bag(bag: Path, topic: str) -> list[bytes]:
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        return [bytes(r.deserialize(raw, c.msgtype).data) for c, _, raw in r.messages(connections=conns)]


@pytest.mark.parametrize("kind", ["ros2-sqlite3", "ros2-mcap", "ros1"])
def test_bag_to_log_and_back(tmp_path: Path, kind: str) -> None:
    if kind == "ros1":
        bag = tmp_path / "in.bag"
        written = make_ros1_bag(bag)
    else:
        bag = tmp_path / "in_bag"
        written = make_ros2_bag(bag, StoragePlugin.SQLITE3 if kind.endswith("sqlite3") else StoragePlugin.MCAP)
    log = tmp_path / "run.mcap"
    result = convert(bag, log, ConvertOptions(progress=False))
    usb, front = topics.image_topic("usb_cam"), topics.image_topic("front")
    imu, fix = topics.imu_topic("front"), topics.fix_topic("front")
    assert result.counts == {usb: N, front: N, topics.POSE: N, topics.camera_info_topic("front"): N, imu: N, fix: N}
    assert "/chatter" in result.skipped and "/imu/data" in result.skipped  # an IMU beside no camera

    with LogReader(log) as reader:
        meta = reader.metadata
        assert meta is not None and sorted(meta.cameras()) == ["front", "usb_cam"]
        assert reader.message_counts() == result.counts
        frames = [bytes(msg.data) for _, msg in reader.decoded([usb])]
        raw = [msg for _, msg in reader.decoded([front])]
        poses = [msg.pose.position.x for _, msg in reader.decoded([topics.POSE])]
        infos = [msg for _, msg in reader.decoded([topics.camera_info_topic("front")])]
        rates = [msg.angular_velocity.x for _, msg in reader.decoded([imu])]
        lats = [msg.latitude for _, msg in reader.decoded([fix])]
    assert frames == written[JPEG_TOPIC]  # JPEG bytes pass through unchanged
    assert all(bytes(m.data[:3]) == b"\xff\xd8\xff" and m.format == "jpeg" for m in raw)
    assert poses == pytest.approx([0.5 * i for i in range(N)])
    assert infos[0].width == 10 and list(infos[0].k) == list(np.eye(3).reshape(-1))
    assert rates == pytest.approx([0.1 * i for i in range(N)]) and lats == pytest.approx(
        [33.1 + 1e-5 * i for i in range(N)]
    )

    out = tmp_path / "back_bag"
    back = convert(log, out, ConvertOptions(progress=False))
    assert back.counts == result.counts
    assert bag_message_counts(out) == result.counts
    assert _jpegs_in_bag(out, usb) == written[JPEG_TOPIC]
    # the bag written from the log converts to an equal log again
    again = convert(out, tmp_path / "again.mcap", ConvertOptions(progress=False))
    assert again.counts == result.counts


def test_sim_log_round_trips_through_a_ros2_bag(tmp_path: Path, walk_log) -> None:
    """legnav's own topics (/step, /action, /episode) go to the bag and come back byte for byte."""
    log = walk_log("walk.mcap", steps=4)
    with LogReader(log) as r:
        before = {m.topic: [] for m in r.messages()}
        for m in r.messages():
            before[m.topic].append(m.data)
    bag = tmp_path / "walk_bag"
    assert main(["convert", str(log), "-o", str(bag), "--no-progress"]) == 0
    with AnyReader([bag]) as r:
        assert {c.topic: c.msgtype for c in r.connections}[topics.ACTION] == topics.ACTION_TYPE
        step = next(r.deserialize(raw, c.msgtype) for c, _, raw in r.messages() if c.topic == topics.STEP)
        assert step.index == 0
    back = tmp_path / "back.mcap"
    assert (bag / "metadata.yaml").is_file() and (bag / "walk_bag.mcap").is_file()
    assert main(["convert", str(bag), "-o", str(back), "--no-progress"]) == 0
    with LogReader(back) as r:
        after = {t: [m.data for m in r.messages([t])] for t in r.topics()}
        meta, original = r.metadata, LogReader(log).metadata
    assert after == before
    assert (meta.kind, meta.rig, meta.world, meta.seed) == (original.kind, original.rig, original.world, original.seed)
    assert [s.action().action.name for s in read_steps(back)[:4]] == ["FORWARD"] * 4


def test_map_chooses_names_roles_and_pose(tmp_path: Path) -> None:
    bag = tmp_path / "in_bag"
    make_ros2_bag(bag, StoragePlugin.MCAP)
    log = tmp_path / "mapped.mcap"
    opts = ConvertOptions(
        maps=(parse_map(f"{JPEG_TOPIC}=camera:head:human"), parse_map(f"{RAW_TOPIC}=skip"), parse_map("/odom=pose")),
        progress=False,
    )
    result = convert(bag, log, opts)
    assert set(result.counts) == {topics.image_topic("head"), topics.POSE}
    with LogReader(log) as r:
        assert r.metadata.camera("head").role.value == "human"
    only = convert(
        bag,
        tmp_path / "only.mcap",
        ConvertOptions(maps=(parse_map(f"{RAW_TOPIC}=camera:rgb"),), auto=False, progress=False),
    )
    assert set(only.counts) == {topics.image_topic("rgb"), topics.camera_info_topic("rgb")}


def test_auto_detection_rules() -> None:
    assert camera_name("/camera/front/image_raw/compressed") == "front"
    assert camera_name("/head_cam/image") == "head_cam"
    assert camera_name("/camera/chest/image/compressed") == "chest"
    types = {
        "/cam/image_raw": "sensor_msgs/msg/Image",
        "/cam/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
        "/pose": "geometry_msgs/msg/PoseStamped",
        "/odom": "nav_msgs/msg/Odometry",
    }
    with pytest.raises(UsageError, match="several pose topics"):
        plan_routes(types, ConvertOptions())
    routes, skipped = plan_routes(types, ConvertOptions(maps=(parse_map("/odom=pose"),)))
    assert routes["/cam/image_raw/compressed"].out_topic == topics.image_topic("cam")
    assert "raw twin" in skipped["/cam/image_raw"]
    assert routes["/odom"].out_topic == topics.POSE and "/pose" in skipped


def test_bad_input_fails_with_a_clear_error(tmp_path: Path, capsys) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello, I am not a bag\n")
    assert main(["convert", str(text), "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "notes.txt" in err and "not a ROS 1 bag, ROS 2 bag or MCAP log" in err

    bag = tmp_path / "in_bag"
    make_ros2_bag(bag, StoragePlugin.SQLITE3)
    assert main(["convert", str(bag), "-o", str(tmp_path / "y.mcap"), "--map", "/nope/image=camera:x"]) == 2
    err = capsys.readouterr().err
    assert "--map /nope/image: no such topic in the bag" in err and JPEG_TOPIC in err
    assert not (tmp_path / "y.mcap").exists()

    with pytest.raises(UsageError, match="not an image"):
        convert(bag, tmp_path / "z.mcap", ConvertOptions(maps=(parse_map("/odom=camera:odd"),)))
    with pytest.raises(UsageError, match="expected TOPIC="):
        parse_map("/odom")
    with pytest.raises(UsageError, match="-o must end in .mcap"):
        convert(bag, tmp_path / "out_dir", ConvertOptions())
    with pytest.raises(LogError, match="no metadata.yaml"):
        convert(tmp_path, tmp_path / "w.mcap", ConvertOptions())
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"x")
    with pytest.raises(LegnavError, match="already exists"):
        convert(bag, existing, ConvertOptions())
