"""Progress bars that suit where they are written: every legnav bar is made by `progress_bar()`.

On a terminal a tqdm bar redraws itself in place. Off one (nohup, CI, a pipe: its
stream is a file) every redraw is one more line, and a long demo wrote tens of
thousands of them. There `progress_bar()` gives a `LineBar` instead, which writes whole
lines as pip and cargo do: one when its stage ends (a `leave=False` bar, transient on a
terminal, leaves none), and one every `LINE_INTERVAL_S` (10 s) while a long stage runs,
nothing else.
"""

from __future__ import annotations

import sys
from typing import IO, Any

from tqdm import tqdm

LINE_INTERVAL_S = 10.0
"""Off a terminal: the least time between two lines of one bar (its closing line aside)."""

_LINE_FORMAT = "{desc}: {percentage:3.0f}% {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
_LINE_FORMAT_NO_TOTAL = "{desc}: {n_fmt} [{elapsed}, {rate_fmt}{postfix}]"


def is_terminal(stream: IO[str] | None) -> bool:
    try:
        return bool(stream is not None and stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class LineBar(tqdm):  # type: ignore[type-arg]
    """A tqdm bar that writes whole lines: at most one per `LINE_INTERVAL_S` while it runs
    (none for a stage shorter than that), and one when it closes (unless the last one
    already showed where it ended). A bar made with `leave=False`, which vanishes from a
    terminal when done, writes no closing line either: an inner step of a stage shows
    only while it runs long. Nothing is erased or redrawn, so a log file reads as one
    line per stage."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._line_t = -float("inf")
        self._line_n = -1
        interval = LINE_INTERVAL_S
        kwargs["mininterval"] = max(float(kwargs.get("mininterval") or 0.0), interval)
        kwargs["maxinterval"] = max(float(kwargs.get("maxinterval") or 0.0), interval)
        kwargs["delay"] = max(float(kwargs.get("delay") or 0.0), interval)  # no line at the start
        kwargs["dynamic_ncols"] = False
        self._own_format = "bar_format" not in kwargs
        super().__init__(*args, **kwargs)

    def __str__(self) -> str:
        d = self.format_dict
        if self._own_format:
            d["bar_format"] = _LINE_FORMAT if d.get("total") else _LINE_FORMAT_NO_TOTAL
        return self.format_meter(**d).strip()

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        if msg == "":  # tqdm clearing a bar: nothing to erase in a file
            return False
        self._line_t, self._line_n = self._time(), self.n
        self.fp.write((self.__str__() if msg is None else msg.strip()) + "\n")
        self.fp.flush()
        return True

    def clear(self, nolock: bool = False) -> None:
        """Nothing to clear in a file (tqdm.write calls it around each message)."""

    def refresh(self, nolock: bool = False, lock_args: Any = None) -> None:
        now = self._time()  # (tqdm.write and set_postfix refresh too, at any time)
        if now - self._line_t >= LINE_INTERVAL_S and now >= self.start_t + self.delay:
            super().refresh(nolock=nolock, lock_args=lock_args)

    def close(self) -> None:
        if (
            not getattr(self, "disable", True)
            and hasattr(self, "last_print_t")
            and self.n != self._line_n
            and getattr(self, "leave", True) is not False
        ):
            with self._lock:
                self._ema_dt = lambda: None  # the closing line gives the overall rate
                self.display()
        self.leave = False  # tqdm then only clears, which writes nothing here
        super().close()


def progress_bar(iterable: Any = None, **kwargs: Any) -> tqdm:  # type: ignore[type-arg]
    """`tqdm(iterable, **kwargs)` on a terminal; a LineBar when its stream (`file`, default
    stderr) is not one. `disable=None` keeps tqdm's meaning: nothing off a terminal."""
    stream = kwargs.get("file") or sys.stderr
    if kwargs.get("disable") or is_terminal(stream):
        return tqdm(iterable, **kwargs)
    if kwargs.get("disable", False) is None:
        kwargs["disable"] = True
        return tqdm(iterable, **kwargs)
    return LineBar(iterable, **kwargs)


__all__ = ["LINE_INTERVAL_S", "LineBar", "is_terminal", "progress_bar"]
