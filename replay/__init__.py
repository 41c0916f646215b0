"""Replay: read logs (one, several, folders), per-step views, info, recover,
rerun replay and bag conversion."""

from ..lazy import lazy_exports

_EXPORTS = {
    "LogSet": ".logset",
    "expand_logs": ".logset",
    "labels_path": ".logset",
    "LogMessage": ".reader",
    "LogReader": ".reader",
    "check_log_file": ".reader",
    "Frame": ".steps",
    "StepView": ".steps",
    "iter_steps": ".steps",
    "read_steps": ".steps",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
