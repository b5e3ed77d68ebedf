"""What keeps the pages a lab user visits from driving the lab (ASGI middleware).

The lab listens on localhost without authentication by default, and a browser
sends requests to localhost for any web page it shows. Two rules close that:

* :class:`HostGuard` — **DNS rebinding.** A page at ``http://evil.example:8000``
  whose name the attacker re-points to 127.0.0.1 is, for the browser, the same
  origin as the lab: it may read and drive the API. Its requests carry
  ``Host: evil.example:8000`` though, so every request whose Host is not a name
  this server answers to gets 400: ``localhost``, ``127.0.0.1``, ``[::1]``, the
  bind host (``--host``), the names given with ``--allowed-host`` (a reverse
  proxy's public name), and, when the lab binds to every interface (``0.0.0.0``
  or ``::``), any IP address (a request to an IP literal cannot come from a
  rebound name). The port is not checked (a proxy may forward its own).
* :class:`SimpleRequestGuard` — **cross-site requests.** A page of another origin
  can send "simple" requests without asking first: a form POST
  (``application/x-www-form-urlencoded``, ``multipart/form-data``), a
  ``text/plain`` body, or a ``fetch`` with no body at all. It cannot read the
  answer, but it would not need to: ``POST /api/reset`` would already have acted.
  So every request with a method other than GET / HEAD / OPTIONS must either be
  declared JSON (``Content-Type: application/json``; an empty body is fine) or
  carry a header no simple request can have (``X-Requested-With``,
  ``X-Lab-Token`` or ``Authorization``); otherwise 415 with a message saying
  what to send. A browser asks (CORS preflight) before it sends either from
  another origin, and this server grants no cross-origin request.

Both answer JSON ``{"detail": ...}`` and never read the body.

Public API: :class:`HostGuard`, :class:`SimpleRequestGuard`, :func:`allowed_hosts`,
:data:`CUSTOM_HEADERS`.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from server.core.access_token import OPEN_METHODS, TOKEN_HEADER, ASGIApp
from server.core.hosts import (
    LOCAL_HOSTS,
    host_of,
    is_ip,
    normalized_host,
)

CUSTOM_HEADERS = ("x-requested-with", TOKEN_HEADER.lower(), "authorization")
"""Headers that no cross-site simple request can carry: any one of them marks a
state-changing request as sent by a script of the user's own."""
REQUESTED_WITH = "X-Requested-With"


def allowed_hosts(bind_host: str, extra: Iterable[str] = ()) -> frozenset[str]:
    """The names of :class:`HostGuard`: loopback, the bind host, ``extra``."""
    names = {normalized_host(n) for n in (*LOCAL_HOSTS, bind_host, *extra)}
    names.discard("")
    return frozenset(names)


async def _answer(send: Any, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _header(scope: Any, name: bytes) -> str | None:
    for key, value in scope.get("headers", []):
        if key.lower() == name:
            return value.decode("latin-1")
    return None


class HostGuard:
    """ASGI middleware: 400 for a request whose Host is not one of ours.

    ``names``: the accepted host names (:func:`allowed_hosts`); ``any_ip``: accept
    every IP literal too (the lab binds to all interfaces).
    """

    def __init__(self, app: ASGIApp, names: frozenset[str], any_ip: bool) -> None:
        self.app = app
        self.names = names
        self.any_ip = any_ip

    def accepts(self, header: str | None) -> bool:
        if header is None:
            return False
        host = host_of(header)
        return host in self.names or (self.any_ip and is_ip(host))

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        header = _header(scope, b"host")
        if self.accepts(header):
            await self.app(scope, receive, send)
            return
        names = ", ".join(f"[{n}]" if ":" in n else n for n in sorted(self.names))
        extra = " or any IP address" if self.any_ip else ""
        await _answer(
            send,
            400,
            f"Host {header!r} is not a name this lab serves (accepted: {names}"
            f"{extra}); behind a reverse proxy, start the lab with "
            "--allowed-host NAME for the name the proxy forwards",
        )


def _media_type(value: str | None) -> str:
    return (value or "").split(";", 1)[0].strip().lower()


class SimpleRequestGuard:
    """ASGI middleware: 415 for a state-changing request a foreign page could send.

    Passes GET / HEAD / OPTIONS, JSON bodies (``application/json`` or
    ``…+json``) and requests carrying one of :data:`CUSTOM_HEADERS`.
    """

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    @staticmethod
    def accepts(method: str, headers: list[tuple[bytes, bytes]]) -> bool:
        if method.upper() in OPEN_METHODS:
            return True
        content_type = None
        for key, value in headers:
            name = key.decode("latin-1").lower()
            if name in CUSTOM_HEADERS and value.strip():
                return True
            if name == "content-type":
                content_type = value.decode("latin-1")
        media = _media_type(content_type)
        return media == "application/json" or media.endswith("+json")

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or self.accepts(
            scope["method"], scope.get("headers", [])
        ):
            await self.app(scope, receive, send)
            return
        given = _media_type(_header(scope, b"content-type")) or "none"
        await _answer(
            send,
            415,
            f"{scope['method']} {scope['path']}: a request that changes the lab "
            "must be JSON: send 'Content-Type: application/json' (with a JSON "
            "body, or none: -d '{}' works everywhere), or the header "
            f"'{REQUESTED_WITH}: balance-lab'; got Content-Type {given}. Forms, "
            "text/plain and bodiless requests without that header are refused so "
            "that no other web page open in a browser can drive the lab",
        )
