"""The product's local web servers run as a user runs them, in a subprocess on a free 127.0.0.1
port (`legnav replay --web`, `legnav label gui`), and requests sent with exactly the headers a
test names."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
import urllib.parse
import urllib.request
from pathlib import Path


def stop_process(proc: subprocess.Popen, sig: int, timeout_s: float) -> int:  # type: ignore[type-arg]
    """Send `sig` and wait up to `timeout_s`; then kill it. Its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return int(proc.returncode)


class Served:
    """A running `legnav replay --web` process and the URL it printed."""

    def __init__(self, log: Path) -> None:
        cmd = [
            sys.executable,
            "-m",
            "legnav",
            "replay",
            str(log),
            "--web",
            "--web-port",
            "0",
            "--grpc-port",
            "0",
            "--no-progress",
        ]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.url = ""
        self.lines: list[str] = []
        deadline = time.monotonic() + 90
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.strip())
            if line.startswith("web viewer: "):
                self.url = line.split(": ", 1)[1].strip()
            if line.startswith("serving"):
                return
        self.stop()
        raise AssertionError(
            f"replay --web did not come up: {self.lines} {self.proc.stderr.read() if self.proc.stderr else ''}"
        )

    def stop(self) -> int:
        """Ctrl-C, as a user stops it."""
        return stop_process(self.proc, signal.SIGINT, 20)


class Server:
    """`legnav label gui` in a subprocess on a free 127.0.0.1 port."""

    def __init__(self, log: Path) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "legnav", "label", "gui", str(log), "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            text=True,
        )
        deadline = time.monotonic() + 30
        line = ""
        while time.monotonic() < deadline and self.proc.poll() is None:
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.5)
            if ready:
                line = self.proc.stdout.readline()  # type: ignore[union-attr]
                if "http://" in line:
                    break
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        if not m:
            self.proc.kill()
            raise AssertionError(f"server did not start: {line!r} {self.proc.stderr.read()}")  # type: ignore[union-attr]
        self.url = f"http://127.0.0.1:{m.group(1)}"
        for _ in range(100):  # the URL is printed just before uvicorn accepts
            try:
                self.get("/api/state")
                break
            except OSError:
                time.sleep(0.05)

    def get(self, path: str) -> dict:
        with urllib.request.urlopen(self.url + path, timeout=5) as r:
            return json.loads(r.read())

    def post(self, path: str, body: dict) -> dict:
        req = urllib.request.Request(
            self.url + path, data=json.dumps(body).encode(), headers={"Content-Type": "application/json"}
        )
        with urllib.request.urlopen(req, timeout=5) as r:
            return json.loads(r.read())

    def kill(self) -> None:
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> None:
        stop_process(self.proc, signal.SIGTERM, 10)
        for f in (self.proc.stdout, self.proc.stderr):
            if f:
                f.close()


def raw_request(
    url: str, method: str, path: str, headers: dict[str, str], body: dict | bytes | None = None, *, read: bool = True
) -> tuple[int, bytes]:
    """One request with exactly these headers (urllib would set Host itself); a dict body is
    sent as JSON. `read=False`: only the status (a stream's body never ends)."""
    import http.client

    netloc = urllib.parse.urlsplit(url).netloc
    conn = http.client.HTTPConnection(netloc, timeout=5)
    try:
        data = json.dumps(body).encode() if isinstance(body, dict) else body
        extra = {} if data is None else {"Content-Length": str(len(data))}
        if isinstance(body, dict):
            extra["Content-Type"] = "application/json"
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for k, v in {**headers, **extra}.items():
            conn.putheader(k, v)
        conn.endheaders(data)
        r = conn.getresponse()
        return r.status, r.read() if read else b""
    finally:
        conn.close()
