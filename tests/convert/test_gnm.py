"""`legnav convert --to gnm` / `--from gnm` on real sim logs: the GNM / ViNT trajectory
format read back by a loader written here from the format's description (plain
pickle and PIL), the round trip log -> GNM -> log, and bad datasets."""

from __future__ import annotations

import io
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from legnav.log.labels import Label, write_labels
from legnav.log.writer import LogWriter
from legnav.log import LogReader, labels_path, read_steps
from legnav.schemas import Source, topics
from logfactory import cli_fails, collect_rig_logs, run_cli

HUMAN = ("head", "chest", "waist")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """human/ (3 demos, human rig) and robot/ (3 walks, robot camera), 64 px."""
    return collect_rig_logs(tmp_path_factory.mktemp("logs"), tmp_path_factory.getbasetemp() / "render-cache")


# -- a GNM loader written from the format's description ---------------------


def load_gnm(root: Path) -> dict[str, dict]:
    """name -> {position (N,2), yaw (N,), images [PIL], jpeg [bytes]} for every name in the split files."""
    names = {split: (root / split / "traj_names.txt").read_text().split() for split in ("train", "test")}
    out = {}
    for split, listed in names.items():
        for name in listed:
            folder = root / name
            with open(folder / "traj_data.pkl", "rb") as f:
                data = pickle.load(f)
            n = len(data["position"])
            jpegs = [(folder / f"{i}.jpg").read_bytes() for i in range(n)]
            images = [Image.open(io.BytesIO(b)) for b in jpegs]
            out[name] = {
                "split": split,
                "position": np.asarray(data["position"]),
                "yaw": np.asarray(data["yaw"]),
                "jpeg": jpegs,
                "images": images,
            }
    return out


def _local(poses: list[tuple[float, float, float]]) -> np.ndarray:
    """World poses in the first pose's frame, computed here independently."""
    x0, y0, h0 = poses[0]
    rows = []
    for x, y, h in poses:
        dx, dy = x - x0, y - y0
        rows.append(
            (
                math.cos(-h0) * dx - math.sin(-h0) * dy,
                math.sin(-h0) * dx + math.cos(-h0) * dy,
                math.atan2(math.sin(h - h0), math.cos(h - h0)),
            )
        )
    return np.array(rows)


def test_export_is_read_by_a_plain_gnm_loader(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "gnm"
    rc, stdout, _ = run_cli(
        ["convert", str(logs / "human"), str(logs / "robot"), "-o", str(out), "--to", "gnm", "--no-progress"], capsys
    )
    assert rc == 0 and "wrote 12 trajectories" in stdout
    data = load_gnm(out)
    # names: <log stem>_<camera>, stems made unique by their folder (both folders hold ep_000000)
    expected = {f"human_ep_00000{e}_{c}" for e in range(3) for c in HUMAN} | {
        f"robot_ep_00000{e}_robot" for e in range(3)
    }
    assert set(data) == expected
    train = set((out / "train" / "traj_names.txt").read_text().split())
    test = set((out / "test" / "traj_names.txt").read_text().split())
    assert not train & test and train | test == expected
    for e in range(3):  # the cameras of one episode share a split
        assert len({data[f"human_ep_00000{e}_{c}"]["split"] for c in HUMAN}) == 1
    config = yaml.safe_load((out / "data_config.yaml").read_text())["gnm"]
    assert config["metric_waypoint_spacing"] == pytest.approx(0.2)
    assert config["frame_rate_hz"] == pytest.approx(1.0)
    assert config["position_source"] == {"pose": 12}
    for name, traj in data.items():
        folder, stem, cam = name.split("_", 1)[0], "_".join(name.split("_")[1:3]), name.rsplit("_", 1)[1]
        steps = read_steps(logs / folder / f"{stem}.mcap")
        assert len(traj["jpeg"]) == len(steps) and traj["position"].shape == (len(steps), 2)
        assert traj["yaw"].shape == (len(steps),) and traj["position"].dtype == np.float64
        assert traj["jpeg"] == [s.frames[cam].data for s in steps]  # the logged bytes, in step order
        assert all(im.size == (64, 64) and im.format == "JPEG" for im in traj["images"])
        local = _local([s.pose for s in steps])
        np.testing.assert_allclose(traj["position"], local[:, :2], atol=1e-9)
        np.testing.assert_allclose(traj["yaw"], local[:, 2], atol=1e-9)
        with open(out / name / "actions.pkl", "rb") as f:
            acts = pickle.load(f)
        assert acts["action"] == [s.action().action.name.lower() if s.action() else None for s in steps]
        assert acts["source"][:-1] == ["EXPERT"] * (len(steps) - 1) and acts["source"][-1] is None
        assert acts["position_source"] == "pose" and acts["camera"] == cam


def _episodes(path: Path) -> list[tuple]:
    with LogReader(path) as r:
        return [
            (m.log_time_ns, e.index, e.outcome, e.steps_taken, e.optimal_distance, e.start.x, e.goal.theta)
            for m, e in r.decoded([topics.EPISODE])
        ]


def test_round_trip_keeps_frames_poses_actions_and_episodes(logs: Path, tmp_path: Path, capsys) -> None:
    gnm, back = tmp_path / "gnm", tmp_path / "back"
    assert run_cli(["convert", str(logs), "-o", str(gnm), "--to", "gnm", "--no-progress"], capsys)[0] == 0
    rc, stdout, _ = run_cli(["convert", str(gnm), "-o", str(back), "--from", "gnm", "--no-progress"], capsys)
    frames = sum(len(read_steps(p)) * (3 if p.parent.name == "human" else 1) for p in logs.rglob("*.mcap"))
    assert rc == 0 and f"wrote 12 trajectories, {frames} frames" in stdout
    for src in sorted(logs.rglob("*.mcap")):
        orig = read_steps(src)
        with LogReader(src) as r:
            cameras = r.metadata.cameras()
            kind = r.metadata.kind
        for cam in cameras:
            copy = back / f"{src.parent.name}_{src.stem}_{cam}.mcap"
            new = read_steps(copy)
            assert [(s.index, s.stamp_ns, s.episode) for s in new] == [(s.index, s.stamp_ns, s.episode) for s in orig]
            assert [s.frames[cam].data for s in new] == [s.frames[cam].data for s in orig]
            for a, b in zip(orig, new):
                assert b.pose[:2] == pytest.approx(a.pose[:2], abs=1e-9)
                assert abs(math.remainder(b.pose[2] - a.pose[2], math.tau)) < 1e-9  # yaw pi and -pi are one heading
                assert {k: (v.action, v.blocked, v.confidence) for k, v in b.actions.items()} == {
                    k: (v.action, v.blocked, v.confidence) for k, v in a.actions.items()
                }
            assert _episodes(copy) == _episodes(src)
            with LogReader(copy) as r:
                assert r.metadata.kind == kind and r.metadata.cameras() == [cam]
                assert r.metadata.rig[0].role.value == ("human" if cam in HUMAN else "robot")
                assert topics.camera_info_topic(cam) in r.topics()


def _strip_pose_and_actions(src: Path, dst: Path) -> None:
    """A copy of a real log without /pose and /action: what a human walk records."""
    with LogReader(src) as r:
        meta = r.metadata
        with LogWriter(dst, meta) as w:
            for m in r.messages():
                if m.topic not in (topics.POSE, topics.ACTION):
                    w.write_raw(m.topic, m.data, log_time_ns=m.log_time_ns, typename=m.typename)


def test_a_log_without_pose_is_dead_reckoned_from_its_labels(logs: Path, tmp_path: Path, capsys) -> None:
    src = sorted((logs / "human").glob("ep_*.mcap"))[1]
    walk = tmp_path / "walks" / "walk.mcap"
    walk.parent.mkdir()
    _strip_pose_and_actions(src, walk)
    orig = read_steps(src)
    write_labels(walk, [Label(s.index, s.stamp_ns, s.action().action, 0.75) for s in orig if s.action()], Source.IDM)
    gnm, back = tmp_path / "gnm", tmp_path / "back"
    rc, stdout, _ = run_cli(["convert", str(walk), "-o", str(gnm), "--to", "gnm", "--no-progress"], capsys)
    assert rc == 0 and "positions from actions: 3" in stdout
    assert yaml.safe_load((gnm / "data_config.yaml").read_text())["gnm"]["position_source"] == {"actions": 3}
    data = load_gnm(gnm)
    truth = _local([s.pose for s in orig])
    for cam in HUMAN:
        traj = data[f"walk_{cam}"]
        np.testing.assert_allclose(traj["yaw"], truth[:, 2], atol=1e-9)  # turns are exact
        np.testing.assert_allclose(traj["position"], truth[:, :2], atol=0.06)  # the lattice rounds moves to cells
        with open(gnm / f"walk_{cam}" / "actions.pkl", "rb") as f:
            acts = pickle.load(f)
        assert acts["position_source"] == "actions" and set(acts["source"][:-1]) == {"IDM"}
    assert run_cli(["convert", str(gnm), "-o", str(back), "--from", "gnm", "--no-progress"], capsys)[0] == 0
    copy = back / "walk_head.mcap"
    with LogReader(copy) as r:
        assert topics.POSE not in r.topics() and topics.ACTION not in r.topics()  # as the walk was
    assert labels_path(copy).exists()
    new = read_steps(copy)
    assert [(s.label().action, s.label().source, s.label().confidence) if s.label() else None for s in new] == [
        (s.action().action, Source.IDM, 0.75) if s.action() else None for s in orig
    ]


def _foreign(root: Path, n: int = 4, name: str = "traj_a") -> Path:
    """A GNM dataset as GNM's own processing writes it: images and traj_data.pkl only."""
    folder = root / name
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        buf = io.BytesIO()
        Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(buf, "JPEG")
        (folder / f"{i}.jpg").write_bytes(buf.getvalue())
    pos = np.cumsum(rng.normal(size=(n, 2)), axis=0)
    with open(folder / "traj_data.pkl", "wb") as f:
        pickle.dump({"position": pos, "yaw": np.linspace(-3, 3, n)}, f)
    return root


def test_a_foreign_dataset_imports_with_rate_and_map(tmp_path: Path, capsys) -> None:
    ds = _foreign(tmp_path / "recon")
    rc, _, err = run_cli(["convert", str(ds), "-o", str(tmp_path / "x"), "--from", "gnm", "--no-progress"], capsys)
    assert rc == 2 and "--rate" in err and len(err.strip().splitlines()) == 1
    out = tmp_path / "logs"
    rc, _, _ = run_cli(
        [
            "convert",
            str(ds),
            "-o",
            str(out),
            "--from",
            "gnm",
            "--rate",
            "4",
            "--map",
            "traj_*=camera:front:human",
            "--no-progress",
        ],
        capsys,
    )
    assert rc == 0
    steps = read_steps(out / "traj_a.mcap")
    with open(ds / "traj_a" / "traj_data.pkl", "rb") as f:
        data = pickle.load(f)
    assert [s.index for s in steps] == [0, 1, 2, 3]
    assert np.diff([s.stamp_ns for s in steps]).tolist() == [250_000_000] * 3
    assert [s.frames["front"].data for s in steps] == [(ds / "traj_a" / f"{i}.jpg").read_bytes() for i in range(4)]
    for s, p, y in zip(steps, data["position"], data["yaw"]):
        assert s.pose == pytest.approx((p[0], p[1], y), abs=1e-9)
    with LogReader(out / "traj_a.mcap") as r:
        assert r.metadata.rig[0].role.value == "human"


# -- bad input: one line, exit 2 ----------------------------------------------


class _Boom:
    def __reduce__(self):
        import os

        return (os.system, ("touch PWNED",))


@pytest.mark.parametrize("case", ["empty", "file", "missing_frame", "wrong_shape", "not_dict", "not_pickle", "code"])
def test_bad_datasets_give_one_line_and_exit_2(tmp_path: Path, capsys, monkeypatch, case: str) -> None:
    monkeypatch.chdir(tmp_path)
    ds = tmp_path / "ds"
    pkl = ds / "traj_a" / "traj_data.pkl"
    if case == "empty":
        ds.mkdir()
        (ds / "notes").mkdir()
        words = [str(ds), "not a GNM dataset"]
    elif case == "file":
        ds.write_text("hello")
        words = [str(ds), "not a GNM dataset"]
    else:
        _foreign(ds)
        if case == "missing_frame":
            (ds / "traj_a" / "2.jpg").unlink()
            words = ["2.jpg", "missing frame"]
        elif case == "wrong_shape":
            pkl.write_bytes(pickle.dumps({"position": np.zeros((4, 3)), "yaw": np.zeros(4)}))
            words = [str(pkl), "(4, 3)"]
        elif case == "not_dict":
            pkl.write_bytes(pickle.dumps([1, 2, 3]))
            words = [str(pkl), "a list"]
        elif case == "not_pickle":
            pkl.write_bytes(b"position,yaw\n1,2\n")
            words = [str(pkl), "pickle"]
        else:
            pkl.write_bytes(pickle.dumps({"position": _Boom(), "yaw": np.zeros(4)}))
            words = [str(pkl), "refusing to load"]
    cli_fails(
        ["convert", str(ds), "-o", str(tmp_path / "out"), "--from", "gnm", "--rate", "1", "--no-progress"],
        capsys,
        *words,
    )
    assert not (tmp_path / "PWNED").exists()
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_outputs_never_replace_inputs(logs: Path, tmp_path: Path, capsys) -> None:
    gnm = tmp_path / "gnm"
    assert run_cli(["convert", str(logs / "robot"), "-o", str(gnm), "--to", "gnm", "--no-progress"], capsys)[0] == 0
    before = sorted(p.name for p in gnm.iterdir())
    cli_fails(["convert", str(gnm), "-o", str(gnm), "--from", "gnm", "--force"], capsys, "never replaces an input")
    cli_fails(
        ["convert", str(logs / "robot"), "-o", str(logs), "--to", "gnm", "--force"], capsys, "never replaces an input"
    )
    cli_fails(["convert", str(logs / "robot"), "-o", str(gnm), "--to", "gnm"], capsys, "already exists")
    assert sorted(p.name for p in gnm.iterdir()) == before
    # --force replaces an earlier export, never another folder
    assert (
        run_cli(["convert", str(logs / "robot"), "-o", str(gnm), "--to", "gnm", "--force", "--no-progress"], capsys)[0]
        == 0
    )
    other = tmp_path / "mine"
    other.mkdir()
    (other / "keep.txt").write_text("x")
    cli_fails(
        ["convert", str(logs / "robot"), "-o", str(other), "--to", "gnm", "--force", "--no-progress"],
        capsys,
        "not replacing",
    )
    assert (other / "keep.txt").read_text() == "x"
