"""Live equals the harness: the map policy driven over zenoh stops at the goal as often as `legnav eval`.

    python bench/live_nav.py demo/models/navworld.map.npz --realism real --distance 2 --episodes 20

For each of `legnav eval`'s tasks (task seed, distance) the harness's episode (`run_episode`, what
`legnav eval` runs) and a live one: a real zenoh robot agent on 127.0.0.1 serving the sim under the
same realism and the same episode key (so the same moves and frames follow the same commands), a
controller with the same map policy, the goal photo as a file written by OpenCV (or Pillow, or ffmpeg:
`--writer`), autonomy on until the policy stops or the step limit. Both verdicts are the photo-pose
protocol's (stopped within one step and half a turn of where the goal photo was taken; the live one
from the served robot's true pose, which the policy never reads). Prints one JSON line: both rates
with 95 % intervals and how many episodes agree. Every wait is bounded.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from legnav.learning.evaluation.evaluate import EvalConfig, run_episode, task_rng, wilson_interval
from legnav.learning.nav.map_policy import MapPolicy
from legnav.learning.nav.place_map import PlaceMap
from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.autonomy import read_goal
from legnav.robot_link.controller import Controller, DriveConfig
from legnav.robot_link.session import SessionConfig
from legnav.robot_link.sim_adapter import SimAdapter
from legnav.sim import NavEnv, make_world
from legnav.sim.env import pose_at_goal
from legnav.sim.realism import parse_realism
from legnav.sim.render import decode_jpeg

EPISODE_TIME_LIMIT_S = 60.0


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def write_goal(rgb: np.ndarray, path: Path, writer: str) -> Path:
    """The goal photo as an ordinary JPEG file, written by another program than the sim's encoder."""
    if writer == "opencv":
        assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    elif writer == "pillow":
        from PIL import Image

        Image.fromarray(rgb).save(path, quality=90)
    elif writer == "ffmpeg":
        png = path.with_suffix(".png")
        cv2.imwrite(str(png), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        ff = shutil.which("ffmpeg")
        if ff is None:
            raise SystemExit("--writer ffmpeg: no ffmpeg on PATH")
        subprocess.run([ff, "-loglevel", "error", "-y", "-i", str(png), "-q:v", "3", str(path)], check=True)
    else:
        raise SystemExit(f"--writer {writer}: choose opencv, pillow or ffmpeg")
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("map")
    p.add_argument("--realism", default="real")
    p.add_argument("--distance", type=int, default=2)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=1000, help="task seed (legnav eval's default)")
    p.add_argument("--period-s", type=float, default=0.3, help="the served robot's action period")
    p.add_argument("--writer", default="opencv", choices=("opencv", "pillow", "ffmpeg"))
    a = p.parse_args()
    realism = parse_realism(a.realism)
    pmap = PlaceMap.load(a.map)
    world = make_world(pmap.world, image_size=64)
    policy = MapPolicy(pmap)
    cfg = EvalConfig(distances=(a.distance,), episodes=a.episodes, seed=a.seed, realism=realism, record=False)
    limit = int(math.ceil(cfg.step_limit_factor * a.distance))
    half = math.radians(world.turn_deg) / 2
    env = NavEnv(world, realism, end_at_goal=False)
    rng = task_rng(a.seed, a.distance)
    ep = free_endpoint()
    agent = Agent(
        SimAdapter(world, world.states()[0], action_period_s=a.period_s, realism=realism),
        AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=20),
    ).start()
    adapter = agent.adapter
    assert isinstance(adapter, SimAdapter)
    rows = []
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        try:
            for i in range(a.episodes):
                start, goal = world.sample_task(rng, a.distance)
                cam = world.human_cameras[int(rng.integers(len(world.human_cameras)))]
                h, _ = run_episode(
                    world, env, policy, start=start, goal=goal, distance=a.distance, index=i, goal_camera=cam,
                    cfg=cfg, name="map", log_path=None,
                )  # fmt: skip
                goal_pose = env.goal_pose
                path = write_goal(decode_jpeg(env.goal_jpeg), Path(tmp) / f"goal_{i}.jpg", a.writer)
                adapter.reset(start, key=("episode", *env.key))  # the harness's streams: the same moves and frames
                ctl = Controller(
                    DriveConfig(
                        session=SessionConfig(connect=(ep,), lease_s=0.5),
                        connect_timeout_s=10.0,
                        step_limit=limit,
                        goal_pose=goal_pose,
                    ),
                    policy=policy,
                    goal_rgb=read_goal(path),
                    goal_jpeg=path.read_bytes(),
                )
                ctl.start()
                try:
                    ctl.set_autonomy(True)
                    ended = ctl.ended.wait(EPISODE_TIME_LIMIT_S)
                    time.sleep(2 * a.period_s)  # the last command executed
                    stopped = ctl.arrival is not None
                    sent = [act.name for _, act, _ in ctl.sent]
                finally:
                    ctl.close()
                at = pose_at_goal(adapter.pose(), goal_pose, radius_m=world.step_m, half_turn_rad=half)
                rows.append(
                    {
                        "harness": bool(h.stopped_at_goal),
                        "live": bool(stopped and at),
                        "ended": bool(ended),
                        "same_actions": sent == h.actions,
                    }
                )
                print(json.dumps({"episode": i, **rows[-1]}), file=sys.stderr)
        finally:
            agent.close()
    n = len(rows)
    hs, ls = sum(r["harness"] for r in rows), sum(r["live"] for r in rows)
    print(
        json.dumps(
            {
                "map": a.map,
                "realism": realism.spec(),
                "distance": a.distance,
                "episodes": n,
                "seed": a.seed,
                "writer": a.writer,
                "harness_stopped_at_goal": hs,
                "harness_ci95": [round(x, 3) for x in wilson_interval(hs, n)],
                "live_stopped_at_goal": ls,
                "live_ci95": [round(x, 3) for x in wilson_interval(ls, n)],
                "agree": sum(r["harness"] == r["live"] for r in rows),
                "same_actions": sum(r["same_actions"] for r in rows),
                "all_ended_by_themselves": all(r["ended"] for r in rows),
                "wall_s": round(time.monotonic() - t0, 1),
            }
        )
    )


if __name__ == "__main__":
    main()
