"""`legnav replay`: logs go to rerun recordings that read back, with `rerun.chunk.RrdReader`,
as one image stream per camera, the trajectory, the actions with their source, the
labellers' agreement and the episode outcomes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from logfactory import T0_NS, jpeg_of
from rerun.chunk import RrdReader

from legnav.cli import main
from simlogs import CAMERAS, S, Rrd, write_sim_log
from legnav.errors import UsageError
from legnav.log import LogWriter
from legnav.replay.rerun_replay import ReplayOptions
from legnav.replay.rerun_sinks import replay_save
from legnav.schemas import Action, CameraSpec, LogKind, LogMetadata, Role, Source, messages, topics


def test_sim_log_replays_to_rrd(tmp_path: Path) -> None:
    log = write_sim_log(tmp_path / "sim.mcap")
    out = tmp_path / "sim.rrd"
    stats = replay_save([log], out, ReplayOptions(progress=False))
    assert stats.frames == {c: 8 for c in CAMERAS} and stats.steps == 8 and stats.disagreements == 1
    rrd = Rrd(out)
    assert len(rrd.reader.recordings()) == 1 and len(rrd.reader.blueprints()) == 1
    assert {"log_time", "step", "episode"} <= rrd.timelines

    # one image stream per camera, human and robot apart, the right count, the JPEG bytes unchanged,
    # each frame on its own step although it arrived before the /step message
    for j, cam in enumerate(CAMERAS):
        entity = f"cameras/{'robot' if cam == 'robot' else 'human'}/{cam}"
        blobs = rrd.col(entity, "EncodedImage:blob")
        assert len(blobs) == 8
        assert [bytes(b[0]) for b in blobs] == [jpeg_of(k * 10 + j) for k in range(8)]
        assert rrd.col(entity, "step") == list(range(8))
        assert rrd.col(entity, "EncodedImage:media_type") == [["image/jpeg"]] * 8

    # the trajectory: the path so far (+y drawn up); every episode draws the same
    # entity, which an empty strip hides when the next episode starts
    assert [e for e in rrd.cols if e.startswith("/map/trajectory")] == ["/map/trajectory/0"]
    paths = [row[0] for row in rrd.col("map/trajectory/0", "LineStrips2D:strips")]
    assert [len(p) for p in paths] == [1, 2, 3, 4, 0, 1, 2, 3, 4]
    assert rrd.col("map/trajectory/0", "episode") == [0] * 4 + [1] * 5
    for path in (paths[3], paths[-1]):
        assert [p[0] for p in path] == pytest.approx([0.0, 0.2, 0.4, 0.6])
    assert sorted(path[0][1] for path in (paths[3], paths[-1])) == pytest.approx([-0.1, 0.0])
    assert len(rrd.col("map/robot", "Arrows2D:vectors")) == 8
    goals = rrd.col("map/goal", "Points2D:positions")
    assert goals[0][0] == pytest.approx([0.8, 0.0]) and goals[-1][0] == pytest.approx([0.8, -0.1])

    # actions with their source, labels beside them, and where they disagree
    expert = [s[0] for s in rrd.col("actions/expert", "StateChange:state")]
    assert expert == ["FORWARD", "LEFT (blocked)", "FORWARD", "LEFT"] * 2
    assert rrd.col("actions/expert", "step") == list(range(8))
    idm = [s[0] for s in rrd.col("actions/idm", "StateChange:state")]
    assert idm[2] == "RIGHT" and idm.count("LEFT") == 4
    agreement = dict(
        zip(rrd.col("actions/agreement", "step"), (s[0] for s in rrd.col("actions/agreement", "StateChange:state")))
    )
    assert agreement[2] == "disagree: EXPERT=FORWARD IDM=RIGHT" and all(
        v == "agree" for k, v in agreement.items() if k != 2
    )

    # episode outcomes, each episode findable in the event log and on the episode timeline
    assert [s[0] for s in rrd.col("episode/outcome", "StateChange:state")] == [
        "RUNNING",
        "SUCCESS",
        "RUNNING",
        "FAILURE",
    ]
    assert rrd.col("episode/outcome", "episode") == [0, 0, 1, 1]
    texts = [t[0] if isinstance(t, list) else t for t in rrd.col("events", "TextLog:text")]
    assert any(t.startswith("episode 1 starts") for t in texts) and "episode 1 FAILURE after 4 steps" in texts


def test_folder_replays_every_log_as_its_own_recording(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    (logs / "a").mkdir(parents=True)
    write_sim_log(logs / "a" / "one.mcap", episodes=1, labels=False)
    write_sim_log(logs / "two.mcap", episodes=1, steps=3, labels=False)
    out = tmp_path / "all.rrd"
    assert main(["replay", str(logs), "--save", str(out), "--no-progress"]) == 0
    reader = RrdReader(out)
    recordings = reader.recordings()
    assert len(recordings) == 2 and {r.application_id for r in recordings} == {"legnav"}
    counts, names = [], []
    for store in recordings:
        rrd = Rrd(out, store)
        counts.append(len(rrd.col("cameras/robot/robot", "EncodedImage:blob")))
        names.append(rrd.col("__properties", "RecordingInfo:name")[0][0])
    assert sorted(counts) == [3, 4]
    assert sorted(names) == ["a/one.mcap", "two.mcap"]


def test_topics_and_time_window(tmp_path: Path) -> None:
    log = write_sim_log(tmp_path / "sim.mcap", labels=False)
    out = tmp_path / "w.rrd"
    # the log's first message is step 0's frames at -20 ms: steps 2..4 start 2..4 s after it
    opts = ReplayOptions(topics=("/camera/robot/*", topics.ACTION), from_s=1.5, to_s=4.5, progress=False)
    stats = replay_save([log], out, opts)
    assert stats.frames == {"robot": 3}
    rrd = Rrd(out)
    assert rrd.col("cameras/robot/robot", "step") == [2, 3, 4]
    assert not any(e.startswith("/cameras/human") or e.startswith("/map") for e in rrd.cols)
    assert rrd.col("actions/expert", "step") == [2, 3, 4]


def test_a_converted_bag_log_without_steps_replays_on_log_time(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    with LogWriter(path, LogMetadata(kind=LogKind.ROBOT, rig=(CameraSpec("front", Role.ROBOT),))) as log:
        for i in range(5):
            log.write_image("front", T0_NS + i * S // 10, jpeg_of(i))
    out = tmp_path / "plain.rrd"
    stats = replay_save([path], out, ReplayOptions(progress=False))
    assert stats.frames == {"front": 5} and stats.steps == 0
    rrd = Rrd(out)
    assert rrd.col("cameras/robot/front", "log_time") == [T0_NS + i * S // 10 for i in range(5)]
    assert "step" not in rrd.cols["/cameras/robot/front"]


def test_bad_input_fails_with_one_line(tmp_path: Path, capsys, monkeypatch) -> None:
    log = write_sim_log(tmp_path / "sim.mcap", episodes=1, labels=False)
    cases = [
        (["replay", str(log), "--save", str(tmp_path / "x.rrd"), "--topics", "/nope"], "--topics /nope: no such topic"),
        (["replay", str(tmp_path / "missing.mcap"), "--save", str(tmp_path / "x.rrd")], "missing.mcap: no such file"),
        (["replay", str(log), "--save", str(tmp_path / "x.txt")], "must end in .rrd"),
        (
            ["replay", str(log), "--save", str(tmp_path / "x.rrd"), "--from", "3", "--to", "2"],
            "--to (2.0) must be after --from",
        ),
    ]
    notes = tmp_path / "notes.mcap"
    notes.write_text("not a log")
    cases.append((["replay", str(notes), "--save", str(tmp_path / "x.rrd")], "not an MCAP file"))
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        cases.append((["replay", str(log), "--grpc-port", "0"], "no display for the rerun viewer"))
    for argv, expected in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert expected in err and err.count("\n") == 0 and err.startswith("legnav: error:"), (argv, err)
    assert not (tmp_path / "x.rrd").exists()
    with pytest.raises(UsageError):
        ReplayOptions(from_s=-1)


def test_replay_help_shows_an_example() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "legnav", "replay", "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and "Example: legnav replay" in out.stdout and "--save" in out.stdout


def test_real_sim_log_replays(tmp_path: Path) -> None:
    """A log the simulation collected (`legnav sim demos`), once legnav.sim exists."""
    sim = pytest.importorskip("legnav.sim")
    if not hasattr(sim, "make_world"):
        pytest.skip("legnav.sim has no make_world yet")
    out_dir = tmp_path / "demos"
    argv = [
        "sim",
        "demos",
        "--world",
        "navworld",
        "-n",
        "2",
        "--steps",
        "3",
        "--image-size",
        "64",
        "--rig",
        "all",
        "--quiet",
        "-o",
        str(out_dir),
    ]
    try:
        rc = main(argv)
    except SystemExit:  # argparse: no `sim demos` sub-command yet
        rc = -1
    if rc != 0:
        pytest.skip(f"`legnav {' '.join(argv)}` is not available yet")
    rrd_path = tmp_path / "demos.rrd"
    stats = replay_save([out_dir], rrd_path, ReplayOptions(progress=False))
    assert stats.steps > 0 and stats.actions > 0 and stats.episodes > 0
    assert set(stats.frames) >= {"robot", "head", "chest", "waist"}
    for store in RrdReader(rrd_path).recordings():
        rrd = Rrd(rrd_path, store)
        assert rrd.col("cameras/robot/robot", "EncodedImage:blob")
        assert any(e.startswith("/map/trajectory/") for e in rrd.cols)


def test_cdr_peeks_read_what_rosbags_decodes() -> None:
    """The in-place readers replay uses agree with the typestore on real serialised messages."""
    import math

    from legnav.schemas import cdr, deserialize, serialize

    for frame in ("", "a", "robot", "chest_cam"):
        for fmt in ("jpeg", "png", "rgb8; jpeg compressed bgr8"):
            data = cdr.encode_compressed_image(T0_NS + 123, jpeg_of(3), frame, fmt)
            view = cdr.peek_compressed_image(data)
            msg = deserialize(data, topics.IMAGE_TYPE)
            assert view is not None and (view.stamp_ns, view.format, bytes(view.data)) == (
                T0_NS + 123,
                fmt,
                bytes(msg.data),
            )
        step = serialize(messages.step(T0_NS + 7, 42), topics.STEP_TYPE)
        assert cdr.peek_step(step) == (T0_NS + 7, 42)
        act = messages.nav_action(T0_NS + 9, 17, Action.RIGHT, Source.IDM, confidence=0.25, blocked=True)
        act.header.frame_id = frame
        peek = cdr.peek_nav_action(serialize(act, topics.ACTION_TYPE))
        assert peek == (T0_NS + 9, 17, int(Action.RIGHT), int(Source.IDM), 0.25, True)
        pose = messages.pose_stamped(T0_NS + 11, 1.5, -2.25, 2.0, frame_id=frame)
        peek_pose = cdr.peek_pose_stamped(serialize(pose, topics.POSE_TYPE))
        assert peek_pose is not None and peek_pose[:3] == (T0_NS + 11, 1.5, -2.25) and math.isclose(peek_pose.yaw, 2.0)
    assert cdr.peek_step(b"\x00\x00\x00\x00" + bytes(20)) is None  # big-endian: leave it to the typestore
    assert cdr.peek_compressed_image(b"short") is None


def _semantic(rrd: Rrd) -> dict[str, dict[str, list[Any]]]:
    """Every entity's columns, with rerun's row ids left out and floats rounded
    (the two readers give the pose in float64 and float32)."""

    def norm(v: Any) -> Any:
        if isinstance(v, float):
            return round(v, 4)
        if isinstance(v, list):
            return [norm(x) for x in v]
        return v

    return {
        e: {n: norm(v) for n, v in cols.items()} for e, cols in rrd.cols.items() if e != "/__properties"
    }  # (wall-clock start)


def test_rerun_reader_path_equals_the_python_path(tmp_path: Path, monkeypatch) -> None:
    """Frames and small topics read by rerun's reader (in spans small enough that
    frames wait for the next span's /step) give the recording the Python path gives."""
    from legnav.replay._rerun import cameras as rerun_cameras

    log = write_sim_log(tmp_path / "sim.mcap", steps=5, episodes=3)
    fast = tmp_path / "fast.rrd"
    monkeypatch.setattr(rerun_cameras, "SLICE_BYTES", 4096)  # a span per few frames
    assert len(rerun_cameras.open_frames(log, ["/camera/robot/image/compressed"]).slices({})) > 5
    handed = _count_hand_overs(monkeypatch)
    fast_stats = replay_save([log], fast, ReplayOptions(progress=False))
    assert handed == []  # the small topics went the span-at-a-time way throughout
    monkeypatch.setattr(rerun_cameras, "open_frames", lambda *a, **k: None)  # the Python path, as before
    slow = tmp_path / "slow.rrd"
    slow_stats = replay_save([log], slow, ReplayOptions(progress=False))
    assert fast_stats == slow_stats and fast_stats.frames == {c: 15 for c in CAMERAS}
    a, b = _semantic(Rrd(fast)), _semantic(Rrd(slow))
    assert a.keys() == b.keys() and a == b
    head = a["/cameras/human/head"]
    # frames come 20 ms before their step (and an episode's record): step 0's has no episode yet,
    # an episode's first frame still shows the episode before
    assert head["step"] == list(range(15)) and head["episode"] == [0] * 5 + [1] * 5 + [2] * 4


def _count_hand_overs(monkeypatch) -> list[int]:
    """Records each switch of `SpanMapper` to the message-by-message path."""
    from legnav.replay._rerun import spans as rerun_spans

    handed: list[int] = []
    real = rerun_spans.SpanMapper._hand_over

    def hand_over(self: Any) -> None:
        handed.append(len(self.held["t"]))
        real(self)

    monkeypatch.setattr(rerun_spans.SpanMapper, "_hand_over", hand_over)
    return handed


def test_span_mapping_hands_over_to_the_message_path_exactly(tmp_path: Path, monkeypatch) -> None:
    """A retraction mid-log (which the span mapping leaves to `LogStreamer`) switches
    the rest of the log over with rows still waiting, and the recording stays the
    Python path's; so do a second source (GUI, unsure) and an episode of 60 poses
    (the trajectory in pieces)."""
    from legnav.replay._rerun import cameras as rerun_cameras
    from legnav.schemas import NO_ACTION

    log = tmp_path / "retract.mcap"
    rig = (CameraSpec("robot", Role.ROBOT, 0.3, 0.0, 32, 32),)
    with LogWriter(log, LogMetadata(kind=LogKind.SIM, rig=rig, world="test", seed=0)) as w:
        w.write(topics.EPISODE, messages.episode(T0_NS, 0, start=(0, 0, 0), goal=(3, 1, 0)), log_time_ns=T0_NS)
        for k in range(70):
            t = T0_NS + k * S // 10
            w.write_image("robot", t - 5_000_000, jpeg_of(k))
            w.write(topics.STEP, messages.step(t, k), log_time_ns=t)
            w.write(topics.POSE, messages.pose_stamped(t + 1_000_000, 0.05 * k, 0.01 * k, 0.1 * k), log_time_ns=t)
            w.write(topics.ACTION, messages.nav_action(t, k, Action(k % 4), Source.EXPERT), log_time_ns=t)
            if k % 3 == 0:
                w.write(
                    topics.ACTION, messages.nav_action(t, k, Action.LEFT, Source.GUI, confidence=0.4), log_time_ns=t + 1
                )
            if k == 61:
                w.write(topics.ACTION, messages.nav_action(t, k - 1, NO_ACTION, Source.EXPERT), log_time_ns=t + 2)
    fast, slow = tmp_path / "fast.rrd", tmp_path / "slow.rrd"
    monkeypatch.setattr(rerun_cameras, "SLICE_BYTES", 4096)
    handed = _count_hand_overs(monkeypatch)
    fast_stats = replay_save([log], fast, ReplayOptions(progress=False))
    assert len(handed) == 1 and handed[0] > 0  # once, with rows inside the delay window
    monkeypatch.setattr(rerun_cameras, "open_frames", lambda *a, **k: None)
    slow_stats = replay_save([log], slow, ReplayOptions(progress=False))
    assert fast_stats == slow_stats and fast_stats.actions == 70 + 24
    a, b = _semantic(Rrd(fast)), _semantic(Rrd(slow))
    assert a.keys() == b.keys() and a == b
    assert {"/map/trajectory/0", "/map/trajectory/1"} <= a.keys()  # 70 poses: more than one piece


def test_span_nearest_step_is_the_streamers() -> None:
    """`nearest_known` over a span equals `LogStreamer._nearest_step` over the
    recent steps it would hold (ties, repeated stamps, the 256-step memory)."""
    import types
    from collections import deque

    import numpy as np

    from legnav.replay._rerun.mapping import RECENT_STEPS, LogStreamer
    from legnav.replay._rerun.spans import nearest_known

    rng = np.random.default_rng(3)
    stamps = np.cumsum(rng.choice([0, 50, 100, 100, 150], size=600)).astype(np.int64)
    indexes = np.arange(600, dtype=np.int64) * 2
    known = rng.integers(0, 601, size=400)
    query = rng.integers(-200, int(stamps[-1]) + 200, size=400)
    query[:50] = stamps[rng.integers(0, 600, size=50)] + 75  # equally near two steps
    got = nearest_known(stamps, indexes, known, query, tol_ns=120)
    for k, q, g in zip(known.tolist(), query.tolist(), got.tolist()):
        fake = types.SimpleNamespace(
            recent_steps=deque(zip(stamps[:k].tolist(), indexes[:k].tolist()), maxlen=RECENT_STEPS), tol_ns=120
        )
        want = LogStreamer._nearest_step(fake, q)
        assert g == (-1 if want is None else want), (k, q)


def test_rerun_labels_reader_equals_read_labels(tmp_path: Path) -> None:
    from legnav.replay._rerun import rows as rerun_rows
    from legnav.log.steps import read_labels
    from legnav.schemas import NO_ACTION

    sidecar = tmp_path / "x.labels.mcap"
    with LogWriter(sidecar, LogMetadata(kind=LogKind.LABELS)) as lab:
        for s in range(6):
            lab.write(
                topics.ACTION,
                messages.nav_action(T0_NS + s, s, Action.LEFT, Source.IDM, confidence=0.6),
                log_time_ns=T0_NS + 100 + s,
            )
        # a newer label overrides, an older one does not, NO_ACTION retracts, a GUI label joins
        lab.write(
            topics.ACTION,
            messages.nav_action(T0_NS, 1, Action.RIGHT, Source.IDM, blocked=True),
            log_time_ns=T0_NS + 500,
        )
        lab.write(topics.ACTION, messages.nav_action(T0_NS, 2, Action.RIGHT, Source.IDM), log_time_ns=T0_NS + 1)
        lab.write(topics.ACTION, messages.nav_action(T0_NS, 3, NO_ACTION, Source.IDM), log_time_ns=T0_NS + 600)
        lab.write(topics.ACTION, messages.nav_action(T0_NS, 4, Action.FORWARD, Source.GUI), log_time_ns=T0_NS + 700)
    got, want = rerun_rows.read_labels(sidecar), read_labels(sidecar)
    assert got == want and got[1][Source.IDM].action == Action.RIGHT and got[1][Source.IDM].blocked
    assert Source.IDM not in got.get(3, {})
    assert got[2][Source.IDM].action == Action.LEFT and set(got[4]) == {Source.IDM, Source.GUI}


def test_step_clock_nearest_step_within_tolerance() -> None:
    import numpy as np

    from legnav.replay._rerun.cameras import StepClock

    clock = StepClock.build([(1000, 0), (2000, 1), (3000, 2)], [(900, 7), (2500, 8)], tol_ns=300)
    got = clock.steps(np.array([1000, 1299, 1301, 1500, 2700, 3300, 3301, 500], dtype=np.int64))
    assert got.tolist() == [0, 0, -1, -1, 2, 2, -1, -1]
    tie = StepClock.build([(1000, 0), (1600, 1)], [], tol_ns=300).steps(np.array([1300], dtype=np.int64))
    assert tie.tolist() == [1]  # equally near: the later step, as the streaming path picks
    assert clock.episodes(np.array([800, 900, 2499, 2500, 9999], dtype=np.int64)).tolist() == [-1, 7, 7, 8, 8]


def test_rerun_labels_reader_without_retractions_equals_read_labels(tmp_path: Path) -> None:
    """The quick path of `rerun_rows.read_labels` (no NO_ACTION in the sidecar): the
    newest label per step and source wins, written in or out of log-time order."""
    from legnav.replay._rerun import rows as rerun_rows
    from legnav.log.steps import read_labels

    sidecar = tmp_path / "y.labels.mcap"
    with LogWriter(sidecar, LogMetadata(kind=LogKind.LABELS)) as lab:
        for s in range(8):
            lab.write(
                topics.ACTION,
                messages.nav_action(T0_NS + s, s, Action(s % 5), Source.IDM, confidence=0.25 + s / 10),
                log_time_ns=T0_NS + 100 + s,
            )
        lab.write(
            topics.ACTION,
            messages.nav_action(T0_NS, 1, Action.RIGHT, Source.IDM, blocked=True),
            log_time_ns=T0_NS + 500,
        )  # newer
        lab.write(
            topics.ACTION, messages.nav_action(T0_NS, 2, Action.STAY, Source.IDM), log_time_ns=T0_NS + 1
        )  # older: loses
        lab.write(topics.ACTION, messages.nav_action(T0_NS, 4, Action.FORWARD, Source.GUI), log_time_ns=T0_NS + 700)
        lab.write(
            topics.ACTION,
            messages.nav_action(T0_NS, 4, Action.BACKWARD, Source.FLOW, confidence=0.5),
            log_time_ns=T0_NS + 700,
        )
    got, want = rerun_rows.read_labels(sidecar), read_labels(sidecar)
    assert got == want
    assert (
        got[1][Source.IDM].action == Action.RIGHT
        and got[1][Source.IDM].blocked
        and got[2][Source.IDM].action == Action.LEFT
    )
    assert set(got[4]) == {Source.IDM, Source.GUI, Source.FLOW} and got[7][Source.IDM].confidence == pytest.approx(0.95)


def test_save_replaces_an_existing_recording_whole(tmp_path: Path, monkeypatch) -> None:
    """`--save` over an existing .rrd: the new recording replaces it, no `.partial`
    is left; a replay that fails midway leaves the old file as it was."""
    from legnav.replay import rerun_replay

    log = write_sim_log(tmp_path / "sim.mcap")
    out = tmp_path / "out.rrd"
    out.write_bytes(b"an older recording")
    replay_save([log], out, ReplayOptions(progress=False))
    assert len(Rrd(out).col("map/robot", "Arrows2D:vectors")) == 8
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("out")] == ["out.rrd"]
    before = out.read_bytes()

    def broken(*args, **kwargs):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(rerun_replay, "stream_log", broken)
    with pytest.raises(RuntimeError):
        replay_save([log], out, ReplayOptions(progress=False))
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("out")] == ["out.rrd"]
