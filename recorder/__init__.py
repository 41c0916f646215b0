"""Recorder: the crash-safe LogWriter and the sources that feed it."""

from ..lazy import lazy_exports

_EXPORTS = {"LogWriter": ".writer", "exit_on_signals": ".signals"}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
