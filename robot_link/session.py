"""Opening zenoh sessions for the link: safe defaults, user config on top.

Defaults: peer mode, multicast and gossip scouting off (nothing is discovered,
endpoints are explicit), listening on 127.0.0.1 only, and a short transport
lease so a dead peer's liveliness tokens go within about a second. A
`--zenoh-config` JSON5 file (TLS, usrpwd, ACLs, other endpoints) is loaded
first; our defaults fill only what it leaves unset, and explicit flags win.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import zenoh

from ..errors import LinkError, UsageError

log = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


@dataclasses.dataclass(frozen=True)
class SessionConfig:
    """How one side of the link opens its zenoh session."""

    listen: tuple[str, ...] = ()
    """Endpoints to listen on (the robot: `tcp/127.0.0.1:7447`)."""
    connect: tuple[str, ...] = ()
    """Endpoints to connect to (a controller: the robot's listen endpoint)."""
    zenoh_config: Path | None = None
    """JSON5 zenoh config file loaded first (TLS, usrpwd, ACL)."""
    lease_s: float = 1.0
    """transport/link/tx/lease: a silent peer is declared gone after this."""
    default_listen: tuple[str, ...] = ()
    """Listen here when neither `listen` nor the config file names endpoints."""

    def __post_init__(self) -> None:
        if self.lease_s <= 0:
            raise UsageError(f"--lease-s must be positive, got {self.lease_s}")
        for ep in (*self.listen, *self.connect, *self.default_listen):
            if "/" not in ep:
                raise UsageError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447 (or tls/HOST:PORT)")


def _unset(cfg: zenoh.Config, key: str) -> bool:
    """True when `key` still holds zenoh's own default (the file did not set it).
    zenoh's default listen endpoints are `tcp/[::]:0`, every interface: never kept."""
    try:
        return bool(cfg.get_json(key) == zenoh.Config().get_json(key))
    except Exception:
        return True


def build_config(sc: SessionConfig) -> zenoh.Config:
    """The zenoh.Config for `sc` (raises UsageError naming a bad config file)."""
    if sc.zenoh_config is not None:
        path = Path(sc.zenoh_config)
        if not path.is_file():
            raise UsageError(f"--zenoh-config {path}: no such file")
        try:
            cfg = zenoh.Config.from_file(str(path))
        except Exception as e:
            raise UsageError(f"--zenoh-config {path}: not a valid zenoh config: {e}") from None
    else:
        cfg = zenoh.Config()

    def default(key: str, value: Any) -> None:
        if _unset(cfg, key):
            cfg.insert_json5(key, json.dumps(value))

    default("mode", "peer")
    default("scouting/multicast/enabled", False)
    default("scouting/gossip/enabled", False)
    cfg.insert_json5("transport/link/tx/lease", json.dumps(int(sc.lease_s * 1000)))
    cfg.insert_json5("transport/link/tx/keep_alive", json.dumps(4))
    if sc.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(sc.listen)))
    elif _unset(cfg, "listen/endpoints"):
        cfg.insert_json5("listen/endpoints", json.dumps(list(sc.default_listen)))
    if sc.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(sc.connect)))
    return cfg


def open_session(sc: SessionConfig) -> zenoh.Session:
    """Open a session; a bad endpoint or busy port becomes a LinkError."""
    cfg = build_config(sc)
    try:
        return zenoh.open(cfg)
    except Exception as e:
        where = ", ".join(sc.listen or sc.connect) or "(config file endpoints)"
        raise LinkError(f"cannot open a zenoh session on {where}: {e}") from None
