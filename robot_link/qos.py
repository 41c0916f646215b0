"""QoS per kind of traffic (docs/ARCHITECTURE.md, "Robot link"; measured in bench/link.py).

Frames are many and only the newest matters: DROP under congestion, and the
receiver keeps the latest only. Commands are few and every one matters: BLOCK,
the REAL_TIME priority lane, and `express` so they are never batched behind a
frame.
"""

from __future__ import annotations

from typing import Any

import zenoh


def frame_publisher() -> dict[str, Any]:
    return dict(congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.DATA, express=False)


def telemetry_publisher() -> dict[str, Any]:
    """Pose and status: small, latest wins, ahead of frames."""
    return dict(congestion_control=zenoh.CongestionControl.DROP, priority=zenoh.Priority.INTERACTIVE_HIGH, express=True)


def command_publisher() -> dict[str, Any]:
    return dict(congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME, express=True)
