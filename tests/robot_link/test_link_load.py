"""A recorded robot run under CPU load: every step keeps the frame and the pose of the
state its command was sent from, over real zenoh sessions on 127.0.0.1.

The load is busy processes on every core (twice over), as a policy, a viewer or a
build beside the controller would make it. Each controller session presses a key the
moment it is connected, when the robot's pose has come but its frame may still be on
the way: the race that once gave a step the pose after its own move."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from linkrig import KEY_OF, drive_config, free_endpoint, serve

from legnav.robot_link.controller import Controller
from legnav.schemas import Action, LogKind, Source, topics
from legnav.log.reader import LogReader
from legnav.log.steps import read_steps
from legnav.schemas.messages import stamp_ns

SESSIONS = 40
"""Sessions per run: before the fix about one in ten of them recorded a wrong step
under this load, so 40 miss it with a chance of about 1 in 70."""


@pytest.fixture
def cpu_load() -> Iterator[int]:
    """Two busy processes per core for the length of the test."""
    n = 2 * (os.cpu_count() or 2)
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        yield n
    finally:
        for h in hogs:
            h.kill()
        for h in hogs:
            h.wait(10)


@pytest.fixture(scope="module")
def world() -> Any:
    from legnav.sim import make_world

    return make_world("navworld", seed=0, image_size=64)


def test_each_recorded_step_has_the_pose_and_frame_it_was_sent_from_under_load(
    world: Any, tmp_path: Path, cpu_load: int
) -> None:
    start = world.states()[0]
    wrong: list[str] = []
    t0 = time.monotonic()
    for n in range(SESSIONS):
        ep, log = free_endpoint(), tmp_path / f"run{n}.mcap"
        agent = serve(world, start, ep, period_s=0.05)
        states = [start]
        try:
            with Controller(drive_config(ep, record=log)) as ctl:
                for i, action in enumerate((Action.LEFT, Action.RIGHT)):
                    ctl.press(KEY_OF[action])  # the first one at once: no waiting for a frame
                    st = ctl.wait_status(lambda s, i=i: s.executed == i + 1, 5.0)
                    assert st is not None, f"session {n}: command {i} was not executed"
                    states.append(world.move(states[-1], action)[0])
                    assert ctl.wait_frame(st.stamp_ns, 5.0)  # look, then press
        finally:
            agent.close()
        steps = read_steps(log)
        with LogReader(log) as r:
            assert r.metadata is not None and r.metadata.kind == LogKind.ROBOT
            frame_stamps = {stamp_ns(m) for _, m in r.decoded([topics.image_topic("robot")])}
        assert [s.index for s in steps] == [0, 1]
        for s, state in zip(steps, states):
            rec = s.action()
            assert rec is not None and rec.source == Source.TELEOP
            pose_ok = s.pose is not None and s.pose == pytest.approx(world.pose(state))
            frame_ok = "robot" in s.frames and s.frames["robot"].data == world.jpeg(state, "robot")
            if not (pose_ok and frame_ok and s.stamp_ns in frame_stamps):
                wrong.append(
                    f"session {n} step {s.index}: pose {'ok' if pose_ok else 'WRONG'}, "
                    f"frame {'ok' if frame_ok else 'WRONG'}, stamped "
                    f"{'at' if s.stamp_ns in frame_stamps else 'at no'} robot frame"
                )
    print(f"{SESSIONS} sessions under {cpu_load} busy processes in {time.monotonic() - t0:.1f} s")
    assert not wrong, f"{len(wrong)} of {2 * SESSIONS} steps recorded wrong: " + "; ".join(wrong)


@pytest.mark.parametrize("kind", [LogKind.ROBOT, LogKind.SIM])
def test_a_robot_log_step_takes_the_newest_pose_and_frame_at_or_before_it(tmp_path: Path, kind: LogKind) -> None:
    """A step stamped between the robot's pose and frame 40 ms before it and the pose and
    frame after its own move 2 ms after it: a robot log's step keeps the ones before (other
    logs keep the nearest, as before)."""
    from logfactory import T0_NS, jpeg_of

    from legnav.schemas import LogMetadata, messages
    from legnav.log import LogWriter

    log, t = tmp_path / "run.mcap", T0_NS
    before, after = t - 40_000_000, t + 2_000_000
    with LogWriter(log, LogMetadata(kind=kind)) as w:
        for ts, x, seed in ((before, 0.0, 1), (after, 0.2, 2)):
            w.write(topics.POSE, messages.pose_stamped(ts, x, 0.0, 0.0), log_time_ns=ts)
            w.write(topics.image_topic("robot"), messages.compressed_image(ts, jpeg_of(seed), "robot"), log_time_ns=ts)
        w.write(topics.STEP, messages.step(t, 0), log_time_ns=t)
        w.write(topics.STEP, messages.step(t, 1), log_time_ns=t)  # a second key before a new frame came
    steps = read_steps(log)
    x, frame = (0.0, jpeg_of(1)) if kind == LogKind.ROBOT else (0.2, jpeg_of(2))
    assert [s.index for s in steps] == [0, 1]
    assert all(s.pose is not None and s.pose[0] == pytest.approx(x) for s in steps)
    if kind == LogKind.ROBOT:  # both steps answered the frame before them
        assert [s.frames["robot"].data for s in steps] == [frame, frame]
    else:  # the nearest frame (to one of the two)
        assert frame in [s.frames["robot"].data for s in steps if "robot" in s.frames]
