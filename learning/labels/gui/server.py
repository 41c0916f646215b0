"""The labelling GUI's web app (FastAPI, served by uvicorn on 127.0.0.1).

The page (static/) asks for the steps, shows each step's frames beside the
next step's and posts one request per keypress; a request returns only after
its label is in the sidecar (LabelStore flushes it), so the page's "saved"
is true even if the server is killed the next instant. A request whose Host is
not the server's address, or a change whose Origin is another site's, is refused
before any route runs (http_guard.py: DNS rebinding).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import socket
import threading
from collections.abc import Iterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, AsyncIterator

from fastapi import FastAPI, HTTPException
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel

from ....errors import UsageError
from ....http_guard import HostRule
from ....schemas import Action
from .store import LabelStore

log = logging.getLogger("legnav")

STATIC = Path(__file__).with_name("static")


@dataclass(frozen=True)
class GuiConfig:
    """One `legnav label gui` server."""

    log: str | Path
    host: str = "127.0.0.1"
    port: int = 8000
    tolerance_s: float = 0.1

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise UsageError(f"--port {self.port}: must be 0..65535")
        if self.tolerance_s <= 0:
            raise UsageError(f"--tolerance {self.tolerance_s}: must be positive")


class LabelIn(BaseModel):
    pos: int
    action: str


class SameOrigin:
    """ASGI middleware: a request the rule refuses gets its status and one-line reason,
    and never reaches the app (nothing is read from the log or written to the sidecar)."""

    def __init__(self, app: Any, rule: HostRule) -> None:
        self.app = app
        self.rule = rule

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "http":
            headers: dict[bytes, list[str]] = {}
            for k, v in scope["headers"]:
                headers.setdefault(k.lower(), []).append(v.decode("latin-1"))
            hosts, origins = headers.get(b"host", []), headers.get(b"origin", [])
            refused = self.rule.refusal(
                scope["method"],
                hosts[0] if len(hosts) == 1 else None,
                origins[0] if len(origins) == 1 else (None if not origins else "(several)"),
            )
            if refused is not None:
                status, why = refused
                log.info("refused %s %s: %s", scope["method"], scope.get("path", ""), why)
                body = (why + "\n").encode()
                await send(
                    {
                        "type": "http.response.start",
                        "status": status,
                        "headers": [
                            (b"content-type", b"text/plain; charset=utf-8"),
                            (b"content-length", str(len(body)).encode()),
                        ],
                    }
                )
                await send({"type": "http.response.body", "body": body})
                return
        await self.app(scope, receive, send)


def create_app(store: LabelStore, rule: HostRule) -> Any:
    """The app over an open store, behind `rule`; the store is closed (sidecar finalised) at shutdown."""

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        try:
            yield
        finally:
            store.close()

    app = FastAPI(title="legnav label gui", lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/")
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    def state() -> dict[str, Any]:
        return store.state()

    @app.get("/api/frame/{pos}/{camera}")
    def frame(pos: int, camera: str) -> Response:
        try:
            data = store.frame(pos, camera)
        except IndexError:
            raise HTTPException(404, f"no step at position {pos}") from None
        if data is None:
            raise HTTPException(404, f"step {pos} has no frame from {camera!r}")
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "max-age=3600"})

    @app.post("/api/label")
    def label(body: LabelIn) -> dict[str, Any]:
        try:
            action = Action.parse(body.action)
        except ValueError as e:
            raise HTTPException(422, str(e)) from None
        try:
            step = store.label(body.pos, action)
        except IndexError:
            raise HTTPException(404, f"no step at position {body.pos}") from None
        return {"step": step, "progress": store.progress()}

    @app.post("/api/undo")
    def undo() -> dict[str, Any]:
        pos = store.undo()
        step = None if pos is None else store.state()["steps"][pos]
        return {"pos": pos, "step": step, "progress": store.progress()}

    return SameOrigin(app, rule)


def bind(host: str, port: int) -> socket.socket:
    """A listening socket, or a UsageError naming the flag."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise UsageError(f"--host {host} --port {port}: cannot listen there: {e.strerror}") from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def serve(cfg: GuiConfig) -> int:
    """Run until Ctrl-C or SIGTERM; the sidecar is finalised on the way out."""
    import uvicorn

    store = LabelStore(cfg.log, tolerance_s=cfg.tolerance_s)
    try:
        sock = bind(cfg.host, cfg.port)
    except BaseException:
        store.close()
        raise
    port = sock.getsockname()[1]
    if cfg.host not in ("127.0.0.1", "localhost", "::1"):
        log.warning("listening on %s: anyone who can reach this address can change the labels", cfg.host)
    prog = store.progress()
    print(
        f"legnav label gui: http://{cfg.host}:{port}/  ({len(store.steps)} steps, "
        f"{prog['labelled']}/{prog['labelable']} labelled; labels go to {store.sidecar}; Ctrl-C stops)",
        flush=True,
    )

    class _Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            """Ctrl-C and SIGTERM shut down gracefully and the command exits 0
            (uvicorn would re-raise the signal after its shutdown)."""
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            previous = {s: signal.signal(s, self.handle_exit) for s in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for s, handler in previous.items():
                    signal.signal(s, handler)

    app = create_app(store, HostRule(cfg.host, port))
    server = _Server(uvicorn.Config(app, log_level="warning", access_log=False))
    try:
        server.run(sockets=[sock])
    finally:
        store.close()
        sock.close()
    return 0
