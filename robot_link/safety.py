"""When the robot may move: command freshness, allowed controllers, a watchdog.

Pure logic with explicit clocks, so every rule is testable without a network.
The agent feeds it commands and liveliness changes and asks it, every tick,
whether the robot must stop.

Rules (PROTOCOL.md "Safety"):
* a command is executed only if its controller is allowed (else CONTROLLER) and the
  session that sent it is alive, holding the liveliness token of that controller and
  session (else NO_TOKEN: a protocol-1 controller, whose token names no session, lands here),
  its sequence is above the last one accepted from the same controller session,
  and its age (receive time - header.stamp) is within `max_age_s` (and it is not
  from further than that in the future);
* a moving robot stops (STAY) when its action period ends, when no command has
  come for `command_timeout_s`, when the commanding session's liveliness goes
  (whatever other sessions of the same controller id hold), or when a malformed
  payload arrives on the command key.
"""

from __future__ import annotations

import dataclasses
import enum

from ..schemas import Action
from .codec import Command, StopReason


class Verdict(enum.Enum):
    ACCEPT = "accept"
    STALE = "stale"
    SEQUENCE = "sequence"
    CONTROLLER = "controller"
    """The controller id is not in the allow list."""
    NO_TOKEN = "no_token"
    """The session that sent it holds no liveliness token the robot sees."""


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    max_age_s: float = 0.5
    """Oldest command (by header.stamp) the robot still executes."""
    command_timeout_s: float = 1.0
    """A moving robot stops when no command has come for this long (<= 1 s)."""
    allowed_controllers: frozenset[str] = frozenset()
    """Controller ids allowed to command; empty: any live controller."""
    require_liveliness: bool = True
    """Reject commands from controllers whose liveliness token the robot cannot see."""

    def __post_init__(self) -> None:
        from ..errors import UsageError

        if self.max_age_s <= 0:
            raise UsageError(f"--max-command-age-s must be positive, got {self.max_age_s}")
        if not 0 < self.command_timeout_s <= 1.0:
            raise UsageError(f"--command-timeout-s must be in (0, 1] (stop within 1 s), got {self.command_timeout_s}")


class CommandGate:
    """Freshness and permission of each command."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self._max_age_ns = int(config.max_age_s * 1e9)
        self._last_seq: dict[tuple[str, str], int] = {}
        self.live: set[tuple[str, str]] = set()
        """(controller, session) pairs whose liveliness token the robot sees."""

    def check(self, cmd: Command, now_ns: int) -> Verdict:
        allowed = self.config.allowed_controllers
        if allowed and cmd.controller not in allowed:
            return Verdict.CONTROLLER
        if self.config.require_liveliness and (cmd.controller, cmd.session) not in self.live:
            return Verdict.NO_TOKEN
        if abs(now_ns - cmd.stamp_ns) > self._max_age_ns:
            return Verdict.STALE
        key = (cmd.controller, cmd.session)
        if cmd.sequence <= self._last_seq.get(key, -1):
            return Verdict.SEQUENCE
        self._last_seq[key] = cmd.sequence
        return Verdict.ACCEPT


class Watchdog:
    """Tracks the running action and says when it must end."""

    def __init__(self, *, action_period_s: float, command_timeout_s: float) -> None:
        self.action_period_s = action_period_s
        self.command_timeout_s = command_timeout_s
        self.moving = False
        self.controller = ""
        self.session = ""
        self._last_cmd = 0.0

    def commanded(self, action: Action, controller: str, now_s: float, session: str = "") -> None:
        self.controller, self.session = controller, session
        self._last_cmd = now_s
        self.moving = action != Action.STAY

    def due(self, now_s: float) -> StopReason | None:
        """The reason the robot must stop now, or None."""
        if not self.moving:
            return None
        if now_s >= self._last_cmd + self.action_period_s:
            return StopReason.DONE
        if now_s >= self._last_cmd + self.command_timeout_s:
            return StopReason.TIMEOUT
        return None

    def next_deadline(self) -> float | None:
        """When `due` will next say stop (monotonic s), or None while still."""
        if not self.moving:
            return None
        return self._last_cmd + min(self.action_period_s, self.command_timeout_s)

    def controller_lost(self, controller: str, session: str = "") -> bool:
        """True when the robot must stop because the session that commanded it went away."""
        return self.moving and (controller, session) == (self.controller, self.session)

    def stopped(self) -> None:
        self.moving = False
