"""ASGI middleware refusing request bodies over a size limit (413)."""

from __future__ import annotations

import json
from typing import Any

MAX_BODY_BYTES = 64 * 1024
"""Largest request body accepted [bytes]; the biggest valid one (an analysis
request with 8 contacts and 16 wrenches) is a few KiB."""


class BodySizeLimit:
    """ASGI middleware: 413 for a request body over ``limit`` bytes.

    Checks the declared Content-Length first, then counts a chunked body while
    buffering it (at most ``limit`` bytes are ever held), so the app never sees an
    oversized body whatever the client declares. A client that goes away before
    its body is complete gets nothing run: a truncated body is not a request (its
    first bytes can be valid JSON, ``{}`` of a longer one).
    """

    def __init__(self, app: Any, limit: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers", []))
        declared = headers.get(b"content-length")
        if declared is not None and (
            not declared.isdigit() or int(declared) > self.limit
        ):
            await self._refuse(send)
            return
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away mid-body: nobody to answer
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.limit:
                await self._refuse(send)
                return
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Any) -> None:
        detail = (
            f"request body too large: at most {self.limit} bytes "
            f"({self.limit // 1024} KiB)"
        )
        body = json.dumps({"detail": detail}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})
