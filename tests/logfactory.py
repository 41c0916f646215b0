"""Small real logs for tests, written with the real LogWriter (importable: tests/ is on pythonpath)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from legnav.log import LogWriter
from legnav.schemas import Action, CameraSpec, LogKind, LogMetadata, Role, Source, messages, topics

T0_NS = 1_700_000_000 * 1_000_000_000
HUMAN_CAMERAS = ("head", "chest", "waist")


def jpeg_of(seed: int, size: int = 32) -> bytes:
    """A small real JPEG whose content depends on `seed`."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def write_walk_log(
    path: Path,
    *,
    steps: int = 5,
    cameras: tuple[str, ...] = HUMAN_CAMERAS,
    drop: set[tuple[int, str]] = frozenset(),  # type: ignore[assignment]
    jitter_ns: int = 0,
    kind: LogKind = LogKind.SIM,
    chunk_size_bytes: int = 256 * 1024,
) -> Path:
    """A sim-like log: `steps`+1 /step messages, one frame per camera each (except
    the (step, camera) pairs in `drop`), /pose, /action (EXPERT) and /episode."""
    rig = tuple(CameraSpec(c, Role.HUMAN, 0.6 + 0.4 * i, 5.0 * i, 32, 32) for i, c in enumerate(cameras))
    with LogWriter(
        path, LogMetadata(kind=kind, rig=rig, world="test", seed=0), chunk_size_bytes=chunk_size_bytes
    ) as log:
        log.write(
            topics.EPISODE, messages.episode(T0_NS, 0, start=(0, 0, 0), goal=(0.2 * steps, 0, 0)), log_time_ns=T0_NS
        )
        for i in range(steps + 1):
            t = T0_NS + i * 1_000_000_000
            log.write(topics.STEP, messages.step(t, i), log_time_ns=t)
            for k, cam in enumerate(cameras):
                if (i, cam) in drop:
                    continue
                ts = t + (k - 1) * jitter_ns
                log.write(
                    topics.image_topic(cam), messages.compressed_image(ts, jpeg_of(i * 10 + k), cam), log_time_ns=ts
                )
            log.write(topics.POSE, messages.pose_stamped(t, 0.2 * i, 0.0, 0.0), log_time_ns=t)
            if i < steps:
                log.write(topics.ACTION, messages.nav_action(t, i, Action.FORWARD, Source.EXPERT), log_time_ns=t)
    return path


def collect_rig_logs(root: Path, render_cache: Path) -> Path:
    """`root`/human (3 sim demos of 4 steps, human rig) and `root`/robot (3 walks of up to 5
    steps, robot camera), NavWorld at 64 px: real sim logs of both rigs for the converters."""
    import pytest

    from legnav.sim import make_world
    from legnav.sim.collect import collect_demos, collect_walks

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("LEGNAV_CACHE_DIR", str(render_cache))
        world = make_world("navworld", image_size=64)
        try:
            collect_demos(world, root / "human", n=3, steps=4, rig="human", progress=False)
            collect_walks(world, root / "robot", n=3, max_steps=5, progress=False)
        finally:
            world.close()
    return root


def run_cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """`legnav argv` in this process: (exit code, stdout, stderr) of this call only."""
    from legnav.cli import main

    capsys.readouterr()
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def cli_fails(argv: list[str], capsys, *words: str) -> str:
    """`legnav argv` must fail as bad input does: exit 2 and one stderr line holding `words`."""
    rc, _, err = run_cli(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]
