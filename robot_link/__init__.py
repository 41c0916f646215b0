"""The robot link over zenoh (PROTOCOL.md, SECURITY.md).

Robot side: `Agent` around a `RobotAdapter` (`SimAdapter`, `CameraAdapter`) with the
safety gate and watchdog of `safety`. Controller side: `Controller` (teleop keys,
autonomy with a Policy, a live rerun view) recording everything through `LinkTap`.
Commands: `legnav robot serve`, `legnav drive`.
"""
