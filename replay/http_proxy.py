"""A front for a server that cannot check who it is talking to: the rerun web viewer.

The `rerun --serve-web` binary answers any `Host` (its page and, worse, its gRPC
proxy, which hands the whole recording to whoever asks), so a page that rebinds its
name to 127.0.0.1 could read the replay. `GuardedProxy` listens on the public port
instead, reads the head of each connection's first request, and forwards the
connection to the binary on a private 127.0.0.1 port only when http_guard's rule
accepts it; otherwise it answers 421 or 403 itself. Browsers keep one connection to
one origin, so the first request's Host and Origin speak for the connection. The
SDK (legnav's own process) streams to the private port directly.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import threading

from ..errors import UsageError
from ..http_guard import HostRule

log = logging.getLogger("legnav")

HEAD_LIMIT = 64 * 1024
"""Longest request head read (request line and headers)."""
HEAD_TIMEOUT_S = 10.0
REASONS = {403: "Forbidden", 421: "Misdirected Request", 400: "Bad Request"}


def _head(raw: bytes) -> tuple[str, dict[str, list[str]]] | None:
    """(method, headers by lowercased name) of an HTTP/1.x request head, or None."""
    lines = raw.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1."):
        return None
    headers: dict[str, list[str]] = {}
    for line in lines[1:]:
        if not line:
            continue
        name, sep, value = line.partition(":")
        if not sep or not name or name != name.strip():
            return None
        headers.setdefault(name.lower(), []).append(value.strip())
    return parts[0], headers


def _one(values: list[str]) -> str | None:
    return values[0] if len(values) == 1 else None


class GuardedProxy:
    """Forward `bind`:`port` to 127.0.0.1:`target` for requests `rule` accepts.
    `start()` binds (UsageError naming `flag` if the port is taken), `close()` stops."""

    def __init__(self, bind: str, port: int, target: int, rule: HostRule, *, flag: str = "--port") -> None:
        self.bind, self.port, self.target, self.rule, self.flag = bind, port, target, rule, flag
        self.refused = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.base_events.Server | None = None

    def start(self) -> "GuardedProxy":
        family = socket.AF_INET6 if ":" in self.bind else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.bind, self.port))
        except OSError as e:
            sock.close()
            raise UsageError(f"{self.flag} {self.port}: cannot listen on {self.bind}: {e.strerror}") from None
        sock.listen(64)
        self._loop = asyncio.new_event_loop()
        ready = threading.Event()

        async def serve() -> None:
            self._server = await asyncio.start_server(self._handle, sock=sock, limit=HEAD_LIMIT)
            ready.set()

        def run() -> None:
            assert self._loop is not None
            self._loop.run_until_complete(serve())
            self._loop.run_forever()

        self._thread = threading.Thread(target=run, name=f"legnav-http-proxy-{self.port}", daemon=True)
        self._thread.start()
        if not ready.wait(10.0):
            raise UsageError(f"{self.flag} {self.port}: the front server did not start")
        return self

    async def _handle(self, client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        try:
            try:
                raw = await asyncio.wait_for(client_r.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, asyncio.TimeoutError, ConnectionError):
                return
            head = _head(raw)
            refused = (
                (400, "not an HTTP/1.x request")
                if head is None
                else self.rule.refusal(
                    head[0],
                    _one(head[1].get("host", [])),
                    None if not head[1].get("origin") else (_one(head[1]["origin"]) or "(several)"),
                )
            )
            if refused is not None:
                self.refused += 1
                status, why = refused
                body = (why + "\n").encode()
                client_w.write(
                    f"HTTP/1.1 {status} {REASONS[status]}\r\nContent-Type: text/plain; charset=utf-8\r\n"
                    f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n".encode()
                    + body
                )
                with contextlib.suppress(ConnectionError):
                    await client_w.drain()
                return
            try:
                up_r, up_w = await asyncio.open_connection("127.0.0.1", self.target)
            except OSError:
                return
            up_w.write(raw)
            await asyncio.gather(self._pipe(client_r, up_w), self._pipe(up_r, client_w))
        finally:
            client_w.close()

    @staticmethod
    async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        try:
            while data := await src.read(256 * 1024):
                dst.write(data)
                await dst.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            with contextlib.suppress(Exception):
                dst.close()

    def close(self) -> None:
        """Stop listening, drop the open connections, end the thread. Idempotent."""
        loop, self._loop = self._loop, None
        if loop is None:
            return

        async def stop() -> None:
            if self._server is not None:
                self._server.close()
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(stop(), loop).result(5.0)
        loop.call_soon_threadsafe(loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if not loop.is_running():
            loop.close()


__all__ = ["GuardedProxy"]
