"""Where a replay goes: an `.rrd` file, a spawned native viewer, or the web viewer.

The rerun SDK's own web server cannot choose its bind address, so `--web` runs
the `rerun` binary of the rerun-sdk wheel (`--serve-web --bind 127.0.0.1`) as a
child process and streams each recording to its gRPC proxy, which keeps the data
for browsers that connect later.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import LegnavError, UsageError
from .rerun_native import Recording
from .rerun_replay import ReplayOptions, ReplayStats, plan_replay, stream_plan


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def replay_save(paths: Sequence[str | Path], out: str | Path, options: ReplayOptions) -> ReplayStats:
    """Write an `.rrd` (no viewer). Several logs: one recording each, merged into one file."""
    out = Path(out)
    if out.suffix != ".rrd":
        raise UsageError(f"--save {out}: the recording file must end in .rrd")
    if out.is_dir():
        raise UsageError(f"--save {out}: is a directory")
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    out.parent.mkdir(parents=True, exist_ok=True)
    if len(plan.logs) == 1:
        tmp = out.with_name(out.name + ".partial")
        try:
            stats = stream_plan(plan, lambda rec: rec.save(tmp, blueprint))
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        _move_into_place(tmp, out)
        return stats
    with tempfile.TemporaryDirectory(prefix=".legnav-replay-", dir=out.parent) as tmpdir:
        parts: list[Path] = []

        def save_part(rec: Recording) -> None:
            parts.append(Path(tmpdir) / f"{len(parts):06d}.rrd")
            rec.save(parts[-1], blueprint)

        stats = stream_plan(plan, save_part)
        merge = subprocess.run([rerun_cli(), "rrd", "merge", "-o", str(out), *map(str, parts)], capture_output=True, text=True)
        if merge.returncode != 0:
            raise LegnavError(f"--save {out}: `rerun rrd merge` failed: {merge.stderr.strip()[-500:]}")
    return stats


def _move_into_place(tmp: Path, out: Path) -> None:
    """`tmp.replace(out)` as unlink + rename: on ext4 a rename over an existing
    file first forces out the new file's pending writes (`auto_da_alloc`: ~0.1 s
    for a 180 MiB recording, on top of freeing the old one); a rename to a free
    name does not. A crash between the two leaves the complete recording at `tmp`."""
    out.unlink(missing_ok=True)
    tmp.rename(out)


def replay_spawn(paths: Sequence[str | Path], options: ReplayOptions, *, port: int = 9876) -> ReplayStats:
    """Stream to a native viewer, started unless one already listens on `port`."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("no display for a viewer window (DISPLAY is not set): use --save out.rrd or --web")
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    import rerun as rr  # the SDK starts the viewer (when none listens on the port)

    rr.spawn(port=port, connect=False)
    return stream_plan(plan, lambda rec: rec.connect_grpc(f"rerun+http://127.0.0.1:{port}/proxy", blueprint))


def replay_web(paths: Sequence[str | Path], options: ReplayOptions, viewer: "WebViewer") -> ReplayStats:
    """Stream every log to a started WebViewer."""
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    return stream_plan(plan, lambda rec: viewer.connect(rec, blueprint))


class WebViewer:
    """The rerun web viewer and its gRPC proxy in a child process bound to `bind`.
    Port 0 picks a free port. Use as a context manager."""

    def __init__(self, *, bind: str = "127.0.0.1", web_port: int = 9090, grpc_port: int = 9876) -> None:
        self.bind = bind
        self.web_port = web_port or _free_port(bind)
        self.grpc_port = grpc_port or _free_port(bind)
        self.host = "127.0.0.1" if bind in ("0.0.0.0", "::", "") else bind
        self.grpc_url = f"rerun+http://{self.host}:{self.grpc_port}/proxy"
        self.url = f"http://{self.host}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"
        self._proc: subprocess.Popen[bytes] | None = None
        self._log = tempfile.TemporaryFile()

    def start(self, timeout_s: float = 30.0) -> "WebViewer":
        for flag, port in (("--web-port", self.web_port), ("--grpc-port", self.grpc_port)):
            if _listening(self.host, port):
                raise UsageError(f"{flag} {port}: already in use on {self.host} (0 picks a free port)")
        cmd = [rerun_cli(), "--serve-web", "--bind", self.bind, "--web-viewer-port", str(self.web_port), "--port", str(self.grpc_port)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self._proc.poll() is None:
            if _listening(self.host, self.grpc_port) and _listening(self.host, self.web_port):
                return self
            time.sleep(0.1)
        self._log.seek(0)
        lines = [_ANSI.sub("", line).strip() for line in self._log.read().decode(errors="replace").splitlines()]
        tail = next((line for line in reversed(lines) if line), "no output")[-300:]
        self.close()
        raise LegnavError(f"--web: the rerun web viewer did not start on {self.bind} ports {self.web_port}/{self.grpc_port}: {tail}")

    def connect(self, rec: Recording, blueprint: Any) -> None:
        rec.connect_grpc(self.grpc_url, blueprint)

    def wait(self) -> int:
        assert self._proc is not None
        return self._proc.wait()

    def close(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._log.close()

    def __enter__(self) -> "WebViewer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def rerun_cli() -> str:
    """The `rerun` binary shipped in the rerun-sdk wheel (run directly, not through
    `python -m rerun`, whose wrapper process would outlive a terminate())."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    import rerun_cli as pkg

    exe = Path(pkg.__file__).with_name("rerun.exe" if sys.platform.startswith("win") else "rerun")
    found = str(exe) if exe.exists() else shutil.which("rerun")
    if not found:
        raise LegnavError("the `rerun` binary of rerun-sdk was not found; reinstall rerun-sdk")
    return found


def _free_port(bind: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((bind if bind not in ("", "::", "0.0.0.0") else "127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


__all__ = ["WebViewer", "replay_save", "replay_spawn", "replay_web", "rerun_cli"]
