"""Replay: read logs (one, several, folders), per-step views, info, recover,
rerun replay and bag conversion."""

from .logset import LogSet, expand_logs, labels_path
from .reader import LogMessage, LogReader, check_log_file
from .steps import Frame, StepView, iter_steps, read_steps

__all__ = [
    "Frame",
    "LogMessage",
    "LogReader",
    "LogSet",
    "StepView",
    "check_log_file",
    "expand_logs",
    "iter_steps",
    "labels_path",
    "read_steps",
]
