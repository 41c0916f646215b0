"""Recorder: the crash-safe LogWriter and the sources that feed it."""

from .signals import exit_on_signals
from .writer import LogWriter

__all__ = ["LogWriter", "exit_on_signals"]
