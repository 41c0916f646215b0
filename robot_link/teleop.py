"""Terminal keyboard teleop: keys to actions, and raw-mode key reading.

w/s/a/d = FORWARD/BACKWARD/LEFT/RIGHT, space = STAY, `p` toggles autonomy,
`q` (or Ctrl-C, Esc) quits. Each key press is one command: one action period.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import tty
from typing import IO

from ..schemas import Action

KEYMAP: dict[str, Action] = {
    "w": Action.FORWARD,
    "s": Action.BACKWARD,
    "a": Action.LEFT,
    "d": Action.RIGHT,
    " ": Action.STAY,
}
TOGGLE_AUTONOMY = "p"
SUCCESS = "y"
QUIT = ("q", "\x03", "\x1b")

HELP = "keys: w/s/a/d move, space stay, p autonomy on/off, y goal reached (quit), q quit"


class KeyReader:
    """Reads single key presses from a TTY in cbreak mode (restored on exit)."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.stream = stream or sys.stdin
        self.fd = self.stream.fileno()
        self._saved: list | None = None

    def __enter__(self) -> "KeyReader":
        if not os.isatty(self.fd):
            from ..errors import UsageError

            raise UsageError(
                "legnav drive: keyboard teleop needs a terminal (stdin is not a TTY); "
                "use --keys SCRIPT, or --keys '' --duration-s N to watch (and run autonomy)"
            )
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        return self

    def read(self, timeout_s: float) -> str | None:
        """One key, or None after `timeout_s`."""
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return None
        data = os.read(self.fd, 1)
        return data.decode(errors="replace").lower() if data else None

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
