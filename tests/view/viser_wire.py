"""What a browser and the viser server tell each other, recorded in the browser.

Playwright sees every websocket frame of the page. The server's frames are viser's
hybrid format (two little-endian uint64 sizes, a zstd-compressed msgpack
``{"messages": [...]}``, then raw buffers); the browser's are plain msgpack
messages. :class:`WireRecorder` decodes both and keeps them with their arrival
time, so a test can read, from outside the lab, the camera the browser really
uses and the labels and node visibilities the server sent.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec

from tests.view.raw_viewer import decode_batch


@dataclass
class WireRecorder:
    """The decoded messages of one page's viser websocket, in arrival order."""

    received: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    """(the server's send time [s, its perf_counter], message) sent by the
    server (its own clock: playwright's sync API hands events over late)."""
    sent: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    """(monotonic time [s], message) sent by the browser."""
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def attach(self, page: Any) -> None:
        """Record the websockets ``page`` opens from now on."""
        page.on("websocket", self._on_websocket)

    def _on_websocket(self, ws: Any) -> None:
        ws.on("framereceived", self._on_received)
        ws.on("framesent", self._on_sent)

    def _on_received(self, payload: bytes | str) -> None:
        if isinstance(payload, str) or len(payload) < 16:
            return
        batch = decode_batch(payload)
        sent_at = float(batch.get("timestampSec", 0.0))
        with self._lock:
            self.received.extend((sent_at, m) for m in batch.get("messages", ()))

    def _on_sent(self, payload: bytes | str) -> None:
        if isinstance(payload, str):
            return
        try:
            message = msgspec.msgpack.decode(payload)
        except msgspec.DecodeError:
            return
        with self._lock:
            self.sent.append((time.monotonic(), message))

    def of_type(self, kind: str, sent: bool = False) -> list[tuple[float, dict]]:
        with self._lock:
            messages = list(self.sent if sent else self.received)
        return [(t, m) for t, m in messages if m.get("type") == kind]

    def camera(self) -> dict[str, Any] | None:
        """The browser's newest camera (position, look_at, up_direction, fov,
        image_width, image_height), or None before it reported one."""
        cameras = self.of_type("ViewerCameraMessage", sent=True)
        return cameras[-1][1] if cameras else None

    def server_now(self) -> float:
        """The server's time of the newest message received [s] (0: none)."""
        with self._lock:
            return self.received[-1][0] if self.received else 0.0

    def visibility(self, name: str, since: float = 0.0) -> list[tuple[float, bool]]:
        """(server time, visible) of each visibility change the server sent for
        node ``name`` at or after ``since`` (server time)."""
        return [
            (t, bool(m["visible"]))
            for t, m in self.of_type("SetSceneNodeVisibilityMessage")
            if m.get("name") == name and t >= since
        ]
