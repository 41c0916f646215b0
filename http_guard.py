"""Which requests a legnav web server answers: those addressed to it, from its own pages.

A local server is open to DNS rebinding: a page the user visits can point its own
name at 127.0.0.1 and then talk to the server as if it were the page's own site (the
browser sends `Host: evil.example`, and no CORS rule applies). So every legnav server
(the label GUI, the web replay) answers a request only when its `Host` is an address
the server was started on, with its port: 127.0.0.1, localhost, [::1], or the
`--host` / `--bind` it was given (on a wildcard bind, any IP literal and this
machine's own names, none of which a page can rebind). A request that changes
something (not GET, HEAD or OPTIONS) must also come from one of those origins when it
names one (`Origin`, which browsers always send with such a request; curl sends none).
"""

from __future__ import annotations

import ipaddress
import socket
import urllib.parse
from dataclasses import dataclass

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1")
WILDCARDS = ("0.0.0.0", "::", "")
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def _split(hostport: str) -> tuple[str, int | None] | None:
    """(host, port) of a `Host` value (`[::1]:80`, `name:80`, `name`), lowercased; None if malformed."""
    hostport = hostport.strip().lower()
    if hostport.startswith("["):
        host, sep, rest = hostport[1:].partition("]")
        if not sep or (rest and not rest.startswith(":")):
            return None
        port_text = rest[1:] if rest else ""
    else:
        host, _, port_text = hostport.partition(":") if hostport.count(":") <= 1 else (hostport, "", "")
    if not host or (port_text and not port_text.isdigit()):
        return None
    return host.rstrip("."), int(port_text) if port_text else None


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class HostRule:
    """The addresses one server answers to: `port` is its own, `origin_ports` the ports
    of the sibling servers whose pages may change it (the web viewer's page posts to the
    gRPC proxy beside it)."""

    bind: str
    port: int
    origin_ports: tuple[int, ...] = ()

    def names(self) -> frozenset[str]:
        """Host names (without port) this server answers to; on a wildcard bind also any IP literal."""
        names = set(LOOPBACK_NAMES)
        bind = self.bind.strip("[]").lower()
        if bind in WILDCARDS:
            for name in (socket.gethostname(), socket.getfqdn()):
                if name:
                    names.add(name.lower().rstrip("."))
        else:
            names.add(bind.rstrip("."))
        return frozenset(names)

    def _ours(self, host: str, port: int | None, ports: tuple[int, ...]) -> bool:
        if (port if port is not None else 80) not in ports:
            return False
        return host in self.names() or (self.bind.strip("[]") in WILDCARDS and _is_ip(host))

    def host_ok(self, host: str | None) -> bool:
        """Whether a `Host` header names this server (its address and port)."""
        split = _split(host) if host else None
        return split is not None and self._ours(*split, (self.port,))

    def origin_ok(self, origin: str) -> bool:
        """Whether an `Origin` header is a page of this server or of its siblings (`null` is not)."""
        url = urllib.parse.urlsplit(origin.strip())
        if url.scheme != "http" or not url.netloc or url.path not in ("", "/"):
            return False
        split = _split(url.netloc)
        return split is not None and self._ours(*split, (self.port, *self.origin_ports))

    def refusal(self, method: str, host: str | None, origin: str | None) -> tuple[int, str] | None:
        """(status, one-line reason) for a request this server must not answer, else None."""
        if not self.host_ok(host):
            return 421, f"Host {host!r} is not this server (it answers to {self.describe()})"
        if method.upper() not in SAFE_METHODS and origin is not None and not self.origin_ok(origin):
            return 403, f"Origin {origin!r} is not a page of this server: nothing was changed"
        return None

    def describe(self) -> str:
        shown = sorted(f"[{n}]" if ":" in n else n for n in self.names())
        extra = ", any IP address" if self.bind.strip("[]") in WILDCARDS else ""
        return f"{', '.join(shown)}{extra} on port {self.port}"


__all__ = ["HostRule", "LOOPBACK_NAMES", "SAFE_METHODS", "WILDCARDS"]
