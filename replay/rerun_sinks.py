"""Where a replay goes: an `.rrd` file, a spawned native viewer, or the web viewer.

Both viewers are the `rerun` binary of the rerun-sdk wheel, found by its path in
the wheel (not on PATH, which lacks it unless the venv is activated) and bound to
127.0.0.1 (the binary's default is 0.0.0.0). The SDK's own web server cannot
choose its bind address, so `--web` runs `rerun --serve-web --bind 127.0.0.1` as a
child process on private ports and streams each recording to its gRPC proxy, which
keeps the data for browsers that connect later. Browsers reach both through
`http_proxy.GuardedProxy` on the public ports (`--web-port`, `--grpc-port` on
`--bind`), which refuses a foreign Host or Origin: the binary answers any. The native viewer (`NativeViewer`) is started
the way `rr.spawn` starts it, in its own session so that it outlives legnav.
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
from typing import IO, Any

from ..errors import LegnavError, UsageError
from ._rerun.native import Recording
from .rerun_replay import ReplayOptions, ReplayStats, plan_replay, stream_plan


VIEWER_PORT = 9876
"""Where the native viewer listens unless told otherwise (rerun's own default)."""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_SOURCE = re.compile(r" at \S+\.rs:\d+")  # where in rerun's Rust sources an error was raised


def _nothing_saved(out: Path, logs: int) -> LegnavError:
    return LegnavError(
        f"--save {out}: no message to replay in the {logs} log(s) (cut short before their first whole chunk, "
        "or --topics / --from / --to keep none); nothing written"
    )


def replay_save(paths: Sequence[str | Path], out: str | Path, options: ReplayOptions) -> ReplayStats:
    """Write an `.rrd` (no viewer). Several logs: one recording each, merged into one file.
    No message from any log is an error, and leaves no file."""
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
            if stats.messages == 0:
                raise _nothing_saved(out, len(plan.logs))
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
        if stats.messages == 0:
            raise _nothing_saved(out, len(plan.logs))
        merge = subprocess.run(
            [rerun_cli(), "rrd", "merge", "-o", str(out), *map(str, parts)], capture_output=True, text=True
        )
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


def replay_spawn(paths: Sequence[str | Path], options: ReplayOptions, viewer: "NativeViewer") -> ReplayStats:
    """Stream every log to a native viewer: the one listening on its port, else a
    new one. Bad logs fail before a viewer starts."""
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    viewer.open()
    try:
        stats = stream_plan(plan, lambda rec: rec.connect_grpc(viewer.url, blueprint))
    except RuntimeError as e:  # the gRPC client gave up: say why the viewer went, when it did
        viewer.check()
        raise LegnavError(f"the rerun viewer at {viewer.url} stopped taking data ({e}): {viewer.instead}") from None
    viewer.check()
    return stats


def replay_web(paths: Sequence[str | Path], options: ReplayOptions, viewer: "WebViewer") -> ReplayStats:
    """Stream every log to a started WebViewer."""
    plan = plan_replay(paths, options)
    blueprint = plan.blueprint()
    return stream_plan(plan, lambda rec: viewer.connect(rec, blueprint))


class WebViewer:
    """The rerun web viewer and its gRPC proxy in a child process on private 127.0.0.1
    ports, fronted on `bind` by a GuardedProxy each. Port 0 picks a free port. Use as a
    context manager."""

    def __init__(self, *, bind: str = "127.0.0.1", web_port: int = 9090, grpc_port: int = 9876) -> None:
        self.bind = bind
        self.web_port = web_port or _free_port(bind)
        self.grpc_port = grpc_port or _free_port(bind)
        self.host = "127.0.0.1" if bind in ("0.0.0.0", "::", "") else bind
        self.public_grpc_url = f"rerun+http://{self.host}:{self.grpc_port}/proxy"
        """Where a browser reads the data (through the guard)."""
        self.url = f"http://{self.host}:{self.web_port}/?url={urllib.parse.quote(self.public_grpc_url, safe='')}"
        self._private = (_free_port("127.0.0.1"), _free_port("127.0.0.1"))  # the binary's web and gRPC ports
        self.grpc_url = f"rerun+http://127.0.0.1:{self._private[1]}/proxy"
        """Where this process streams the recordings (the binary itself)."""
        self._proc: subprocess.Popen[bytes] | None = None
        self._fronts: list[Any] = []
        self._log = tempfile.TemporaryFile()

    def start(self, timeout_s: float = 30.0) -> "WebViewer":
        from .http_proxy import GuardedProxy
        from ..http_guard import HostRule

        for flag, port in (("--web-port", self.web_port), ("--grpc-port", self.grpc_port)):
            if _listening(self.host, port):
                raise UsageError(f"{flag} {port}: already in use on {self.host} (0 picks a free port)")
        web, grpc = self._private
        cmd = [rerun_cli(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web), "--port", str(grpc)]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self._proc.poll() is None:
            if _listening("127.0.0.1", grpc) and _listening("127.0.0.1", web):
                try:  # the page may post to the gRPC proxy: its origin is the web port's
                    for flag, port, target, siblings in (
                        ("--web-port", self.web_port, web, ()),
                        ("--grpc-port", self.grpc_port, grpc, (self.web_port,)),
                    ):
                        rule = HostRule(self.bind, port, origin_ports=siblings)
                        self._fronts.append(GuardedProxy(self.bind, port, target, rule, flag=flag).start())
                except BaseException:
                    self.close()
                    raise
                return self
            time.sleep(0.1)
        tail = _last_line(self._log)
        self.close()
        raise LegnavError(f"--web: the rerun web viewer did not start on 127.0.0.1 ports {web}/{grpc}: {tail}")

    def connect(self, rec: Recording, blueprint: Any) -> None:
        rec.connect_grpc(self.grpc_url, blueprint)

    def wait(self) -> int:
        assert self._proc is not None
        return self._proc.wait()

    def close(self) -> None:
        for front in self._fronts:
            front.close()
        self._fronts.clear()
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


class NativeViewer:
    """The native rerun viewer on 127.0.0.1:`port`: the one already listening
    there, else the wheel's `rerun` binary started in its own session (as
    `rr.spawn` does, so it stays open after legnav exits). Port 0 starts one on a
    free port. `instead` says what to use when no window can open.

    The viewer listens before it opens its window, so a missing display or GPU
    driver shows only as its exit a moment later: `open` waits for the renderer
    (the `READY` line of the viewer's log, which goes to a file) before anything
    is sent, so that such a viewer is reported in one line."""

    READY = "wgpu adapter backend"
    """What the viewer logs once its window has a renderer."""

    def __init__(self, port: int | None = None, *, instead: str = "use --save OUT.rrd or --web instead") -> None:
        self.port = VIEWER_PORT if port is None else port
        self.instead = instead
        self.pid: int | None = None
        """The viewer started here; None when one was already open."""
        self._proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None

    @property
    def url(self) -> str:
        return f"rerun+http://127.0.0.1:{self.port}/proxy"

    def describe(self) -> str:
        where = f"127.0.0.1:{self.port}"
        return f"started on {where}, pid {self.pid}" if self.pid is not None else f"already open on {where}"

    def open(self, timeout_s: float = 30.0, ready_s: float = 10.0) -> "NativeViewer":
        """Use the viewer on the port, or start one and wait until it listens and
        has drawn its window (at most `ready_s` after it listens, should its log
        not say so)."""
        if self.port and _listening("127.0.0.1", self.port):
            return self
        if not has_display():
            raise UsageError(
                f"no display for the rerun viewer (DISPLAY and WAYLAND_DISPLAY are not set): {self.instead}"
            )
        self.port = self.port or _free_port("127.0.0.1")
        self._log = tempfile.TemporaryFile()
        cmd = [
            rerun_cli(),
            "--port",
            str(self.port),
            "--bind",
            "127.0.0.1",
            "--memory-limit",
            "75%",
            "--expect-data-soon",
        ]
        env = {**os.environ, "RERUN_APP_ONLY": "true"}  # as rr.spawn sets it: no analytics prompt in a viewer
        if env.get("RUST_LOG"):  # (unset, the viewer logs at info level)
            env["RUST_LOG"] += ",re_renderer::context=info"  # READY is logged at info level
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True, env=env
        )
        self.pid = self._proc.pid
        deadline = time.monotonic() + timeout_s
        listening_since = None
        while time.monotonic() < deadline:
            self.check()
            if listening_since is None and _listening("127.0.0.1", self.port):
                listening_since = time.monotonic()
                deadline = min(deadline, listening_since + ready_s)
            if listening_since is not None and self.READY in _read(self._log):
                return self
            time.sleep(0.05)
        if listening_since is not None:
            return self  # listening, alive, and silent about its renderer: take it as up
        self._proc.kill()
        self._proc.wait()
        raise LegnavError(
            f"the rerun viewer did not listen on 127.0.0.1:{self.port} within {timeout_s:g} s: {self.instead}"
        )

    def check(self) -> None:
        """Raise, with the viewer's own reason, if the viewer started here has exited."""
        if self._proc is None or self._log is None or self._proc.poll() is None:
            return
        what = "was closed" if self.READY in _read(self._log) else f"could not start on {_display_name()}"
        raise LegnavError(
            f"the rerun viewer {what} (exit {self._proc.returncode}: {_last_line(self._log)}): {self.instead}"
        )


def has_display() -> bool:
    """Whether a window can open here: on Linux an X or Wayland display must be named."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _display_name() -> str:
    names = [f"{k}={os.environ[k]}" for k in ("DISPLAY", "WAYLAND_DISPLAY") if os.environ.get(k)]
    return " ".join(names) or "this desktop"


def _read(log: IO[bytes]) -> str:
    """A child's output so far; `pread` leaves the file offset, which the child shares, alone."""
    fd = log.fileno()
    return os.pread(fd, os.fstat(fd).st_size, 0).decode(errors="replace")


def _last_line(log: IO[bytes]) -> str:
    """The line of a child's output that says why it stopped: its last `Error:` line, else its last line."""
    lines = [_SOURCE.sub("", _ANSI.sub("", line)).strip() for line in _read(log).splitlines()]
    errors = [line.removeprefix("Error: ") for line in lines if line.startswith("Error: ")]
    return (errors or [line for line in lines if line] or ["no output"])[-1][-300:]


def rerun_cli() -> str:
    """The `rerun` binary shipped in the rerun-sdk wheel (run directly, not through
    `python -m rerun`, whose wrapper process would outlive a terminate())."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    import rerun_cli as pkg

    here = Path(pkg.__file__).parent
    bundle = (
        here / "Rerun.app" / "Contents" / "MacOS" / "Rerun"
    )  # macOS wheels: the app, as the wheel's launcher prefers
    exe = (
        bundle
        if sys.platform == "darwin" and bundle.exists()
        else here / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    )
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


__all__ = ["NativeViewer", "WebViewer", "has_display", "replay_save", "replay_spawn", "replay_web", "rerun_cli"]
