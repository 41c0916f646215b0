"""Sub-commands of the robot link: `legnav robot serve` and `legnav drive`."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .adapter import RobotAdapter

log = logging.getLogger(__name__)

SERVE_EXAMPLE = "legnav robot serve --sim navworld --robot-id laikago --listen tcp/127.0.0.1:7447"
DRIVE_EXAMPLE = (
    "legnav drive --connect tcp/127.0.0.1:7447 --robot-id laikago "
    "--goal goal.jpg --fdn fdn.pt --policy upn.pt --record run.mcap"
)


def register(sub: Any) -> None:
    from ..flags import command_group
    from ..flags import CONNECT, LISTEN, SECONDS, SEED, Float, Int, output_file
    from ..sim.realism import PROFILES, REALISM_HELP, realism_flag

    period = Float(0, 60, lo_open=True)  # seconds an action or a lease lasts

    _, group = command_group(sub, "robot", "the robot side of the zenoh link")
    p = group.add_parser(
        "serve",
        help="serve a robot (the simulator or a camera + velocity seam) on the zenoh link",
        description="Publish camera frames, pose and status; hold a liveliness token; execute fresh "
        "commands from live, allowed controllers; stop within 1 s when they stop. Listens on "
        f"127.0.0.1 unless told otherwise. Example: {SERVE_EXAMPLE}",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--sim", metavar="WORLD", help="simulated robot in this world (navworld, officeworld)")
    src.add_argument(
        "--camera",
        metavar="DEVICE|VIDEO",
        help="real robot: frames from an OpenCV device index/path or a video file; "
        "velocity commands are logged (the seam for a walking controller)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="world seed (--sim)")
    p.add_argument("--image-size", type=Int(64, 128), default=128, choices=(64, 128), help="frame size in pixels")
    p.add_argument("--start", metavar="IX,IY,IH", help="start state on the lattice (--sim; default the first free one)")
    p.add_argument(
        "--realism", type=realism_flag, default=PROFILES["exact"], metavar="SPEC", help=f"--sim: {REALISM_HELP}"
    )
    p.add_argument("--robot-id", default="laikago", help="robot id: the key prefix legnav/<robot>/ (default laikago)")
    p.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        type=LISTEN,
        help="zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447 unless the config sets one)",
    )
    p.add_argument(
        "--zenoh-config", type=Path, metavar="CFG.json5", help="zenoh config: TLS, usrpwd, ACLs (see SECURITY.md)"
    )
    p.add_argument(
        "--frame-rate",
        type=Float(0, 1000, lo_open=True),
        default=10.0,
        metavar="HZ",
        help="frames per second per camera",
    )
    p.add_argument("--action-period-s", type=period, default=1.0, help="how long one action lasts (paper: 1 s)")
    p.add_argument(
        "--allow-controller",
        action="append",
        default=[],
        metavar="ID",
        help="controller ids allowed to command (repeatable; default any live controller)",
    )
    p.add_argument("--max-command-age-s", type=period, default=0.5, help="reject commands older than this")
    p.add_argument(
        "--command-timeout-s",
        type=Float(0, 1, lo_open=True),
        default=1.0,
        help="stop when commands stop for this long (<= 1)",
    )
    p.add_argument(
        "--lease-s", type=period, default=1.0, help="zenoh transport lease: a dead peer is noticed after this"
    )
    p.add_argument("--duration-s", type=SECONDS, help="serve this long, then stop (default: until Ctrl-C)")
    p.set_defaults(func=_serve)

    p = sub.add_parser(
        "drive",
        help="drive a robot over the link: keyboard teleop, autonomy toward a goal image, live view, recording",
        description="Keys: w/s/a/d move, space stay, p toggles autonomy (teleop always overrides), "
        "y goal reached, q quit. Everything that crosses the link is recorded (--record) as a log of kind "
        f"robot. Example: {DRIVE_EXAMPLE}",
    )
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        type=CONNECT,
        help="the robot's endpoint (repeatable; default tcp/127.0.0.1:7447 unless the config sets one)",
    )
    p.add_argument("--robot-id", default="laikago", help="robot to drive (default laikago)")
    p.add_argument("--controller-id", default="drive", help="this controller's id (robots may allow only some)")
    p.add_argument("--zenoh-config", type=Path, metavar="CFG.json5", help="zenoh config: TLS, usrpwd credentials")
    p.add_argument("--goal", type=Path, metavar="GOAL.jpg", help="goal image (a human-perspective photo)")
    p.add_argument("--fdn", type=Path, metavar="FDN.pt", help="feature disentanglement network checkpoint")
    p.add_argument(
        "--policy",
        type=Path,
        metavar="MAP.npz|UPN.pt",
        help="a place map (`legnav map build`) for the map policy, or an imitation (UPN) checkpoint for the MPC policy",
    )
    p.add_argument("--autonomy", action="store_true", help="start with autonomy on")
    p.add_argument("--record", type=output_file, metavar="RUN.mcap", help="record the run (kind robot)")
    p.add_argument("--force", action="store_true", help="overwrite the --record file")
    p.add_argument("--view", choices=("none", "spawn"), default="none", help="spawn a live rerun viewer")
    p.add_argument("--view-save", type=output_file, metavar="VIEW.rrd", help="save the live view to a rerun file")
    p.add_argument(
        "--keys", metavar="SCRIPT", help="scripted keys instead of the keyboard, one per action period (e.g. 'wwad q')"
    )
    p.add_argument("--duration-s", type=SECONDS, help="stop after this long")
    p.add_argument(
        "--connect-timeout-s", type=Float(0, 3600, lo_open=True), default=5.0, help="wait this long for the robot"
    )
    p.add_argument(
        "--lease-s",
        type=period,
        default=0.5,
        help="zenoh transport lease: the robot notices this controller died after this",
    )
    p.set_defaults(func=_drive)


def _parse_start(text: str | None) -> tuple[int, int, int] | None:
    from ..errors import UsageError

    if text is None:
        return None
    try:
        ix, iy, ih = (int(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--start {text!r}: expected three integers IX,IY,IH") from None
    return ix, iy, ih


def _print_velocity(linear_m_s: float, angular_rad_s: float) -> None:
    log.info("velocity command: linear %.3f m/s, angular %.3f rad/s", linear_m_s, angular_rad_s)


def _serve(args: argparse.Namespace) -> int:
    from .agent import Agent, AgentConfig
    from .safety import SafetyConfig
    from .session import DEFAULT_LISTEN, SessionConfig

    config = AgentConfig(
        robot_id=args.robot_id,
        session=SessionConfig(
            listen=tuple(args.listen or ()),
            default_listen=(DEFAULT_LISTEN,),
            zenoh_config=args.zenoh_config,
            lease_s=args.lease_s,
        ),
        safety=SafetyConfig(
            max_age_s=args.max_command_age_s,
            command_timeout_s=args.command_timeout_s,
            allowed_controllers=frozenset(args.allow_controller),
        ),
        frame_rate_hz=args.frame_rate,
    )
    adapter: RobotAdapter
    if not args.sim and not args.realism.is_exact:
        from ..errors import UsageError

        raise UsageError(f"--realism {args.realism.spec()}: only a simulated robot (--sim) has a realism")
    if args.sim:
        from .sim_adapter import make_sim_adapter

        adapter = make_sim_adapter(
            args.sim,
            seed=args.seed,
            image_size=args.image_size,
            start=_parse_start(args.start),
            action_period_s=args.action_period_s,
            realism=args.realism,
        )
    else:
        from .camera_adapter import CameraAdapter

        source: str | int = int(args.camera) if args.camera.isdigit() else args.camera
        adapter = CameraAdapter(
            source, _print_velocity, image_size=args.image_size, action_period_s=args.action_period_s
        )
    stop = threading.Event()
    _on_signals(stop)
    with Agent(adapter, config) as agent:
        print(f"serving robot {args.robot_id}; Ctrl-C to stop", file=sys.stderr)
        deadline = None if args.duration_s is None else time.monotonic() + args.duration_s
        while not stop.wait(0.5):
            if deadline is not None and time.monotonic() >= deadline:
                break
            if sys.stderr.isatty():
                print(f"\r{agent.status.line()}", end="", file=sys.stderr, flush=True)
        if sys.stderr.isatty():
            print(file=sys.stderr)
    st = agent.status
    print(
        f"served {args.robot_id}: executed {st.executed}, rejected stale {st.rejected_stale} / sequence "
        f"{st.rejected_sequence} / controller {st.rejected_controller}, malformed {st.malformed}, "
        f"frames {agent.frames_published}"
    )
    return 0


def _on_signals(stop: threading.Event) -> None:
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())


def _drive(args: argparse.Namespace) -> int:
    from ..errors import UsageError
    from . import teleop
    from .controller import Controller, DriveConfig
    from .session import DEFAULT_CONNECT, SessionConfig

    policy = goal_rgb = goal_jpeg = None
    if (args.fdn or args.policy) and not (args.policy and args.goal):
        raise UsageError("autonomy needs --goal and --policy (and --fdn for a policy that plans in FDN features)")
    if args.goal is not None:
        from .autonomy import read_goal

        goal_rgb = read_goal(args.goal)
        goal_jpeg = args.goal.read_bytes()
    if args.policy is not None:
        from ..learning.policy import load_policy

        for flag, path in (("--policy", args.policy), ("--fdn", args.fdn)):
            if path is not None and not Path(path).is_file():
                raise UsageError(f"{flag} {path}: no such checkpoint file")
        policy = load_policy(args.policy, fdn=args.fdn)
    if args.autonomy and policy is None:
        raise UsageError("--autonomy needs --goal and --policy")
    connect = tuple(args.connect or ())
    if not connect and args.zenoh_config is None:
        connect = (DEFAULT_CONNECT,)
    config = DriveConfig(
        robot_id=args.robot_id,
        controller_id=args.controller_id,
        session=SessionConfig(connect=connect, zenoh_config=args.zenoh_config, lease_s=args.lease_s),
        record=args.record,
        overwrite=args.force,
        connect_timeout_s=args.connect_timeout_s,
        view_spawn=args.view == "spawn",
        view_save=args.view_save,
    )
    stop = threading.Event()
    ctl = Controller(config, policy=policy, goal_rgb=goal_rgb, goal_jpeg=goal_jpeg)
    ctl.start()
    try:
        _on_signals(stop)
        if args.autonomy:
            ctl.set_autonomy(True)
        deadline = None if args.duration_s is None else time.monotonic() + args.duration_s
        if args.keys is not None:
            _scripted(ctl, args.keys, stop, deadline)
        else:
            _keyboard(ctl, stop, deadline, teleop)
    finally:
        ctl.close()
    if ctl.arrival is not None:
        print(f"the policy believes the robot is at the goal (belief {ctl.arrival:.2f}): stopped there")
    st = ctl.status
    print(
        f"sent {len(ctl.sent)} commands ({sum(1 for *_, s in ctl.sent if s.name == 'POLICY')} by the policy); "
        f"robot executed {st.executed if st else '?'}; frames received {ctl.frames_received}"
        + (f"; recorded {args.record}" if args.record else "")
    )
    return 0


def _status_line(ctl: Any) -> str:
    mode = "AUTO" if ctl.autonomy else "TELEOP"
    robot = "robot LOST" if ctl.robot_lost.is_set() else (ctl.status.line() if ctl.status else "waiting for status")
    return f"[{mode}] {robot}"


def _scripted(ctl: Any, script: str, stop: threading.Event, deadline: float | None) -> None:
    for key in script:
        if stop.is_set() or ctl.ended.is_set() or (deadline is not None and time.monotonic() >= deadline):
            return
        if not ctl.press(key):
            return
        stop.wait(ctl.period_s)
    while deadline is not None and not stop.is_set() and not ctl.ended.is_set() and time.monotonic() < deadline:
        stop.wait(0.1)


def _keyboard(ctl: Any, stop: threading.Event, deadline: float | None, teleop: Any) -> None:
    print(teleop.HELP, file=sys.stderr)
    with teleop.KeyReader() as keys:
        while not stop.is_set() and not ctl.ended.is_set() and (deadline is None or time.monotonic() < deadline):
            key = keys.read(0.2)
            if key is not None and not ctl.press(key):
                break
            print(f"\r\x1b[2K{_status_line(ctl)}", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
