"""Requests count as use of the lab (server/core/idle.py): every HTTP request the
API accepts, except ``GET /api/health``, wakes a suspended lab before it is
answered, and keeps a running one awake. A health check (a reverse proxy's, a
container's, JupyterHub's) must not keep an unused lab running; it still answers
and says whether the lab is suspended."""

from __future__ import annotations

from starlette.types import ASGIApp, Receive, Scope, Send

from server.core.access_token import normalized_path
from server.core.idle import IdleSuspend

NOT_USE = frozenset({"/api/health"})
"""Paths that do not count as use (normalized, without the proxy's prefix)."""


class IdleUse:
    """ASGI middleware: records each request (but health) as a use of the lab."""

    def __init__(self, app: ASGIApp, idle: IdleSuspend) -> None:
        self.app = app
        self.idle = idle

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            path = normalized_path(scope["path"], scope.get("root_path", ""))
            if path.rstrip("/") not in NOT_USE:
                self.idle.use(f"{scope['method']} {path}")
        await self.app(scope, receive, send)
