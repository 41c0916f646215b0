"""The log core: every source writes, and every consumer reads, these MCAP logs.

`LogWriter` (crash-safe writing), `LogReader` (checked reading), log sets (files and folders),
per-step views (a step's frames, pose and actions), the label sidecar (`<log>.labels.mcap`),
`recover` and `info`. recorder/, replay/, sim/, learning/ and robot_link/ all use it."""

from ..lazy import lazy_exports

_EXPORTS = {
    "LogWriter": ".writer",
    "exit_on_signals": ".signals",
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
