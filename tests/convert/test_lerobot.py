"""`legnav convert --to lerobot` / `--from lerobot` on real sim logs: the LeRobotDataset
v3.0 layout read back by a loader written here from the format's description (pyarrow
and OpenCV's video decoder), the round trip log -> LeRobot -> log, a dataset laid out
as lerobot's own writer lays it out, and bad datasets. The check against the lerobot
library itself is slow-marked and needs LEGNAV_LEROBOT_PYTHON (see the README)."""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from legnav.convert.lerobot_format import WORLD_MOVES, MoveScale
from legnav.log.labels import Label, write_labels
from legnav.log import LogReader, labels_path, read_steps
from legnav.schemas import Action, Source, messages, topics
from logfactory import cli_fails, collect_rig_logs, run_cli, write_walk_log

HUMAN = ("head", "chest", "waist")
#: NavWorld's move (the logs' world): 0.2 m, 30 deg, 1 s.
NAV = MoveScale(0.2, 30.0)


def _moves(steps: list) -> list[Action]:
    """What the export writes for each step: its action (the log's, then its labels), STAY where none."""
    return [s.action().action if s.action() else Action.STAY for s in steps]


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """human/ (3 demos, human rig, IDM labels on one) and robot/ (3 walks, robot camera), 64 px."""
    root = collect_rig_logs(tmp_path_factory.mktemp("logs"), tmp_path_factory.getbasetemp() / "render-cache")
    first = root / "human" / "ep_000000.mcap"
    labels = [Label(s.index, s.stamp_ns, Action.LEFT, 0.5) for s in read_steps(first)][:3]
    write_labels(first, labels, Source.IDM)
    return root


# -- a LeRobot v3.0 loader written from the format's description -----------------


def load_lerobot(root: Path) -> dict:
    """info, tasks, episodes (rows) and per episode its frames table and per camera its decoded frames."""
    info = json.loads((root / "meta" / "info.json").read_text())
    tasks = pq.read_table(root / "meta" / "tasks.parquet").to_pylist()
    episodes = []
    for f in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        episodes += pq.read_table(f).to_pylist()
    videos = [k for k, v in info["features"].items() if v["dtype"] == "video"]
    decoded: dict[str, list[tuple[float, np.ndarray]]] = {}
    for key in videos:
        for f in sorted((root / "videos" / key).glob("chunk-*/file-*.mp4")):
            cap = cv2.VideoCapture(str(f))
            while True:
                ok, frame = cap.read()
                if not ok:
                    break
                decoded.setdefault(f"{key}:{f}", []).append((cap.get(cv2.CAP_PROP_POS_MSEC) / 1000, frame))
            cap.release()
    out = []
    for ep in episodes:
        data = root / info["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
        rows = [r for r in pq.read_table(data).to_pylist() if r["episode_index"] == ep["episode_index"]]
        frames = {}
        for key in videos:
            f = root / info["video_path"].format(
                video_key=key, chunk_index=ep[f"videos/{key}/chunk_index"], file_index=ep[f"videos/{key}/file_index"]
            )
            t0, t1 = ep[f"videos/{key}/from_timestamp"], ep[f"videos/{key}/to_timestamp"]
            frames[key] = [img for t, img in decoded[f"{key}:{f}"] if t0 - 1e-4 <= t < t1 - 1e-4]
        out.append({"row": ep, "rows": rows, "frames": frames})
    return {"info": info, "tasks": tasks, "episodes": out}


def _image(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def test_export_is_read_by_a_plain_v3_loader(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "lr"
    rc, stdout, _ = run_cli(
        ["convert", str(logs / "human"), "-o", str(out), "--to", "lerobot", "--no-progress"], capsys
    )
    srcs = sorted((logs / "human").glob("ep_*[0-9].mcap"))
    steps = [read_steps(p) for p in srcs]
    total = sum(map(len, steps))
    assert rc == 0 and f"wrote 3 episodes, {total} frames (head, chest, waist, 1 fps)" in stdout
    ds = load_lerobot(out)
    info = ds["info"]
    assert info["codebase_version"] == "v3.0" and info["fps"] == 1
    assert info["total_episodes"] == 3 and info["total_frames"] == total and info["chunks_size"] == 1000
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    for cam in HUMAN:
        ft = info["features"][f"observation.images.{cam}"]
        assert ft["dtype"] == "video" and ft["shape"] == [64, 64, 3] and ft["names"] == ["height", "width", "channels"]
    assert info["features"]["observation.state"] == {"dtype": "float32", "shape": [3], "names": ["x", "y", "yaw"]}
    assert info["features"]["action"] == {"dtype": "float32", "shape": [2], "names": ["vx", "wz"]}
    assert info["features"]["action.discrete"] == {"dtype": "int64", "shape": [1], "names": ["move"]}
    assert {"timestamp", "frame_index", "episode_index", "index", "task_index"} <= set(info["features"])
    moves = info["legnav"]["action"]["moves"]
    assert [(m["step_m"], m["turn_deg"], m["period_s"]) for m in moves] == [(0.2, 30.0, 1.0)]
    assert moves[0]["commands"]["left"] == pytest.approx([0.0, math.radians(30)])
    assert ds["tasks"][0]["task_index"] == 0
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert np.array(stats["observation.images.head"]["mean"]).shape == (3, 1, 1)
    assert stats["observation.state"]["count"] == [total]
    index = 0
    for k, (ep, orig) in enumerate(zip(ds["episodes"], steps)):
        row, rows = ep["row"], ep["rows"]
        assert row["episode_index"] == k and row["length"] == len(orig) and row["tasks"] == ["navigate to the goal"]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (index, index + len(orig))
        assert [r["index"] for r in rows] == list(range(index, index + len(orig)))
        assert [r["frame_index"] for r in rows] == list(range(len(orig)))
        assert [r["timestamp"] for r in rows] == pytest.approx([i / 1.0 for i in range(len(orig))])
        index += len(orig)
        np.testing.assert_allclose([r["observation.state"] for r in rows], [s.pose for s in orig], atol=1e-6)
        assert orig[-1].action() is None  # a demo's last step takes no move: it is written as STAY
        assert [r["action.discrete"] for r in rows] == [int(a) for a in _moves(orig)]
        np.testing.assert_allclose([r["action"] for r in rows], [NAV.command(a) for a in _moves(orig)], rtol=1e-6)
        assert rows[-1]["action"] == [0.0, 0.0]
        for cam in HUMAN:
            got = ep["frames"][f"observation.images.{cam}"]
            assert len(got) == len(orig)
            for img, s in zip(got, orig):  # re-encoded video: close to the logged frame, not equal
                assert img.shape == (64, 64, 3)
                assert np.abs(img.astype(float) - _image(s.frames[cam].data)).mean() < 12
        side = json.loads(row["legnav/sidecar"])
        assert side["stamp_ns"] == [s.stamp_ns for s in orig] and side["step"] == [s.index for s in orig]


def test_labels_choose_the_action_and_images_keep_the_jpeg_bytes(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "lr"
    src = logs / "human" / "ep_000000.mcap"
    rc, _, err = run_cli(
        [
            "convert",
            str(src),
            "-o",
            str(out),
            "--to",
            "lerobot",
            "--labels",
            "idm",
            "--images",
            "--fps",
            "5",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0
    warned = [line for line in err.splitlines() if "have no action" in line]
    assert len(warned) == 1 and warned[0].startswith("legnav: warning: ")
    assert "frames before the end of their episode" in warned[0] and "of --labels idm" in warned[0]
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["fps"] == 5 and info["video_path"] is None
    assert info["features"]["observation.images.head"]["dtype"] == "image"
    rows = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    steps = read_steps(src)
    assert [r["action.discrete"] for r in rows] == [int(Action.LEFT)] * 3 + [int(Action.STAY)] * (len(steps) - 3)
    want = [[0.0, math.radians(30)]] * 3 + [[0.0, 0.0]] * (len(steps) - 3)
    np.testing.assert_allclose([r["action"] for r in rows], want, rtol=1e-6)
    assert [r["timestamp"] for r in rows] == pytest.approx([i / 5 for i in range(len(steps))])
    for cam in HUMAN:
        assert [r[f"observation.images.{cam}"]["bytes"] for r in rows] == [s.frames[cam].data for s in steps]


def _episodes(path: Path) -> list[tuple]:
    with LogReader(path) as r:
        return [
            (m.log_time_ns, e.index, e.outcome, e.steps_taken, e.optimal_distance, e.start.x, e.goal.theta)
            for m, e in r.decoded([topics.EPISODE])
        ]


@pytest.mark.parametrize("rig", ["human", "robot"])
def test_round_trip_keeps_frames_poses_actions_and_episodes(logs: Path, tmp_path: Path, capsys, rig: str) -> None:
    lr, back = tmp_path / "lr", tmp_path / "back"
    assert run_cli(["convert", str(logs / rig), "-o", str(lr), "--to", "lerobot", "--no-progress"], capsys)[0] == 0
    rc, stdout, _ = run_cli(["convert", str(lr), "-o", str(back), "--from", "lerobot", "--no-progress"], capsys)
    srcs = sorted((logs / rig).glob("ep_*[0-9].mcap"))
    total = sum(len(read_steps(p)) for p in srcs)
    assert rc == 0 and f"wrote 3 episodes, {total} frames" in stdout
    for k, src in enumerate(srcs):
        orig = read_steps(src)
        copy = back / f"episode_{k:06d}.mcap"
        new = read_steps(copy)
        with LogReader(src) as r:
            cameras, kind = r.metadata.cameras(), r.metadata.kind
        assert [(s.index, s.stamp_ns, s.episode) for s in new] == [(s.index, s.stamp_ns, s.episode) for s in orig]
        for a, b in zip(orig, new):
            assert set(b.frames) == set(cameras)
            for cam in cameras:
                assert np.abs(_image(b.frames[cam].data).astype(float) - _image(a.frames[cam].data)).mean() < 12
            assert b.pose[:2] == pytest.approx(a.pose[:2], abs=1e-5)  # float32
            assert abs(math.remainder(b.pose[2] - a.pose[2], math.tau)) < 1e-5
            assert {k: (v.action, v.blocked, v.confidence) for k, v in b.actions.items()} == {
                k: (v.action, v.blocked, v.confidence) for k, v in a.actions.items()
            }
        assert _episodes(copy) == _episodes(src)
        assert labels_path(copy).exists() == labels_path(src).exists()
        with LogReader(copy) as r:
            assert r.metadata.kind == kind and r.metadata.cameras() == cameras
            assert all(topics.camera_info_topic(c) in r.topics() for c in cameras)


def _parquet_rows(root: Path) -> pa.Table:
    return pa.concat_tables([pq.read_table(f) for f in sorted((root / "data").glob("chunk-*/file-*.parquet"))])


@pytest.mark.parametrize("images", [False, True])
def test_info_and_stats_agree_with_the_parquet_columns(logs: Path, tmp_path: Path, capsys, images: bool) -> None:
    """Every numeric feature of info.json is a parquet column of its dtype, shape and names, and
    its stats.json min / max / mean / std / count are those of the column (what LeRobot normalises by)."""
    out = tmp_path / "lr"
    flags = ["--images"] if images else []
    assert (
        run_cli(["convert", str(logs / "robot"), "-o", str(out), "--to", "lerobot", "--no-progress", *flags], capsys)[0]
        == 0
    )
    info = json.loads((out / "meta" / "info.json").read_text())
    stats = json.loads((out / "meta" / "stats.json").read_text())
    table = _parquet_rows(out)
    numeric = {k: v for k, v in info["features"].items() if v["dtype"] not in ("video", "image")}
    columns = set(table.column_names) - {k for k, v in info["features"].items() if v["dtype"] == "image"}
    assert columns == set(numeric)  # no column info.json does not describe, none it describes missing
    assert info["total_frames"] == table.num_rows
    kinds = {"float32": pa.float32(), "int64": pa.int64()}
    for key, ft in numeric.items():
        typ = table.schema.field(key).type
        (width,) = ft["shape"]
        if width == 1:  # lerobot stores a shape (1,) feature as a scalar column
            assert typ == kinds[ft["dtype"]], key
        else:
            assert pa.types.is_fixed_size_list(typ) and typ.list_size == width and typ.value_type == kinds[ft["dtype"]]
        if ft["names"] is not None:
            assert len(ft["names"]) == width, key
        values = np.array(table[key].to_pylist(), dtype=np.float64).reshape(table.num_rows, width)
        st = stats[key]
        assert st["count"] == [table.num_rows], key
        for name, got in (
            ("min", values.min(0)),
            ("max", values.max(0)),
            ("mean", values.mean(0)),
            ("std", values.std(0)),
        ):
            assert np.array(st[name]).shape == (width,), (key, name)
            np.testing.assert_allclose(st[name], got, rtol=1e-6, atol=1e-9, err_msg=f"{key} {name}")
    action = np.array(table["action"].to_pylist())
    assert action.dtype == np.float64 and action.shape == (table.num_rows, 2)
    assert set(table["action.discrete"].to_pylist()) <= {int(a) for a in Action}
    assert np.ptp(action, 0).min() > 0  # walks turn and go forward: both dims vary, so no std is 0


def test_round_trip_keeps_every_move_and_frame_from_the_columns_alone(logs: Path, tmp_path: Path, capsys) -> None:
    """An export whose legnav sidecar is gone (as a tool that rewrites the episodes table leaves
    it) still comes back with every frame and every move, from `action.discrete`."""
    lr, back = tmp_path / "lr", tmp_path / "back"
    assert run_cli(["convert", str(logs / "robot"), "-o", str(lr), "--to", "lerobot", "--no-progress"], capsys)[0] == 0
    eps = next((lr / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    pq.write_table(pq.read_table(eps).drop_columns(["legnav/sidecar"]), eps)
    rc, stdout, _ = run_cli(["convert", str(lr), "-o", str(back), "--from", "lerobot", "--no-progress"], capsys)
    assert rc == 0
    srcs = sorted((logs / "robot").glob("ep_*[0-9].mcap"))
    assert len(srcs) == 3
    for k, src in enumerate(srcs):
        orig, new = read_steps(src), read_steps(back / f"episode_{k:06d}.mcap")
        assert len(new) == len(orig) > 1
        assert [s.action().action for s in new] == _moves(orig)
        for a, b in zip(orig, new):
            assert np.abs(_image(b.frames["robot"].data).astype(float) - _image(a.frames["robot"].data)).mean() < 12
        with LogReader(back / f"episode_{k:06d}.mcap") as r:
            assert topics.CMD_VEL not in r.topics()  # moves, not commands: nothing was rounded
            assert (r.metadata.extra["step_m"], r.metadata.extra["turn_deg"]) == ("0.2", "30")


def test_cameras_choose_what_is_exported_and_shapes_lerobot_cannot_train_are_said(
    logs: Path, tmp_path: Path, capsys
) -> None:
    everything, one = tmp_path / "all", tmp_path / "one"
    rc, _, err = run_cli(
        ["convert", str(logs / "human"), "-o", str(everything), "--to", "lerobot", "--no-progress"], capsys
    )
    assert rc == 0
    assert [line for line in err.splitlines() if "VQ-BeT" in line] == [
        "legnav: warning: 3 cameras: ACT and Diffusion take them all, VQ-BeT takes one image "
        "(export for it with --cameras NAME)"
    ]
    assert "NaN" not in err and "have no action" not in err  # demos: a pose and a move at every step but the last
    rc, stdout, err = run_cli(
        ["convert", str(logs / "human"), "-o", str(one), "--to", "lerobot", "--cameras", "chest", "--no-progress"],
        capsys,
    )
    assert rc == 0 and "(chest, 1 fps)" in stdout
    assert err.splitlines() == [  # one camera, but of 64 px
        "legnav: warning: frames of 64x64 are smaller than VQ-BeT's default crop of 84x84: train it with "
        "--policy.crop_shape=[H,W] within them"
    ]
    info = json.loads((one / "meta" / "info.json").read_text())
    assert [k for k in info["features"] if k.startswith("observation.images.")] == ["observation.images.chest"]
    assert list(info["legnav"]["cameras"]) == ["chest"]
    cli_fails(
        ["convert", str(logs / "human"), "-o", str(tmp_path / "x"), "--to", "lerobot", "--cameras", "chest,eye"],
        capsys,
        "ep_000000.mcap",
        "no camera eye",
        "head, chest, waist",
    )
    cli_fails(
        ["convert", str(logs / "human"), "-o", str(tmp_path / "x"), "--to", "gnm", "--cameras", "chest"],
        capsys,
        "--cameras",
    )


def test_a_log_of_no_known_move_is_refused_unless_the_move_is_given(tmp_path: Path, capsys) -> None:
    log = write_walk_log(tmp_path / "walk.mcap", steps=3, cameras=("front",))  # world "test": no step_m, no turn_deg
    out = tmp_path / "lr"
    cli_fails(
        ["convert", str(log), "-o", str(out), "--to", "lerobot", "--no-progress"],
        capsys,
        str(log),
        "no step_m or turn_deg",
        "'test'",
        "--step-m and --turn-deg",
    )
    assert not out.exists()
    cli_fails(
        ["convert", str(log), "-o", str(out), "--to", "lerobot", "--step-m", "0.5", "--no-progress"],
        capsys,
        "no turn_deg",
        "--turn-deg",
    )
    rc, _, _ = run_cli(
        [
            "convert",
            str(log),
            "-o",
            str(out),
            "--to",
            "lerobot",
            "--step-m",
            "0.5",
            "--turn-deg",
            "45",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0
    rows = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [r["action"] for r in rows] == [[0.5, 0.0]] * 3 + [[0.0, 0.0]]  # FORWARD x3, then the last step: STAY
    moves = json.loads((out / "meta" / "info.json").read_text())["legnav"]["action"]["moves"]
    assert moves[0]["origin"] == "--step-m, --turn-deg"


def test_a_logs_move_comes_from_its_metadata_its_robot_or_its_world() -> None:
    from legnav.convert.lerobot_format import log_move_scale
    from legnav.errors import LogError
    from legnav.schemas import LogKind, LogMetadata

    where = Path("x.mcap")
    sim = LogMetadata(kind=LogKind.SIM, world="navworld", extra={"step_m": "0.25", "turn_deg": "45"})
    assert log_move_scale(where, sim) == MoveScale(0.25, 45.0, 1.0, "metadata")  # the log's own beats its world's
    ev = LogMetadata(kind=LogKind.EVAL, world="officeworld")  # eval logs name only the world
    assert log_move_scale(where, ev) == MoveScale(0.2, 90.0, 1.0, "world officeworld")
    info = json.dumps({"step_m": 0.3, "turn_deg": 15, "action_period_s": 2.0})
    robot = LogMetadata(kind=LogKind.ROBOT, extra={"robot_info": info})
    assert log_move_scale(where, robot) == MoveScale(0.3, 15.0, 2.0, "robot_info")
    assert MoveScale(0.3, 15.0, 2.0).command(Action.FORWARD) == (0.15, 0.0)
    assert log_move_scale(where, ev, step_m=0.5) == MoveScale(0.5, 90.0, 1.0, "--step-m, world officeworld")
    human = LogMetadata(kind=LogKind.HUMAN, extra={"robot_info": "not json", "step_m": "-1"})
    with pytest.raises(LogError, match=r"x.mcap.*no step_m or turn_deg.*'\(none\)'.*--step-m and --turn-deg"):
        log_move_scale(where, human)


def test_the_move_table_is_the_sim_worlds_and_each_command_rounds_back_to_its_move() -> None:
    from legnav.sim.world import WORLDS

    assert {name: (layout(0).step_m, layout(0).turn_deg) for name, layout in WORLDS.items()} == WORLD_MOVES
    for scale in (NAV, MoveScale(0.2, 90.0), MoveScale(0.5, 45.0, period_s=2.0)):
        for a in Action:
            assert scale.nearest(*scale.command(a)) == a
    assert NAV.command(Action.FORWARD) == (0.2, 0.0) and NAV.command(Action.RIGHT) == (0.0, -math.radians(30))
    assert NAV.command(None) == (0.0, 0.0)
    assert MoveScale(0.5, 45.0, period_s=2.0).command(Action.BACKWARD) == (-0.25, 0.0)
    assert MoveScale.from_json(MoveScale(0.3, 60.0, 0.5, "x").to_json()) == MoveScale(0.3, 60.0, 0.5, "x")
    # a move's command in units of one move: 0.09 m/s of 0.2 is nearer STAY, 0.11 nearer FORWARD
    assert NAV.nearest(0.09, 0.0) == Action.STAY and NAV.nearest(0.11, 0.0) == Action.FORWARD
    assert NAV.nearest(0.15, 0.4) == Action.LEFT  # 0.75 of a step, 0.76 of a turn: the turn wins
    with pytest.raises(ValueError, match="step_m"):
        MoveScale(0.0, 30.0)


# -- a dataset as lerobot's own writer lays it out (LeRobotDataset.create / save_episode) --


#: Velocity commands (vx m/s, wz rad/s) of a dataset made elsewhere, per frame of `_foreign`'s
#: episodes, and the NavWorld move each is nearest to (in units of 0.2 m/s and 30 deg/s).
COMMANDS = [
    ((0.18, 0.02), Action.FORWARD),
    ((-0.25, 0.05), Action.BACKWARD),
    ((0.03, 0.61), Action.LEFT),
    ((0.0, -0.4), Action.RIGHT),
    ((0.05, -0.1), Action.STAY),
    ((0.3, -0.3), Action.FORWARD),
    ((0.12, 0.05), Action.FORWARD),
    ((0.02, 0.3), Action.LEFT),
    ((0.0, 0.0), Action.STAY),
    ((-0.12, -0.2), Action.BACKWARD),
]


def _foreign(root: Path, images: bool = False, names: list[str] | None = None, action: str = "int") -> Path:
    """Two episodes (6 and 4 frames, 5 fps) of one camera `front`, 48x64, as lerobot 0.4.4
    writes them: per-episode rows with stats columns, pandas-indexed tasks, no legnav sidecar.
    `action`: "int" (a move per frame, i % 4), "velocity" (float32 [2] vx, wz: `COMMANDS`) or
    "velocity3" (float32 [3] named vx, vy, wz)."""
    fps, lengths = 5, (6, 4)
    key = "observation.images.front"
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    feats = {
        key: {"dtype": "image" if images else "video", "shape": [48, 64, 3], "names": ["height", "width", "channels"]},
        "observation.state": {"dtype": "float32", "shape": [3], "names": names or ["x", "y", "theta"]},
        "action": {
            "int": {"dtype": "int64", "shape": [1], "names": ["action"]},
            "velocity": {"dtype": "float32", "shape": [2], "names": ["vx", "wz"]},
            "velocity3": {"dtype": "float32", "shape": [3], "names": ["vx", "vy", "wz"]},
        }[action],
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    info = {
        "codebase_version": "v3.0",
        "robot_type": None,
        "total_episodes": 2,
        "total_frames": 10,
        "total_tasks": 2,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": fps,
        "splits": {"train": "0:2"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None if images else "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": feats,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    pandas = {"index_columns": ["__index_level_0__"], "columns": []}
    tasks = pa.table({"task_index": [0, 1], "__index_level_0__": ["task 0", "task 1"]})
    pq.write_table(
        tasks.replace_schema_metadata({b"pandas": json.dumps(pandas).encode()}), root / "meta" / "tasks.parquet"
    )
    rows, eps, index = [], [], 0
    video = None
    if not images:
        (root / "videos" / key / "chunk-000").mkdir(parents=True)
        video = cv2.VideoWriter(
            str(root / "videos" / key / "chunk-000" / "file-000.mp4"), cv2.VideoWriter.fourcc(*"mp4v"), fps, (64, 48)
        )
    for ep, n in enumerate(lengths):
        for i in range(n):
            img = np.zeros((48, 64, 3), np.uint8)
            img[:, : 8 * (i + 1)] = 40 * (ep + 1)
            vx, wz = COMMANDS[index + i][0]
            row = {
                "observation.state": [0.1 * i, float(ep), 0.2 * i],
                "action": {"int": i % 4, "velocity": [vx, wz], "velocity3": [vx, 0.5, wz]}[action],
                "timestamp": i / fps,
                "frame_index": i,
                "episode_index": ep,
                "index": index + i,
                "task_index": ep,
            }
            if images:
                row = {key: {"bytes": cv2.imencode(".png", img)[1].tobytes(), "path": None}, **row}
            else:
                video.write(img)
            rows.append(row)
        eps.append(
            {
                "episode_index": ep,
                "tasks": [f"task {ep}"],
                "length": n,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": index,
                "dataset_to_index": index + n,
                **(
                    {}
                    if images
                    else {
                        f"videos/{key}/chunk_index": 0,
                        f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": index / fps,
                        f"videos/{key}/to_timestamp": (index + n) / fps,
                    }
                ),
                "stats/action/mean": [1.5],
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
        )
        index += n
    if video is not None:
        video.release()
    schema = [(key, pa.struct([("bytes", pa.binary()), ("path", pa.string())]))] if images else []
    schema += [
        ("observation.state", pa.list_(pa.float32(), 3)),
        (
            "action",
            {"int": pa.int64(), "velocity": pa.list_(pa.float32(), 2), "velocity3": pa.list_(pa.float32(), 3)}[action],
        ),
        ("timestamp", pa.float32()),
        ("frame_index", pa.int64()),
        ("episode_index", pa.int64()),
        ("index", pa.int64()),
        ("task_index", pa.int64()),
    ]
    pq.write_table(
        pa.Table.from_pylist(rows, schema=pa.schema(schema)), root / "data" / "chunk-000" / "file-000.parquet"
    )
    pq.write_table(pa.Table.from_pylist(eps), root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    return root


def check_foreign_import(
    out: Path, camera: str = "front", source: Source = Source.TELEOP, moves: list[Action] | None = None
) -> None:
    """What `--from lerobot` must make of `_foreign` (and of the same dataset written by lerobot
    itself); `moves`: the actions expected, all frames one after another (default i % 4)."""
    index = 0
    for ep, n in enumerate((6, 4)):
        path = out / f"episode_{ep:06d}.mcap"
        steps = read_steps(path)
        assert [s.index for s in steps] == list(range(n))
        assert np.diff([s.stamp_ns for s in steps]).tolist() == [200_000_000] * (n - 1)
        for i, s in enumerate(steps):
            assert s.pose == pytest.approx((0.1 * i, float(ep), 0.2 * i), abs=1e-6)
            want = moves[index + i] if moves else Action(i % 4)
            assert s.action() is not None and (s.action().action, s.action().source) == (want, source)
            img = _image(s.frames[camera].data)
            assert img.shape == (48, 64, 3)
            assert abs(img[:, : 8 * (i + 1)].mean() - 40 * (ep + 1)) < 8 and img[:, 8 * (i + 1) + 4 :].mean() < 8
        with LogReader(path) as r:
            assert r.metadata.cameras() == [camera] and r.metadata.extra["task"] == f"task {ep}"
        index += n


@pytest.mark.parametrize("images", [False, True])
def test_a_dataset_laid_out_by_lerobot_imports(tmp_path: Path, capsys, images: bool) -> None:
    ds = _foreign(tmp_path / "own", images=images)
    out = tmp_path / "logs"
    rc, stdout, _ = run_cli(["convert", str(ds), "-o", str(out), "--from", "lerobot", "--no-progress"], capsys)
    assert rc == 0 and "wrote 2 episodes, 10 frames (front, 5 fps)" in stdout
    check_foreign_import(out)
    if images:  # PNG bytes stay PNG
        assert read_steps(out / "episode_000000.mcap")[0].frames["front"].data.startswith(b"\x89PNG")


def _commands(path: Path) -> list[tuple[int, float, float]]:
    """(stamp, vx, wz) of every /cmd_vel message of the log."""
    with LogReader(path) as r:
        return [
            (messages.stamp_ns(m), float(m.twist.linear.x), float(m.twist.angular.z))
            for _, m in r.decoded([topics.CMD_VEL])
        ]


@pytest.mark.parametrize("action", ["velocity", "velocity3"])
def test_a_velocity_command_dataset_imports_as_the_nearest_moves_and_keeps_the_commands(
    tmp_path: Path, capsys, action: str
) -> None:
    ds = _foreign(tmp_path / "own", action=action)
    out = tmp_path / "logs"
    rc, stdout, _ = run_cli(["convert", str(ds), "-o", str(out), "--from", "lerobot", "--no-progress"], capsys)
    assert rc == 0 and "wrote 2 episodes, 10 frames" in stdout
    assert "action (vx, wz) rounded to the nearest moves of 0.2 m / 30 deg per 1 s (NavWorld's" in stdout
    assert "the commands kept on /cmd_vel" in stdout  # no move given: NavWorld's, said
    check_foreign_import(out, moves=[m for _, m in COMMANDS])
    index = 0
    for ep, n in enumerate((6, 4)):
        path = out / f"episode_{ep:06d}.mcap"
        got = _commands(path)
        assert [t for t, _, _ in got] == [s.stamp_ns for s in read_steps(path)]  # one per step, at its stamp
        np.testing.assert_allclose([g[1:] for g in got], [c for c, _ in COMMANDS[index : index + n]], rtol=1e-6)
        with LogReader(path) as r:
            assert (r.metadata.extra["step_m"], r.metadata.extra["turn_deg"]) == ("0.2", "30")
        index += n
    # another robot's move: 0.18 m/s is under half of a 1 m step, so STAY; 0.61 rad/s over half of 45 deg/s
    big = tmp_path / "big"
    argv = [
        "convert",
        str(ds),
        "-o",
        str(big),
        "--from",
        "lerobot",
        "--step-m",
        "1",
        "--turn-deg",
        "45",
        "--no-progress",
    ]
    rc, stdout, _ = run_cli(argv, capsys)
    assert rc == 0 and "moves of 1 m / 45 deg per 1 s (--step-m / --turn-deg)" in stdout
    steps = read_steps(big / "episode_000000.mcap")
    assert [s.action().action for s in steps[:4]] == [Action.STAY, Action.STAY, Action.LEFT, Action.RIGHT]
    # a ROS 2 bag carries /cmd_vel both ways
    bag = tmp_path / "bag"
    assert run_cli(["convert", str(out / "episode_000000.mcap"), "-o", str(bag), "--no-progress"], capsys)[0] == 0
    assert run_cli(["convert", str(bag), "-o", str(tmp_path / "b.mcap"), "--no-progress"], capsys)[0] == 0
    assert _commands(tmp_path / "b.mcap") == _commands(out / "episode_000000.mcap")
    # and the logs go back out with their own move
    # and the logs go back out with their own move, and each frame's action the recorded command
    lr = tmp_path / "lr"
    rc, stdout, _ = run_cli(["convert", str(out), "-o", str(lr), "--to", "lerobot", "--no-progress"], capsys)
    assert rc == 0 and "action of 10 frames is the command the log recorded on /cmd_vel" in stdout
    rows = _parquet_rows(lr).to_pylist()
    assert [r["action.discrete"] for r in rows] == [int(m) for _, m in COMMANDS]
    np.testing.assert_allclose([r["action"] for r in rows], [c for c, _ in COMMANDS], rtol=1e-6)
    again = tmp_path / "again"  # the sidecar carries the commands back to /cmd_vel
    assert run_cli(["convert", str(lr), "-o", str(again), "--from", "lerobot", "--no-progress"], capsys)[0] == 0
    assert _commands(again / "episode_000001.mcap") == _commands(out / "episode_000001.mcap")
    # a label is another guess at the move: where it is the one exported, so is its own command
    first = out / "episode_000000.mcap"
    write_labels(first, [Label(s.index, s.stamp_ns, Action.LEFT, 0.9) for s in read_steps(first)], Source.IDM)
    lr2 = tmp_path / "lr2"
    argv = ["convert", str(first), "-o", str(lr2), "--to", "lerobot", "--labels", "idm", "--no-progress"]
    rc, stdout, _ = run_cli(argv, capsys)
    assert rc == 0 and "/cmd_vel" not in stdout
    assert [r["action"] for r in _parquet_rows(lr2).to_pylist()] == [[0.0, pytest.approx(math.radians(30))]] * 6


def test_map_renames_cameras_and_a_state_not_named_like_a_pose_is_no_pose(tmp_path: Path, capsys) -> None:
    ds = _foreign(tmp_path / "own", names=["j1", "j2", "j3"])
    out = tmp_path / "logs"
    rc, stdout, _ = run_cli(
        [
            "convert",
            str(ds),
            "-o",
            str(out),
            "--from",
            "lerobot",
            "--labels",
            "idm",
            "--map",
            "observation.images.*=camera:eye:human",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0 and "no /pose" in stdout
    copy = out / "episode_000000.mcap"
    with LogReader(copy) as r:
        assert topics.POSE not in r.topics() and topics.ACTION not in r.topics()
        assert r.metadata.cameras() == ["eye"] and r.metadata.rig[0].role.value == "human"
    assert [s.label().source for s in read_steps(copy)] == [Source.IDM] * 6
    rc, _, _ = run_cli(
        [
            "convert",
            str(ds),
            "-o",
            str(tmp_path / "p"),
            "--from",
            "lerobot",
            "--map",
            "observation.state=pose",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0 and read_steps(tmp_path / "p" / "episode_000001.mcap")[1].pose == pytest.approx((0.1, 1.0, 0.2))


# -- bad input: one line, exit 2 ----------------------------------------------------


@pytest.mark.parametrize(
    "case",
    [
        "file",
        "no_info",
        "bad_json",
        "version",
        "no_episodes",
        "no_data",
        "no_video",
        "short_video",
        "wrong_shape",
        "wrong_rows",
        "empty_video_field",
    ],
)
def test_bad_datasets_give_one_line_and_exit_2(tmp_path: Path, capsys, case: str) -> None:
    ds = tmp_path / "ds"
    info = ds / "meta" / "info.json"
    data = ds / "data" / "chunk-000" / "file-000.parquet"
    video = ds / "videos" / "observation.images.front" / "chunk-000" / "file-000.mp4"
    if case == "file":
        ds.write_text("hello")
        words = [str(ds), "not a LeRobot dataset"]
    elif case == "no_info":
        (ds / "data").mkdir(parents=True)
        words = [str(ds), "no meta/info.json"]
    else:
        _foreign(ds)
        if case == "bad_json":
            info.write_text("{codebase")
            words = [str(info), "JSON"]
        elif case == "version":
            info.write_text(info.read_text().replace('"v3.0"', '"v2.1"'))
            words = [str(info), "'v2.1'", "v3.0"]
        elif case == "no_episodes":
            (ds / "meta" / "episodes" / "chunk-000" / "file-000.parquet").unlink()
            words = ["meta/episodes", "missing"]
        elif case == "no_data":
            data.unlink()
            words = [str(data), "missing data file"]
        elif case == "no_video":
            video.unlink()
            words = [str(video), "missing video file"]
        elif case == "short_video":
            w = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), 5, (64, 48))
            for _ in range(3):
                w.write(np.zeros((48, 64, 3), np.uint8))
            w.release()
            words = [str(video), "episode 0: 3 frames", "the data has 6"]
        elif case == "wrong_shape":
            t = pq.read_table(data)
            t = t.set_column(
                t.column_names.index("observation.state"),
                "observation.state",
                pa.array([[1.0, 2.0]] * t.num_rows, pa.list_(pa.float32())),
            )
            pq.write_table(t, data)
            words = [str(data), "observation.state", "3 numbers", "(6, 2)"]
        elif case == "empty_video_field":  # lerobot leaves these unset until its videos are encoded
            eps = ds / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
            t = pq.read_table(eps)
            col = "videos/observation.images.front/from_timestamp"
            t = t.set_column(t.column_names.index(col), col, pa.array([None] * t.num_rows, pa.float64()))
            pq.write_table(t, eps)
            words = ["meta/episodes", "episode 0", "from_timestamp is empty"]
        else:
            t = pq.read_table(data)
            pq.write_table(t.slice(1), data)
            words = [str(data), "episode 0 has 5 rows", "says 6"]
    cli_fails(["convert", str(ds), "-o", str(tmp_path / "out"), "--from", "lerobot", "--no-progress"], capsys, *words)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_cli_refusals(logs: Path, tmp_path: Path, capsys) -> None:
    lr = tmp_path / "lr"
    cli_fails(
        ["convert", str(logs), "-o", str(lr), "--to", "lerobot", "--no-progress"],
        capsys,
        "cameras",
        "differ",
        "convert them separately",
    )
    assert not lr.exists()
    cli_fails(
        ["convert", str(logs / "robot"), "-o", str(lr), "--to", "lerobot", "--labels", "bogus"],
        capsys,
        "--labels bogus",
        "unknown action source",
    )
    cli_fails(["convert", str(logs / "robot"), "-o", str(lr), "--to", "lerobot", "--rate", "3"], capsys, "--rate")
    cli_fails(["convert", str(logs / "robot"), "-o", str(lr), "--to", "gnm", "--fps", "3"], capsys, "--fps")
    assert run_cli(["convert", str(logs / "robot"), "-o", str(lr), "--to", "lerobot", "--no-progress"], capsys)[0] == 0
    cli_fails(["convert", str(lr), "-o", str(lr), "--from", "lerobot", "--force"], capsys, "never replaces an input")
    cli_fails(["convert", str(logs / "robot"), "-o", str(lr), "--to", "lerobot"], capsys, "already exists")
    cli_fails(
        ["convert", str(lr), "-o", str(tmp_path / "x"), "--from", "lerobot", "--map", "nope*=skip"],
        capsys,
        "--map nope*",
        "matches no feature",
    )


# -- the lerobot library itself (slow; a separate virtualenv with lerobot==0.4.4) ------------

LEROBOT_SCRIPT = r"""
import sys, json
import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

export, own, frames, episodes = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
ds = LeRobotDataset("local/legnav_export", root=export)  # default video backend (torchcodec)
assert ds.num_frames == frames and ds.num_episodes == episodes, (ds.num_frames, ds.num_episodes)
item = ds[frames - 1]
shapes = {k: list(v.shape) for k, v in item.items() if hasattr(v, "shape")}
assert shapes["observation.images.head"] == [3, 64, 64] and shapes["observation.state"] == [3], shapes
# the action a policy regresses: a float vector (vx, wz), not a scalar; the move beside it
assert shapes["action"] == [2] and str(item["action"].dtype) == "torch.float32", shapes
assert int(item["action.discrete"]) == 4 and item["action"].tolist() == [0.0, 0.0]  # the last frame: STAY
assert int(item["episode_index"]) == episodes - 1 and item["task"] == "navigate to the goal"
first = ds[0]
assert float(first["observation.images.chest"].max()) <= 1.0

features = {
    "observation.images.front": {"dtype": "video", "shape": (48, 64, 3), "names": ["height", "width", "channels"]},
    "observation.state": {"dtype": "float32", "shape": (3,), "names": ["x", "y", "theta"]},
    "action": {"dtype": "int64", "shape": (1,), "names": ["action"]},
}
own_ds = LeRobotDataset.create("local/own", fps=5, features=features, root=own, use_videos=True)
for ep, n in enumerate((6, 4)):
    for i in range(n):
        img = np.zeros((48, 64, 3), np.uint8)
        img[:, : 8 * (i + 1)] = 40 * (ep + 1)
        own_ds.add_frame({"observation.images.front": img,
                          "observation.state": np.array([0.1 * i, ep, 0.2 * i], np.float32),
                          "action": np.array([i % 4], np.int64), "task": f"task {ep}"})
    own_ds.save_episode()
own_ds.finalize()
print(json.dumps({"export_frames": ds.num_frames, "shapes": shapes,
                  "codec": own_ds.meta.features["observation.images.front"]["info"]["video.codec"]}))
"""


@pytest.mark.slow
def test_the_lerobot_library_loads_our_export_and_writes_what_we_import(logs: Path, tmp_path: Path, capsys) -> None:
    python = os.environ.get("LEGNAV_LEROBOT_PYTHON")
    if not python:
        pytest.skip(
            "LEGNAV_LEROBOT_PYTHON is unset: point it at the python of a virtualenv with lerobot==0.4.4 (README)"
        )
    export, own, back = tmp_path / "export", tmp_path / "own", tmp_path / "back"
    assert (
        run_cli(["convert", str(logs / "human"), "-o", str(export), "--to", "lerobot", "--no-progress"], capsys)[0] == 0
    )
    info = json.loads((export / "meta" / "info.json").read_text())
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "HF_HOME": str(tmp_path / "hf")}
    proc = subprocess.run(
        [python, "-c", LEROBOT_SCRIPT, str(export), str(own), str(info["total_frames"]), str(info["total_episodes"])],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["export_frames"] == info["total_frames"]
    assert report["codec"] == "av1"  # lerobot's default encoder (libsvtav1): our import decodes AV1
    rc, stdout, _ = run_cli(["convert", str(own), "-o", str(back), "--from", "lerobot", "--no-progress"], capsys)
    assert rc == 0 and "wrote 2 episodes, 10 frames (front, 5 fps)" in stdout
    check_foreign_import(back)
