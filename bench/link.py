"""Robot link: frame-to-command round trip beside a raw zenoh ping-pong, and
frame loss to the recorder at 3 cameras x 30 fps.

    python bench/link.py [--trips 3000] [--record-s 60]

Round trip (loopback, one process, two zenoh sessions each side): the robot
agent publishes a 128x128 JPEG frame, the controller (autonomy, a fixed-action
policy, decision on every frame) decodes it, decides and sends a command, the
agent's control thread receives and passes it through the safety gate and the
adapter. Raw: the same frame payload put by one session, a thread on the other
blocking on a FIFO channel answers with the same command payload, the first
side's thread blocks on its channel for it. Both are interleaved in blocks, so
machine load hits both alike. Policy compute is excluded (the fixed policy
takes ~1 us); JPEG decode, CDR decode and the safety gate are included.

Recording: an agent with 3 cameras at 30 fps (distinct 128x128 JPEGs) and a
recording controller for `--record-s` seconds; every frame the agent published
must be in the log.

`ours` includes the JPEG -> RGB decode of the policy's input; `ours_nodecode` counts
it as policy compute (excluded, as the target says) and hands the policy a ready array.

Prints one JSON line. Targets: p99 (ours, policy compute excluded) - p99 (raw)
<= 2 ms; frames_lost == 0.
"""

from __future__ import annotations

import argparse
import json
import socket
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import zenoh

from legnav.log import LogReader
from legnav.robot_link import codec, qos
from legnav.robot_link.adapter import CapturedFrame, Observation, RobotAdapter
from legnav.robot_link.agent import Agent, AgentConfig
from legnav.robot_link.autonomy import FixedPolicy
from legnav.robot_link.controller import Controller, DriveConfig
from legnav.robot_link.session import SessionConfig, open_session
from legnav.schemas import Action, CameraSpec, Role, Source, topics


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def jpegs(n: int, size: int = 128, seed: int = 0) -> list[bytes]:
    """Distinct, camera-like 128x128 JPEGs (smooth gradients plus noise)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size]
    out = []
    for i in range(n):
        base = (np.stack([xx * 2 + i * 7, yy * 2 + i * 3, (xx + yy) + i * 11], -1) % 256).astype(np.float32)
        img = np.clip(base + rng.normal(0, 12, base.shape), 0, 255).astype(np.uint8)
        out.append(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes())
    return out


class BenchAdapter(RobotAdapter):
    """Cameras cycling through pre-encoded JPEGs; moves do nothing."""

    def __init__(self, cameras: tuple[str, ...], frames: list[bytes]) -> None:
        self._rig = tuple(CameraSpec(c, Role.ROBOT if i == 0 else Role.HUMAN, 0.9) for i, c in enumerate(cameras))
        self.frames = frames
        self.i = 0
        self.action_period_s = 1.0
        self.armed = True
        """False: capture returns no frames (the recording bench arms it once subscribed)."""

    def rig(self) -> tuple[CameraSpec, ...]:
        return self._rig

    def capture(self) -> Observation:
        t = time.time_ns()
        if not self.armed:
            return Observation(t, [], (0.0, 0.0, 0.0))
        self.i += 1
        fs = [CapturedFrame(c.name, t, self.frames[(self.i + k) % len(self.frames)]) for k, c in enumerate(self._rig)]
        return Observation(t, fs, (0.0, 0.0, 0.0))

    def execute(self, action: Action) -> bool:
        return False

    def stop(self) -> None:
        pass

    def pose(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q))


# -- round trip --------------------------------------------------------------


class Ours:
    """`decode=False`: the JPEG -> RGB of the policy's input counts as policy compute
    (excluded, like the policy); True: it is part of the measured path."""

    def __init__(self, frames: list[bytes], *, decode: bool = True) -> None:
        ep = free_endpoint()
        self.got = threading.Event()
        self.t_rx = 0.0

        def received(cmd: codec.Command, rx_ns: int) -> None:  # the robot has the command: stop the clock
            self.t_rx = time.perf_counter()
            self.got.set()

        self.agent = Agent(
            BenchAdapter(("robot",), frames),
            AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=0, status_rate_hz=0.5),
            on_command=received,
        ).start()
        obs = np.zeros((128, 128, 3), np.uint8)
        kw = {} if decode else {"observation": lambda jpeg: obs}
        self.ctl = Controller(
            DriveConfig(session=SessionConfig(connect=(ep,)), decide_every_s=0.0),
            policy=FixedPolicy(Action.FORWARD),
            goal_rgb=np.zeros((8, 8, 3), np.uint8),
            **kw,
        ).start()
        self.ctl.set_autonomy(True)

    def trip(self, timeout_s: float = 2.0) -> float:
        self.got.clear()
        t = time.perf_counter()
        self.agent.publish_frames()
        if not self.got.wait(timeout_s):
            raise RuntimeError("no command came back")
        return self.t_rx - t

    def close(self) -> None:
        self.ctl.close()
        self.agent.close()


class Raw:
    def __init__(self, frame: bytes, command: bytes) -> None:
        ep = free_endpoint()
        self.frame = frame
        self.a = open_session(SessionConfig(listen=(ep,)))
        self.b = open_session(SessionConfig(connect=(ep,)))
        self.pub_frame = self.a.declare_publisher("bench/raw/frame", **qos.frame_publisher())
        self.replies = self.a.declare_subscriber("bench/raw/cmd", zenoh.handlers.FifoChannel(16))
        frames_b = self.b.declare_subscriber("bench/raw/frame", zenoh.handlers.FifoChannel(16))
        pub_cmd = self.b.declare_publisher("bench/raw/cmd", **qos.command_publisher())
        self._stop = False

        def pong() -> None:
            while not self._stop:
                s = frames_b.try_recv() if self._stop else frames_b.recv()
                if s is None:
                    continue
                s.payload.to_bytes()
                pub_cmd.put(command)

        self.frames_b, self.pub_cmd = frames_b, pub_cmd
        self.thread = threading.Thread(target=pong, daemon=True)
        self.thread.start()
        time.sleep(0.5)

    def trip(self) -> float:
        t = time.perf_counter()
        self.pub_frame.put(self.frame)
        self.replies.recv().payload.to_bytes()
        return time.perf_counter() - t

    def close(self) -> None:
        self._stop = True
        self.pub_frame.put(self.frame)  # wake the pong thread
        self.thread.join(2.0)
        for d in (self.replies, self.frames_b, self.pub_cmd, self.pub_frame):
            d.undeclare()
        self.b.close()
        self.a.close()


def round_trip(trips: int, block: int, gap_s: float) -> dict[str, float]:
    frames = jpegs(16)
    frame_payload = codec.encode_frame("robot", time.time_ns(), frames[0])
    command = codec.encode_command(
        action=Action.FORWARD,
        source=Source.POLICY,
        sequence=1,
        stamp_ns=time.time_ns(),
        controller="drive",
        session="bench",
    )
    ours, ours_nd, raw = Ours(frames), Ours(frames, decode=False), Raw(frame_payload, command)
    paths = {"ours": ours, "ours_nodecode": ours_nd, "raw": raw}
    times: dict[str, list[float]] = {k: [] for k in paths}
    try:
        for _ in range(50):  # warm up every path
            for p in paths.values():
                p.trip()
        while len(times["ours"]) < trips:
            for name, path in paths.items():
                for _ in range(block):
                    times[name].append(path.trip())
                    time.sleep(gap_s)  # trips apart, as frames are (30 fps: 33 ms); same for all
        rejected = sum(o.agent.status.rejected_stale + o.agent.status.rejected_sequence for o in (ours, ours_nd))
    finally:
        ours.close()
        ours_nd.close()
        raw.close()
    us = 1e6
    r: dict[str, float] = {"trips": len(times["ours"]), "frame_bytes": len(frame_payload)}
    for name, ts in times.items():
        r[f"{name}_p50_us"] = round(pct(ts, 50) * us, 1)
        r[f"{name}_p99_us"] = round(pct(ts, 99) * us, 1)
    r.update(rejected=rejected, gap_ms=gap_s * 1000)
    r["p99_minus_raw_ms"] = round((r["ours_p99_us"] - r["raw_p99_us"]) / 1000, 3)
    r["p99_nodecode_minus_raw_ms"] = round((r["ours_nodecode_p99_us"] - r["raw_p99_us"]) / 1000, 3)
    # the policy's input, JPEG -> RGB, measured alone (the fixed policy itself takes ~1 us)
    from legnav.robot_link.autonomy import decode_rgb

    dec = []
    for _ in range(500):
        t = time.perf_counter()
        decode_rgb(frames[0])
        dec.append(time.perf_counter() - t)
    r["jpeg_decode_p50_us"] = round(pct(dec, 50) * us, 1)
    r["p50_ratio"] = round(r["ours_p50_us"] / r["raw_p50_us"], 2)
    r["p99_ratio"] = round(r["ours_p99_us"] / r["raw_p99_us"], 2)
    r["p50_nodecode_ratio"] = round(r["ours_nodecode_p50_us"] / r["raw_p50_us"], 2)
    r["p99_nodecode_ratio"] = round(r["ours_nodecode_p99_us"] / r["raw_p99_us"], 2)
    return r


# -- recording ---------------------------------------------------------------


def record(seconds: float, cameras: int, fps: float) -> dict[str, float]:
    ep = free_endpoint()
    names = tuple(f"cam{i}" for i in range(cameras))
    adapter = BenchAdapter(names, jpegs(60, seed=1))
    adapter.armed = False  # no frames until the recording controller is subscribed
    agent = Agent(adapter, AgentConfig(session=SessionConfig(listen=(ep,)), frame_rate_hz=fps)).start()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.mcap"
        ctl = Controller(DriveConfig(session=SessionConfig(connect=(ep,)), record=log)).start()
        time.sleep(0.5)
        adapter.armed = True
        t0 = time.monotonic()
        try:
            from legnav.progress import progress_bar

            for _ in progress_bar(range(int(seconds)), desc="recording", unit="s", leave=False):
                time.sleep(1.0)
        finally:
            agent.close()  # stop publishing first, then let the last frames arrive
            wall = time.monotonic() - t0
            time.sleep(0.5)
            ctl.close()
        with LogReader(log) as r:
            counts = r.message_counts() or {}
        in_log = sum(v for t, v in counts.items() if topics.camera_of(t))
    published = agent.frames_published
    return {
        "cameras": cameras,
        "fps": fps,
        "record_s": round(wall, 1),
        "frames_published": published,
        "frames_received": ctl.frames_received,
        "frames_in_log": in_log,
        "frames_lost_link": published - ctl.frames_received,
        "frames_lost_recorder": ctl.frames_received - in_log,
        "achieved_fps_per_camera": round(published / cameras / wall, 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trips", type=int, default=3000)
    ap.add_argument("--block", type=int, default=100, help="trips per interleaved block")
    ap.add_argument("--gap-ms", type=float, default=5.0, help="pause between trips (both paths)")
    ap.add_argument("--record-s", type=float, default=60.0)
    ap.add_argument("--cameras", type=int, default=3)
    ap.add_argument("--fps", type=float, default=30.0)
    args = ap.parse_args()
    out = {"bench": "link", **round_trip(args.trips, args.block, args.gap_ms / 1000)}
    if args.record_s > 0:
        out.update(record(args.record_s, args.cameras, args.fps))
        out["frames_lost"] = out["frames_lost_link"] + out["frames_lost_recorder"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
