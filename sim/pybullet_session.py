"""PyBullet import and connections, with its C-level chatter silenced.

pybullet prints "pybullet build time ..." on import (stderr) and the EGL plugin prints
its driver on load, straight to file descriptor 1. `legnav` commands keep
stdout for their own output (JSON lines, paths), so both go to /dev/null.
"""

from __future__ import annotations

import contextlib
import functools
import importlib.util
import os
import sys
from collections.abc import Iterator
from typing import Any

from ..errors import UsageError


@contextlib.contextmanager
def quiet_stdout(fds: tuple[int, ...] = (1,)) -> Iterator[None]:
    """Point file descriptors (default: 1) at /dev/null for the duration: C code writes there directly."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = [os.dup(fd) for fd in fds]
    except (OSError, ValueError):  # no real descriptors (e.g. captured by a test runner)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(devnull, fd)
        yield
    finally:
        for fd, old in zip(fds, saved):
            os.dup2(old, fd)
            os.close(old)
        os.close(devnull)


@functools.cache
def pybullet() -> Any:
    """The pybullet module, imported once and quietly."""
    with quiet_stdout((1, 2)):  # "pybullet build time: ..." goes to stderr
        import pybullet as p
        import pybullet_data
    p.pybullet_data_path = pybullet_data.getDataPath()
    return p


def connect() -> int:
    """A new headless (DIRECT) client with pybullet_data on its search path."""
    p = pybullet()
    with quiet_stdout():
        client = p.connect(p.DIRECT)
    p.setAdditionalSearchPath(p.pybullet_data_path, physicsClientId=client)
    return client


def load_egl(client: int) -> None:
    """Switch `client` to the hardware (EGL) renderer, or raise UsageError why not."""
    p = pybullet()
    spec = importlib.util.find_spec("eglRenderer")
    if spec is None or not spec.origin:
        raise UsageError("--renderer egl: this pybullet build has no eglRenderer plugin; use --renderer tiny")
    with quiet_stdout():
        plugin = p.loadPlugin(spec.origin, "_eglRendererPlugin", physicsClientId=client)
    if plugin < 0:
        raise UsageError("--renderer egl: the EGL plugin did not load (no EGL driver?); use --renderer tiny")
