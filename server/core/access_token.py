"""The optional shared lecture token that protects the state-changing endpoints.

Without a token (the default) anyone who can reach the ports may drive the
simulation. With ``python -m server --token TOKEN`` (or ``LAB_TOKEN`` in the
environment) every HTTP request that could change the simulation — any method
other than GET / HEAD / OPTIONS under ``/api/`` — must carry the token, either as
``Authorization: Bearer TOKEN`` or as ``X-Lab-Token: TOKEN``; without it the
answer is 401, with a wrong one 403, both with a message saying how to send it.
Reading stays open, so students can watch (``GET /api/state``, the 3-D view) and
``POST /api/analysis/...`` stays open too: it computes, it changes nothing.

The GUI (server/view/panel/access.py) gates its controls with :func:`token_matches`
through ``BalanceLab.token_matches``. Comparisons are constant-time.

Public API: :data:`TOKEN_HEADER`, :func:`validate_token`, :func:`token_matches`,
:func:`request_token`, :class:`TokenMiddleware`.
"""

from __future__ import annotations

import hmac
import json
import re
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import unquote

from server.core.errors import CommandError

TOKEN_HEADER = "X-Lab-Token"
"""The header that may carry the token instead of ``Authorization: Bearer``."""
TOKEN_PATTERN = re.compile(r"[!-~]{8,256}")
"""Printable ASCII without spaces, 8 to 256 characters: it must fit in a header."""
OPEN_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
"""Methods that never change the simulation: always open."""
OPEN_PREFIXES = ("/api/analysis/",)
"""POST routes that compute but change nothing: open as well."""

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]


def validate_token(token: str) -> str:
    """``token`` if it is usable as a shared token, else :class:`CommandError`."""
    if not isinstance(token, str) or not TOKEN_PATTERN.fullmatch(token):
        raise CommandError(
            "the token must be 8 to 256 printable ASCII characters without spaces "
            f"(got {len(token) if isinstance(token, str) else type(token).__name__}"
            " characters)"
        )
    return token


def token_matches(text: str | None, expected: str | None) -> bool:
    """Does ``text`` equal the configured token? True when no token is set.

    Constant-time in the token's content (:func:`hmac.compare_digest` on bytes).
    """
    if expected is None:
        return True
    if not isinstance(text, str):
        return False
    return hmac.compare_digest(
        text.strip().encode("utf-8", "replace"), expected.encode("utf-8")
    )


def request_token(headers: list[tuple[bytes, bytes]]) -> str | None:
    """The token a request carries (Bearer or X-Lab-Token), or None."""
    for key, value in headers:
        name = key.decode("latin-1").lower()
        text = value.decode("latin-1").strip()
        if name == "authorization":
            scheme, _, credential = text.partition(" ")
            if scheme.lower() == "bearer" and credential.strip():
                return credential.strip()
        elif name == TOKEN_HEADER.lower() and text:
            return text
    return None


def normalized_path(path: str, root_path: str = "") -> str:
    """``path`` as the app routes it: percent-decoded, repeated slashes collapsed,
    the proxy's ``root_path`` prefix removed (uvicorn passes it included)."""
    clean = re.sub(r"/+", "/", unquote(path))
    root = re.sub(r"/+", "/", unquote(root_path)).rstrip("/")
    if root and (clean == root or clean.startswith(root + "/")):
        clean = clean[len(root) :] or "/"
    return clean


def is_protected(method: str, path: str, root_path: str = "") -> bool:
    """Does this request need the token (when one is set)? Every method that may
    change something does, whatever the path and however it is spelled, unless
    the normalized path is one of OPEN_PREFIXES."""
    if method.upper() in OPEN_METHODS:
        return False
    return not normalized_path(path, root_path).startswith(OPEN_PREFIXES)


class TokenMiddleware:
    """ASGI middleware: refuses protected requests without the right token.

    ``get_token`` is read per request (None = open lab), so tests and the lab can
    share one app object.
    """

    def __init__(self, app: ASGIApp, get_token: Callable[[], str | None]) -> None:
        self.app = app
        self.get_token = get_token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        expected = self.get_token()
        if (
            expected is None
            or scope["type"] != "http"
            or not is_protected(
                scope["method"], scope["path"], scope.get("root_path", "")
            )
        ):
            await self.app(scope, receive, send)
            return
        given = request_token(scope.get("headers", []))
        if given is not None and token_matches(given, expected):
            await self.app(scope, receive, send)
            return
        how = (
            f"send 'Authorization: Bearer <token>' or '{TOKEN_HEADER}: <token>'; "
            "GET requests (watching) need no token"
        )
        if given is None:
            status, detail = (
                401,
                f"{scope['method']} {scope['path']} changes the simulation and this "
                f"lab requires the lecture token: {how}",
            )
        else:
            status, detail = 403, f"wrong lecture token for {scope['path']}: {how}"
        body = json.dumps({"detail": detail}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
        ]
        if status == 401:
            headers.append((b"www-authenticate", b'Bearer realm="balance-lab"'))
        await send(
            {"type": "http.response.start", "status": status, "headers": headers}
        )
        await send({"type": "http.response.body", "body": body})
