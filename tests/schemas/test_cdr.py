"""schemas/cdr.py read back on rosbags' own bytes: every decoder, the link's and
replay's peeks, gives exactly the values rosbags decodes, for frame ids that put
the fields after the header at every alignment and stamps at the edges of Time."""

from __future__ import annotations

import math

import numpy as np

from legnav.robot_link import codec
from legnav.schemas import Action, Source, cdr, deserialize, messages, msg_class, serialize, topics
from legnav.schemas.messages import stamp_ns, yaw_of

FRAMES = ("", "a", "ab", "abc", "abcd", "abcde", "abcdef", "abcdefg")  # every padding after frame_id
STAMPS = (0, 1, -1, cdr.NS_PER_S - 1, 1_700_000_123 * cdr.NS_PER_S + 456_789_012)
YAWS = (0.0, 0.3, 2.0, -3.1, math.pi)


def _rosbags(msg: object, typename: str) -> tuple[bytes, object]:
    data = serialize(msg, typename)
    return data, deserialize(data, typename)


def test_peeks_give_what_rosbags_decodes() -> None:
    jpeg = b"\xff\xd8" + bytes(range(251))
    for frame in FRAMES:
        for stamp in STAMPS:
            img = messages.compressed_image(stamp, jpeg, frame, "jpeg" if len(frame) % 2 else "png")
            data, ref = _rosbags(img, topics.IMAGE_TYPE)
            view = cdr.peek_compressed_image(data)
            assert view is not None
            assert (view.stamp_ns, view.format, bytes(view.data)) == (stamp_ns(ref), ref.format, bytes(ref.data))
            assert data == cdr.encode_compressed_image(stamp, jpeg, frame, ref.format)
            gyro, accel = (0.125, -2.5, 1e-9), (9.81, -0.0, 3.25)
            assert serialize(messages.imu(stamp, frame, gyro, accel), topics.IMU_TYPE) == cdr.encode_imu(
                stamp, frame, gyro, accel
            )

            step = messages.step(stamp, 2**32 - 1)
            step.header.frame_id = frame
            data, ref = _rosbags(step, topics.STEP_TYPE)
            assert cdr.peek_step(data) == (stamp_ns(ref), ref.index)

            act = messages.nav_action(stamp, 2**31 + 5, Action.RIGHT, Source.IDM, confidence=0.3, blocked=True)
            act.header.frame_id = frame
            data, ref = _rosbags(act, topics.ACTION_TYPE)
            assert cdr.peek_nav_action(data) == (
                stamp_ns(ref),
                ref.step,
                ref.action,
                ref.source,
                float(ref.confidence),
                bool(ref.blocked),
            )

            for yaw in YAWS:
                data, ref = _rosbags(messages.pose_stamped(stamp, 1.5, -2.25, yaw, frame_id=frame), topics.POSE_TYPE)
                p = ref.pose.position
                assert cdr.peek_pose_stamped(data) == (stamp_ns(ref), p.x, p.y, yaw_of(ref))


def test_link_decoders_give_what_rosbags_decodes() -> None:
    for controller in ("d", "dr", "dri", "driv"):  # frame_id `<controller>/<session>` of every padding
        for stamp in (0, STAMPS[-1]):
            act = messages.nav_action(stamp, 77, Action.LEFT, Source.TELEOP, confidence=0.3)
            act.header.frame_id = f"{controller}/0f"
            data, ref = _rosbags(act, topics.ACTION_TYPE)
            c = codec.decode_command(data)
            assert (c.stamp_ns, c.controller, c.session, c.sequence, c.action, c.source, c.confidence) == (
                stamp_ns(ref),
                controller,
                "0f",
                ref.step,
                ref.action,
                ref.source,
                float(ref.confidence),
            )

            for yaw in YAWS:
                data, ref = _rosbags(
                    messages.pose_stamped(stamp, -0.5, 7.25, yaw, frame_id=controller), topics.POSE_TYPE
                )
                assert codec.decode_pose(data) == (
                    stamp_ns(ref),
                    (ref.pose.position.x, ref.pose.position.y, yaw_of(ref)),
                )

            data, ref = _rosbags(messages.compressed_image(stamp, b"\xff\xd8jpeg", controller), topics.IMAGE_TYPE)
            f = codec.decode_frame(data)
            assert (f.camera, f.stamp_ns, f.jpeg) == (ref.header.frame_id, stamp_ns(ref), bytes(ref.data))

            status = msg_class(codec.STATUS_TYPE)(
                header=messages.header(stamp, controller),
                controller=controller * 3,
                last_sequence=2**32 - 1,
                last_action=2,
                last_source=1,
                moving=False,
                blocked=True,
                stop_reason=5,
                executed=9,
                rejected_stale=1,
                rejected_sequence=2,
                rejected_controller=3,
                malformed=4,
                rejected_no_token=6,
            )
            data, ref = _rosbags(status, codec.STATUS_TYPE)
            s = codec.decode_status(data)
            assert (
                s.stamp_ns,
                s.controller,
                s.last_sequence,
                s.last_action,
                s.last_source,
                s.moving,
                s.blocked,
                s.stop_reason,
                s.executed,
                s.rejected_stale,
                s.rejected_sequence,
                s.rejected_controller,
                s.malformed,
                s.rejected_no_token,
            ) == (
                stamp_ns(ref),
                ref.controller,
                ref.last_sequence,
                ref.last_action,
                ref.last_source,
                ref.moving,
                ref.blocked,
                ref.stop_reason,
                ref.executed,
                ref.rejected_stale,
                ref.rejected_sequence,
                ref.rejected_controller,
                ref.malformed,
                ref.rejected_no_token,
            )


def test_one_yaw_for_scalars_and_arrays() -> None:
    q = np.array([[0.0, 0.0, math.sin(y / 2), math.cos(y / 2)] for y in YAWS])
    scalar = [cdr.quaternion_yaw(*row) for row in q.tolist()]
    assert np.allclose(cdr.quaternion_yaw(*q.T, np.arctan2), scalar)
    assert np.allclose(scalar, [math.atan2(math.sin(y), math.cos(y)) for y in YAWS])
