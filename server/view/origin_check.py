"""The 3-D view's websocket accepts browsers only from the origins the lab serves.

A page on another site (or a DNS name rebound to 127.0.0.1) can open a websocket
to a lab on the viewer's machine: browsers do not apply the same-origin policy
to websockets, they only send an ``Origin`` header. The view therefore refuses,
with HTTP 403, a websocket upgrade whose ``Origin`` is present and not one of:

* ``localhost``, ``127.0.0.1``, ``[::1]`` and the host the servers bind to (any
  scheme, any port: the API and the view are on different ports);
* an IP address equal to the one the request was sent to (its ``Host`` header):
  a page loaded from ``http://192.168.1.10:8000`` when the lab binds to
  ``0.0.0.0``. An IP address cannot be rebound, so this is the same server;
* the extra origins given with ``--allowed-origin`` (``LabConfig.allowed_origins``):
  a host name (``lab.example.org``, any scheme and port) or a full origin
  (``https://lab.example.org``, only that scheme and port) — what a reverse
  proxy's users see in the address bar.

A missing ``Origin`` (scripts, the tests' raw clients) is allowed: only browsers
send it, and a script needs no browser's help to connect.

Two more refusals at the same door, both things a client can do at will:

* an upgrade that does not offer this viser's subprotocol (``viser-v<version>``)
  gets HTTP 400 naming the version (viser itself would print a line per attempt,
  outside the lab's log limits: 800 lines a second from one script);
* a frame over :data:`MAX_CLIENT_FRAME_BYTES` closes its connection (1009): viser
  accepts 50 MiB for a rendered image sent back on request, which the lab never
  asks for, and two dozen such frames had left the view process 2 GiB larger.

viser internals relied on (viser 1.1.1): viser/infra/_infra.py starts its server
with ``websockets.asyncio.server.serve(..., process_request=...)`` inside
``ViserServer()``; :func:`start_viser` replaces that function for the duration of
the constructor and wraps the ``process_request`` viser passes (its static file
server) with the check. If viser did not call it, the view is stopped and the lab
refuses to start (fail closed).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable
from http import HTTPStatus
from typing import Any
from urllib.parse import urlsplit

import viser

from server.core.errors import BalanceLabError
from server.core.hosts import LOCAL_HOSTS, WILDCARD_HOSTS, host_of, is_ip

log = logging.getLogger(__name__)


MAX_CLIENT_FRAME_BYTES = 1 << 20
"""Largest websocket message a viewer may send [bytes]: a browser's largest (a
GUI text value, a camera update) is a few KiB."""

_PATCH_LOCK = threading.Lock()
"""One ViserServer construction with the patched ``serve`` at a time."""


def normalise_allowed_origin(text: str) -> str:
    """``text`` as an allowed origin: a lower-case host name, or
    ``scheme://host[:port]`` for an exact origin.

    Raises BalanceLabError naming the accepted forms.
    """
    raw = text.strip()
    bad = BalanceLabError(
        f"allowed origin {text!r}: give a host name (lab.example.org) or an origin "
        "(https://lab.example.org[:port]) without path, user or spaces"
    )
    if not raw or any(c.isspace() for c in raw) or len(raw) > 253:
        raise bad
    if "://" not in raw:
        host = host_of(raw)
        if not host or any(c in raw for c in "/?#@"):
            raise bad
        return host
    try:
        parts = urlsplit(raw)
        port = parts.port
    except ValueError as exc:
        raise bad from exc
    if (
        parts.scheme not in ("http", "https")
        or not parts.hostname
        or parts.path not in ("", "/")
        or parts.query
        or parts.fragment
        or parts.username is not None
    ):
        raise bad
    return _origin_text(parts.scheme, parts.hostname, port)


class OriginPolicy:
    """Which ``Origin`` headers the view's websocket accepts (see the module)."""

    def __init__(self, bind_host: str, extra: Iterable[str] = ()) -> None:
        hosts = set(LOCAL_HOSTS)
        bind = host_of(bind_host)
        if bind not in WILDCARD_HOSTS:
            hosts.add(bind)
        origins: set[str] = set()
        for entry in extra:
            value = normalise_allowed_origin(entry)
            (origins if "://" in value else hosts).add(value)
        self.hosts = frozenset(hosts)
        self.origins = frozenset(origins)

    def allows(self, origin: str | None, host_header: str | None) -> bool:
        """Whether a websocket upgrade with these headers may connect."""
        if origin is None:
            return True
        try:
            parts = urlsplit(origin.strip())
            port = parts.port
        except ValueError:
            return False
        host = (parts.hostname or "").lower()
        if parts.scheme not in ("http", "https") or not host:
            return False  # "null" (sandboxed pages, files), other schemes
        if host in self.hosts:
            return True
        if _origin_text(parts.scheme, host, port) in self.origins:
            return True
        return is_ip(host) and host == host_of(host_header or "")


def start_viser(host: str, port: int, policy: OriginPolicy) -> viser.ViserServer:
    """A started ViserServer whose websocket upgrades pass ``policy``."""
    import websockets.asyncio.server as ws_server

    original = ws_server.serve
    hooked: list[bool] = []

    def serve(*args: Any, **kwargs: Any) -> Any:
        kwargs["process_request"] = _checking(policy, kwargs.get("process_request"))
        kwargs["max_size"] = MAX_CLIENT_FRAME_BYTES
        hooked.append(True)
        return original(*args, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            server = viser.ViserServer(host=host, port=port, verbose=False)
        finally:
            ws_server.serve = original  # type: ignore[misc]
    if not hooked:
        server.stop()
        raise BalanceLabError(
            f"viser {viser.__version__} did not start its websocket server through "
            "websockets.asyncio.server.serve: the Origin check cannot be installed"
        )
    return server


def _checking(policy: OriginPolicy, inner: Any) -> Any:
    """viser's ``process_request`` with the Origin check in front of it."""

    def process_request(connection: Any, request: Any) -> Any:
        headers = request.headers
        if str(headers.get("Upgrade", "")).lower() == "websocket":
            try:
                origin = headers.get("Origin")
                host = headers.get("Host")
            except Exception:  # repeated headers: refuse
                origin, host = "<several>", None
            if not policy.allows(origin, host):
                log.warning("3-D view: websocket from Origin %r refused", origin)
                return connection.respond(
                    HTTPStatus.FORBIDDEN,
                    f"Origin {origin} is not allowed to open the lab's 3-D view "
                    "(start the lab with --allowed-origin for a proxy's host name)\n",
                )
            if not _speaks_this_viser(headers):
                log.warning("3-D view: websocket of another viser version refused")
                return connection.respond(
                    HTTPStatus.BAD_REQUEST,
                    f"this 3-D view speaks viser-v{viser.__version__}: reload the "
                    "page (it was loaded from another version of the lab)\n",
                )
        return None if inner is None else inner(connection, request)

    return process_request


def _speaks_this_viser(headers: Any) -> bool:
    """The first ``viser-v…`` subprotocol offered (the one viser picks) is ours."""
    try:
        offered = [
            p.strip()
            for value in headers.get_all("Sec-WebSocket-Protocol")
            for p in str(value).split(",")
        ]
    except Exception:  # noqa: BLE001 - unreadable headers: refuse
        return False
    first = next((p for p in offered if p.startswith("viser-v")), None)
    return first == f"viser-v{viser.__version__}"


def _origin_text(scheme: str, host: str, port: int | None) -> str:
    default = {"http": 80, "https": 443}[scheme]
    shown = f"[{host}]" if ":" in host else host
    return (
        f"{scheme}://{shown}"
        if port in (None, default)
        else (f"{scheme}://{shown}:{port}")
    )
