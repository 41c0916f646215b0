"""Real faults, as users meet them: a full disk (a small tmpfs), SIGINT and SIGTERM in
the middle of a write, and files that are not checkpoints. Each ends in one line that
names the file, a non-zero exit, no temporary file, and a recorded log that recovers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from toy_world import ToyWorld
from logfactory import write_walk_log
from smalldisk import fill, small_disk


def legnav(*args: str, timeout: float = 120, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "legnav", *args], capture_output=True, text=True, timeout=timeout, env=env
    )


def error_line(out: subprocess.CompletedProcess) -> str:
    """The one error line; warnings before it are allowed, a traceback is not."""
    assert "Traceback" not in out.stderr, out.stderr
    errors = [line for line in out.stderr.splitlines() if line.startswith("legnav: error: ")]
    assert len(errors) == 1, out.stderr
    return errors[0]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*") if ".tmp-" in p.name or p.name.endswith((".partial", ".rewrite")))


def in_process(argv: list[str], capsys) -> tuple[int, str]:
    """`legnav ARGV` in this process (torch is imported once for all): exit code and stderr."""
    from legnav.cli import main

    code = main(argv)
    return code, capsys.readouterr().err


@pytest.fixture
def cache_env(tmp_path: Path) -> dict:
    return dict(os.environ, LEGNAV_CACHE_DIR=str(tmp_path / "cache"))


def test_record_on_a_full_disk_stops_with_one_line_and_the_log_recovers(tmp_path: Path) -> None:
    with small_disk(tmp_path, 512) as disk:
        log = disk / "walk.mcap"
        out = legnav(
            "record",
            "--camera",
            "head=synth:1",
            "--camera",
            "chest=synth:2",
            "--size",
            "320x240",
            "-o",
            str(log),
            "--duration",
            "60",
            "--quiet",
            timeout=90,
        )
        assert out.returncode == 2, out.stderr
        line = error_line(out)
        assert str(log) in line and "disk full" in line and "legnav recover" in line, line
        assert leftovers(disk) == []
        fixed = tmp_path / "fixed.mcap"
        rec = legnav("recover", str(log), "-o", str(fixed))
        assert rec.returncode == 0, rec.stderr
        assert int(rec.stdout.split()[1]) > 10 and "broke off" in rec.stdout


def test_recover_onto_a_full_disk_leaves_nothing(tmp_path: Path) -> None:
    src = write_walk_log(tmp_path / "walk.mcap", steps=400)
    with small_disk(tmp_path, 64) as disk:
        out = legnav("recover", str(src), "-o", str(disk / "fixed.mcap"))
        assert out.returncode == 2
        line = error_line(out)
        assert str(disk / "fixed.mcap") in line and "disk full" in line, line
        assert sorted(p.name for p in disk.iterdir()) == []


def test_sim_demos_on_a_full_disk_keep_the_finished_episodes(tmp_path: Path, cache_env: dict) -> None:
    with small_disk(tmp_path, 160) as disk:
        out = legnav(
            "sim",
            "demos",
            "-n",
            "20",
            "--steps",
            "6",
            "--image-size",
            "64",
            "-o",
            str(disk / "demos"),
            "--quiet",
            env=cache_env,
            timeout=300,
        )
        assert out.returncode == 2, out.stderr
        line = error_line(out)
        assert str(disk / "demos" / "ep_") in line and ".partial" not in line and "disk full" in line, line
        assert leftovers(disk) == []
        done = sorted((disk / "demos").glob("*.mcap"))
        assert 0 < len(done) < 20
        info = legnav("info", "--json", *map(str, done))
        assert info.returncode == 0 and '"complete": true' in info.stdout


def test_checkpoint_on_a_full_disk_is_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path / "cache"))
    demos = ToyWorld(n=4, image_size=32).write_demos(tmp_path / "d.mcap", episodes=4, seed=0)
    with small_disk(tmp_path, 48) as disk:
        code, err = in_process(
            [
                "train",
                "fdn",
                str(demos),
                "-o",
                str(disk / "fdn.pt"),
                "--preset",
                "tiny",
                "--steps",
                "2",
                "--batch-size",
                "4",
                "--threads",
                "1",
                "--quiet",
            ],
            capsys,
        )
        errors = [line for line in err.splitlines() if line.startswith("legnav: error: ")]
        assert code == 2 and len(errors) == 1 and "Traceback" not in err, err
        assert str(disk / "fdn.pt") in errors[0] and "disk full" in errors[0], err
        assert sorted(p.name for p in disk.iterdir()) == []


def test_label_flow_on_a_full_disk_keeps_the_old_sidecar(tmp_path: Path) -> None:
    with small_disk(tmp_path, 256) as disk:
        demos = ToyWorld(n=4, image_size=32).write_demos(disk / "d.mcap", episodes=3, seed=0)
        assert legnav("label", "flow", str(demos), "--quiet").returncode == 0
        sidecar = disk / "d.labels.mcap"
        before = sidecar.read_bytes()
        fill(disk, leave_kib=0)
        out = legnav("label", "flow", str(demos), "--quiet")
        assert out.returncode == 2
        line = error_line(out)
        assert str(sidecar) in line and "disk full" in line, line
        assert sidecar.read_bytes() == before and leftovers(disk) == []


def _wait_for(pattern: str, folder: Path, proc: subprocess.Popen, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and proc.poll() is None:
        if list(folder.glob(pattern)):
            return True
        time.sleep(0.005)
    return False


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recover_interrupted_leaves_no_temporary_file(sig: int, tmp_path: Path) -> None:
    src = write_walk_log(tmp_path / "big.mcap", steps=3000)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-m", "legnav", "recover", str(src), "-o", str(out_dir / "fixed.mcap")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert _wait_for(".fixed.mcap.tmp-*", out_dir, proc, 60), "recover never started writing"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err, err
    left = sorted(p.name for p in out_dir.iterdir())
    if proc.returncode == 0:  # the signal came as the last bytes went out: then the output is whole
        assert left == ["fixed.mcap"]
        from legnav.log import LogReader

        with LogReader(out_dir / "fixed.mcap") as fixed, LogReader(src) as original:
            assert fixed.message_counts() == original.message_counts()
    else:
        assert left == []  # neither a temporary file nor a half output


def test_training_interrupted_leaves_no_temporary_checkpoint(tmp_path: Path, cache_env: dict) -> None:
    sig = signal.SIGTERM  # SIGINT takes the same way out (recover's test sends both)
    demos = ToyWorld(n=4, image_size=32).write_demos(tmp_path / "d.mcap", episodes=4, seed=0)
    out_dir = tmp_path / "models"
    out_dir.mkdir()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "legnav",
            "train",
            "fdn",
            str(demos),
            "-o",
            str(out_dir / "fdn.pt"),
            "--preset",
            "tiny",
            "--steps",
            "100000",
            "--checkpoint-every",
            "1",
            "--batch-size",
            "4",
            "--threads",
            "1",
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=cache_env,
    )
    try:
        # a first whole checkpoint, then the signal while a later one is being written
        assert _wait_for("fdn.pt", out_dir, proc, 120), "training never saved"
        assert _wait_for(".fdn.pt.tmp-*", out_dir, proc, 60), "training saved only once"
        proc.send_signal(sig)  # most likely mid-save: a checkpoint is written every step
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err, err
    assert leftovers(out_dir) == [] and (out_dir / "fdn.pt").is_file()


def test_a_file_that_is_not_a_checkpoint_is_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path / "cache"))
    demos = ToyWorld(n=4, image_size=32).write_demos(tmp_path / "d.mcap", episodes=2, seed=0)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(os.urandom(3000))
    pickled = tmp_path / "pickled.pt"
    import pickle
    import zipfile

    with zipfile.ZipFile(pickled, "w") as z:  # a zip, as torch writes, with a pickle of code inside
        z.writestr("archive/data.pkl", pickle.dumps(subprocess.Popen))
    for argv in (
        ["train", "idm", "--fdn", str(junk), str(demos), "-o", str(tmp_path / "idm.pt")],
        ["label", "idm", "--fdn", str(junk), "--idm", str(junk), str(demos)],
        ["eval", "--world", "navworld", "--policy", str(junk), "-o", str(tmp_path / "ev")],
        ["train", "fdn", str(demos), "-o", str(junk), "--resume"],
        ["train", "fdn", str(demos), "-o", str(pickled), "--resume"],
    ):
        code, err = in_process(argv, capsys)
        assert code == 2, (argv, err)
        assert err.count("\n") == 1 and "not a legnav checkpoint" in err and "Traceback" not in err, (argv, err)


def test_wrong_kind_of_log_is_refused_before_any_work(tmp_path: Path, monkeypatch, capsys) -> None:
    """Random walks are not demonstrations, and a robot camera is not a human one:
    imitation and the labellers say what they found and what they expect."""
    world = ToyWorld(n=4, image_size=32)
    walks = world.write_walks(tmp_path / "walks" / "w.mcap", episodes=3, seed=1, max_steps=5)
    demos = world.write_demos(tmp_path / "demos" / "d.mcap", episodes=2, seed=0)
    robot_only = world.write_demos(tmp_path / "robot" / "r.mcap", episodes=2, seed=0, cameras=(world.robot_camera,))
    cases = [
        (["train", "imitation", str(demos), str(walks), "-o", str(tmp_path / "u.pt")], walks, "is a random walk"),
        (["label", "flow", str(walks)], walks, "is a random walk"),
        (["label", "flow", str(robot_only)], robot_only, "has no human camera (it has"),
    ]
    monkeypatch.setenv("LEGNAV_CACHE_DIR", str(tmp_path / "cache"))
    for argv, culprit, message in cases:
        code, err = in_process(argv, capsys)
        assert code == 2 and err.count("\n") == 1, (argv, err)
        assert str(culprit) in err and message in err, err
        assert "expects demonstrations" in err or "labels human demonstrations" in err
    assert not list(tmp_path.rglob("*.labels.mcap")) and not (tmp_path / "u.pt").exists()
    code, err = in_process(["label", "flow", str(robot_only), "--cameras", world.robot_camera, "--quiet"], capsys)
    assert code == 0, err


def test_one_bad_file_among_many(tmp_path: Path, capsys) -> None:
    """`info` reports every file and marks the bad one; the other commands stop before
    any work, naming it, and write nothing."""
    import json as json_

    from legnav.cli import main

    logs = tmp_path / "logs"
    for name in ("a.mcap", "c.mcap"):
        write_walk_log(logs / name, steps=3)
    (logs / "b.mcap").write_text("not a log\n")
    assert main(["info", str(logs)]) == 2
    out = capsys.readouterr()
    assert out.out.count("kind       sim") == 2 and "b.mcap\n  BAD        not an MCAP file" in out.out
    assert out.err.strip().count("\n") == 0 and str(logs / "b.mcap") in out.err
    assert main(["info", "--json", str(logs)]) == 2
    rows = [json_.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [("error" in r) for r in rows] == [False, True, False]
    for argv in (
        ["replay", str(logs), "--save", str(tmp_path / "all.rrd")],
        ["label", "flow", str(logs)],
        ["eval", "labels", str(logs)],
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(logs / "b.mcap") in err and "not an MCAP file" in err, err
    assert not (tmp_path / "all.rrd").exists() and not list(logs.glob("*.labels.mcap"))


def test_logs_without_frames_say_so(tmp_path: Path, capsys) -> None:
    from legnav.cli import main

    log = write_walk_log(tmp_path / "blind.mcap", steps=3, cameras=())
    assert main(["train", "imitation", str(log), "-o", str(tmp_path / "u.pt"), "--steps", "1"]) == 2
    err = capsys.readouterr().err
    assert "no camera frames at any step" in err and "seen by  in" not in err and err.count("\n") == 1, err


def test_replay_web_stopped_by_sigterm_stops_its_server(tmp_path: Path) -> None:
    """SIGTERM unwinds like Ctrl-C: the rerun server goes and its ports are free again."""
    import socket

    import psutil

    from servers import Served
    from simlogs import write_sim_log

    served = Served(write_sim_log(tmp_path / "sim.mcap", episodes=1))
    try:
        children = psutil.Process(served.proc.pid).children(recursive=True)
        ports = [
            c.laddr.port for ch in children for c in ch.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN
        ]
        assert len(ports) >= 2
        served.proc.send_signal(signal.SIGTERM)
        served.proc.wait(timeout=30)
    finally:
        served.stop()
    assert served.proc.returncode != 0
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(
        ch.is_running() and ch.status() != psutil.STATUS_ZOMBIE for ch in children
    ):
        time.sleep(0.1)
    assert not any(ch.is_running() and ch.status() != psutil.STATUS_ZOMBIE for ch in children)
    for port in ports:  # nobody listens there any more
        with socket.socket() as s:
            assert s.connect_ex(("127.0.0.1", port)) != 0, port


def test_an_impossible_eval_distance_names_distance(tmp_path: Path, capsys) -> None:
    from legnav.cli import main

    assert (
        main(
            [
                "eval",
                "--world",
                "navworld",
                "--policy",
                "oracle",
                "--distance",
                "2,1000",
                "--episodes",
                "1",
                "-o",
                str(tmp_path / "ev"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert (
        err.count("\n") == 1 and "--distance 1000: no start and goal 1000 steps apart" in err and "--steps" not in err
    ), err
    assert not list((tmp_path / "ev").rglob("*.mcap"))  # refused before the first episode
