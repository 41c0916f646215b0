"""Collectors and `legnav sim`: real logs, opened by `legnav info` and read_steps."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from legnav.cli import main
from legnav.log import LogReader, read_steps
from legnav.schemas import Action, LogKind, Outcome, Source, topics
from legnav.sim import make_world
from legnav.sim.collect import collect_demos, collect_walks

HUMAN = ("head", "chest", "waist")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "render-cache"))


def _info(path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    capsys.readouterr()
    assert main(["info", "--json", str(path)]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[0])


def _payloads(path: Path) -> list[tuple[str, int, bytes]]:
    with LogReader(path) as r:
        return [(m.topic, m.log_time_ns, m.data) for m in r.messages()]


def test_demos_cli_logs_open_in_info_with_expected_topics_and_counts(tmp_path, capsys) -> None:
    out = tmp_path / "human"
    argv = [
        "sim",
        "demos",
        "--world",
        "navworld",
        "-n",
        "3",
        "--steps",
        "4",
        "--seed",
        "0",
        "--image-size",
        "64",
        "-o",
        str(out),
        "--quiet",
        "--json",
    ]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 3 and summary["steps"] == 12 and summary["frames"] == 3 * 5 * 3
    logs = sorted(out.glob("*.mcap"))
    assert [p.name for p in logs] == ["ep_000000.mcap", "ep_000001.mcap", "ep_000002.mcap"]
    assert not list(out.glob("*.partial"))
    for path in logs:
        info = _info(path, capsys)
        counts = {t["topic"]: t["count"] for t in info["topics"]}
        assert counts == {
            "/step": 5,
            "/pose": 5,
            "/action": 4,
            "/episode": 2,
            **{topics.image_topic(c): 5 for c in HUMAN},
            **{topics.camera_info_topic(c): 1 for c in HUMAN},
        }
        assert info["complete"] and info["kind"] == "sim" and info["cameras"] == sorted(HUMAN)
        rec = info["metadata"]["legnav"]
        assert rec["world"] == "navworld" and rec["seed"] == "0" and rec["collector"] == "demos"
        assert [c["name"] for c in info["rig"]] == list(HUMAN)


def test_demo_steps_replay_the_expert_path(tmp_path) -> None:
    world = make_world("navworld", image_size=64)
    try:
        collect_demos(world, tmp_path, n=2, steps=5, seed=3, progress=False)
        for path in sorted(tmp_path.glob("*.mcap")):
            steps = read_steps(path)
            assert [s.index for s in steps] == list(range(6))
            assert all(set(s.frames) == set(HUMAN) for s in steps)
            actions = [s.action() for s in steps]
            assert all(a is not None and a.source == Source.EXPERT and not a.blocked for a in actions[:5])
            assert actions[5] is None
            with LogReader(path) as r:
                eps = [msg for _, msg in r.decoded([topics.EPISODE])]
                assert r.metadata.kind == LogKind.SIM and r.metadata.world == "navworld"
            assert [e.outcome for e in eps] == [Outcome.RUNNING, Outcome.SUCCESS]
            assert eps[0].optimal_distance == 5 and eps[1].steps_taken == 5
            # Replaying the logged actions from the logged start reaches the logged goal, pose by pose.
            state = world.nearest_state(*steps[0].pose)
            for s in steps:
                assert s.pose == pytest.approx(world.pose(state))
                assert s.frames["chest"].data == world.jpeg(state, "chest")
                if s.action() is not None:
                    state, blocked = world.move(state, s.action().action)
                    assert not blocked
            assert world.pose(state) == pytest.approx((eps[1].goal.x, eps[1].goal.y, world.pose(state)[2]))
            heads = [s.frames["head"].data for s in steps]
            assert len(set(heads)) == len(heads)  # every step shows something new
            assert len({steps[0].frames[c].data for c in HUMAN}) == 3  # and every camera differs
    finally:
        world.close()


def test_same_arguments_give_byte_identical_payloads(tmp_path) -> None:
    a = make_world("navworld", image_size=64, cache_dir=tmp_path / "cache-a")
    b = make_world("navworld", image_size=64, disk_cache=False)
    try:
        collect_demos(a, tmp_path / "a", n=2, steps=4, seed=9, progress=False)
        collect_demos(b, tmp_path / "b", n=2, steps=4, seed=9, progress=False)
        collect_demos(b, tmp_path / "c", n=1, steps=4, seed=9, first_episode=1, progress=False)
        collect_demos(b, tmp_path / "d", n=1, steps=4, seed=10, progress=False)
    finally:
        a.close()
        b.close()
    for name in ("ep_000000.mcap", "ep_000001.mcap"):
        assert _payloads(tmp_path / "a" / name) == _payloads(tmp_path / "b" / name)
    assert _payloads(tmp_path / "c" / "ep_000001.mcap") == _payloads(tmp_path / "a" / "ep_000001.mcap")
    assert _payloads(tmp_path / "d" / "ep_000000.mcap") != _payloads(tmp_path / "a" / "ep_000000.mcap")


def test_workers_write_the_same_bytes(tmp_path) -> None:
    world = make_world("navworld", image_size=64)
    try:
        one = collect_walks(world, tmp_path / "one", n=4, max_steps=5, seed=2, progress=False)
        two = collect_walks(world, tmp_path / "two", n=4, max_steps=5, seed=2, workers=2, progress=False)
    finally:
        world.close()
    assert two.workers == 2 and one.episodes == two.episodes == 4 and one.steps == two.steps
    for a, b in zip(one.paths, two.paths):
        assert a.name == b.name and _payloads(a) == _payloads(b)
    assert not list((tmp_path / "two").glob("*.partial"))


def test_robot_rig_gives_the_same_demonstrations_from_the_robot_camera(tmp_path) -> None:
    world = make_world("navworld", image_size=64)
    try:
        collect_demos(world, tmp_path / "human", n=2, steps=3, seed=4, progress=False)
        collect_demos(world, tmp_path / "robot", n=2, steps=3, seed=4, rig="robot", progress=False)
    finally:
        world.close()
    for name in ("ep_000000.mcap", "ep_000001.mcap"):
        human, robot = read_steps(tmp_path / "human" / name), read_steps(tmp_path / "robot" / name)
        assert [s.pose for s in human] == [s.pose for s in robot]
        assert [s.action() and s.action().action for s in human] == [s.action() and s.action().action for s in robot]
        assert all(set(s.frames) == {"robot"} for s in robot)
        with LogReader(tmp_path / "robot" / name) as r:
            assert [c.name for c in r.metadata.rig] == ["robot"]


def test_walks_end_at_a_collision_or_the_step_budget(tmp_path, capsys) -> None:
    world = make_world("navworld", image_size=64)
    try:
        result = collect_walks(world, tmp_path, n=6, max_steps=8, seed=1, progress=False)
    finally:
        world.close()
    assert result.episodes == 6
    for path in sorted(tmp_path.glob("*.mcap")):
        steps = read_steps(path)
        acts = [s.action() for s in steps[:-1]]
        assert steps[-1].action() is None and all(a is not None and a.source == Source.EXPERT for a in acts)
        assert 1 <= len(acts) <= 8 and set(steps[0].frames) == {"robot"}
        with LogReader(path) as r:
            outcome = [msg.outcome for _, msg in r.decoded([topics.EPISODE])][-1]
        blocked = [a.blocked for a in acts]
        assert not any(blocked[:-1])  # a walk stops at its first collision
        if blocked[-1]:
            assert outcome == Outcome.ABORTED and steps[-1].pose == steps[-2].pose
        else:
            assert outcome == Outcome.SUCCESS and len(acts) == 8
        for a, s0, s1 in zip(acts, steps, steps[1:]):
            if a.action == Action.STAY:
                assert s0.pose == s1.pose
        counts = {t["topic"]: t["count"] for t in _info(path, capsys)["topics"]}
        assert counts["/step"] == counts["/pose"] == counts[topics.image_topic("robot")] == len(acts) + 1
        assert counts["/action"] == len(acts)
    assert result.blocked_endings >= 1  # in a 4 m room some walks hit something


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    out = tmp_path / "d"
    base = ["sim", "demos", "-n", "1", "--steps", "2", "--image-size", "64", "--quiet", "-o", str(out)]
    assert main(base) == 0
    capsys.readouterr()
    assert main(base) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "already holds 1 of these episodes (first ep_000000.mcap)" in err
    assert main([*base, "--force"]) == 0
    for argv, message in (
        (["sim", "demos", "-n", "1", "--world", "mars", "-o", str(tmp_path / "x")], "--world must be one of"),
        (
            ["sim", "demos", "-n", "1", "--steps", "0", "-o", str(tmp_path / "x")],
            "argument --steps: expected an integer in 1..3599",
        ),
        (
            ["sim", "demos", "-n", "1", "--steps", "400", "--image-size", "64", "-o", str(tmp_path / "x")],
            "--steps 400: no start and goal 400 steps apart in navworld",
        ),
        (
            ["sim", "walks", "-n", "1", "--max-steps", "0", "-o", str(tmp_path / "x")],
            "argument --max-steps: expected an integer",
        ),
        (["sim", "snapshot", "-o", str(tmp_path / "x.gif")], "use a .png or .jpg"),
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("legnav: error: ") and message in err and err.count("\n") == 1, err
    assert not (tmp_path / "x").exists() or not list((tmp_path / "x").glob("*.mcap"))


def test_snapshot_and_info_commands(tmp_path, capsys) -> None:
    import cv2

    png = tmp_path / "nav.png"
    assert (
        main(
            [
                "sim",
                "snapshot",
                "--world",
                "navworld",
                "--image-size",
                "64",
                "--tile",
                "64",
                "--states",
                "2",
                "-o",
                str(png),
            ]
        )
        == 0
    )
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 5 * 64 and img.std() > 10
    capsys.readouterr()
    assert main(["sim", "info", "--world", "officeworld", "--image-size", "64"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["turn_deg"] == 90 and info["headings"] == 4 and info["states"] > 1000
    assert info["cache_file"].endswith(".sqlite") and len(info["rig"]) == 4


def test_every_sim_command_has_help_with_an_example() -> None:
    for cmd in ("demos", "walks", "snapshot", "info"):
        out = subprocess.run(
            [sys.executable, "-m", "legnav", "sim", cmd, "--help"], capture_output=True, text=True, timeout=60
        )
        assert out.returncode == 0 and "Example:" in out.stdout and f"legnav sim {cmd}" in out.stdout


def test_a_terminated_collector_leaves_only_whole_episodes(tmp_path) -> None:
    import os
    import signal
    import time

    out = tmp_path / "demos"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "legnav",
            "sim",
            "demos",
            "-n",
            "200",
            "--steps",
            "10",
            "--image-size",
            "64",
            "--no-disk-cache",
            "--quiet",
            "-o",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "ep_000002.mcap").exists():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0
    logs = sorted(out.glob("*.mcap"))
    assert 3 <= len(logs) < 200 and not list(out.glob("*.partial"))
    assert [p.name for p in logs] == [f"ep_{k:06d}.mcap" for k in range(len(logs))]
    for path in logs:
        with LogReader(path) as r:
            assert not r.truncated and r.message_counts()["/step"] == 11
