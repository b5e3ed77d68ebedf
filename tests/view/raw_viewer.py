"""A raw websocket client of the viser view: what a script (or a modified browser)
can send, without the browser's own checks.

It speaks viser's wire format (benchmarks/viewer_clients.py): it offers the
``viser-v<version>`` subprotocol, says hello with the camera message a browser
sends first, and decodes every frame the server sends (zstd-compressed msgpack
of a list of messages; binary buffers are ignored) into plain dicts, collected
by a reader thread so the server is never slowed by an unread socket.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import msgspec
import viser
import zstandard
from viser._messages import GuiUpdateMessage, Message
from websockets.sync.client import ClientConnection, connect

from benchmarks.viewer_clients import browser_camera


def open_socket(port: int, origin: str | None = None) -> ClientConnection:
    """viser's websocket on 127.0.0.1:``port`` (with an ``Origin`` header if given)."""
    headers = {"Origin": origin} if origin is not None else None
    return connect(
        f"ws://127.0.0.1:{port}",
        subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
        additional_headers=headers,
        max_size=None,
        compression=None,
        open_timeout=20,
    )


def decode_batch(frame: bytes) -> dict[str, Any]:
    """One server frame: two little-endian uint64 sizes, then a zstd-compressed
    msgpack ``{"messages": [...], "timestampSec": ...}`` (then raw buffers)."""
    inner = int.from_bytes(frame[0:8], "little")
    size = int.from_bytes(frame[8:16], "little")
    payload = zstandard.ZstdDecompressor().decompress(
        frame[16 : 16 + size], max_output_size=inner
    )
    return dict(msgspec.msgpack.decode(payload))


def decode(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one server frame."""
    return list(decode_batch(frame)["messages"])


class RawViewer:
    """One connected raw client; ``messages`` grows as frames arrive."""

    def __init__(self, port: int) -> None:
        self.ws = open_socket(port)
        self.messages: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.send(browser_camera())
        # the server's state as of now: the scene and panel backlog is replayed
        # up to viser's end-of-replay marker
        self.wait_for(lambda m: m.get("type") == "ReplayDoneMessage", timeout=60.0)

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, bytes):
                    batch = decode(frame)
                    with self._lock:
                        self.messages.extend(batch)
        except Exception:  # closed
            pass

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5.0)

    def send(self, message: Message) -> None:
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def send_raw(self, mapping: dict[str, Any]) -> None:
        """Any msgpack mapping (fields viser's own classes would not build)."""
        self.ws.send(msgspec.msgpack.encode(mapping))

    def update(self, uuid: str, **updates: Any) -> None:
        self.send(GuiUpdateMessage(uuid, updates))

    def snapshot(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.messages)

    def mark(self) -> int:
        """Index of the next message (to look only at what arrives later)."""
        with self._lock:
            return len(self.messages)

    def since(self, mark: int) -> list[dict[str, Any]]:
        with self._lock:
            return self.messages[mark:]

    def wait_for(
        self,
        match: Callable[[dict[str, Any]], bool],
        timeout: float = 15.0,
        after: int = 0,
    ) -> dict[str, Any]:
        """The first message (from index ``after``) that ``match`` accepts."""
        deadline = time.monotonic() + timeout
        while True:
            for message in self.since(after):
                if match(message):
                    return message
            if time.monotonic() > deadline:
                raise AssertionError(f"no matching message within {timeout} s")
            time.sleep(0.05)

    def wait_for_value(
        self, uuid: str, value: Any, after: int = 0, timeout: float = 15.0
    ) -> dict[str, Any]:
        """The first update (from index ``after``) that sets ``uuid`` to exactly
        ``value`` and nothing else."""
        return self.wait_for(
            lambda m: m.get("uuid") == uuid and m.get("updates") == {"value": value},
            timeout,
            after,
        )

    def element(self, label: str, kind: str | None = None) -> dict[str, Any]:
        """The creation message of the GUI element labelled ``label``."""
        return self.wait_for(
            lambda m: (
                m.get("type", "").startswith("Gui")
                and m.get("type", "").endswith("Message")
                and isinstance(m.get("props"), dict)
                and m["props"].get("label") == label
                and (kind is None or m["type"] == kind)
            )
        )

    def uuid(self, label: str, kind: str | None = None) -> str:
        return str(self.element(label, kind)["uuid"])

    def value_of(self, uuid: str) -> Any:
        """The element's value as this client knows it: its creation value, then
        every value update received for it, in order."""
        value: Any = None
        for message in self.snapshot():
            if message.get("uuid") != uuid:
                continue
            if "value" in message and message.get("type") != "GuiUpdateMessage":
                value = message["value"]
            elif message.get("type") == "GuiUpdateMessage":
                value = message["updates"].get("value", value)
        return value

    def updates_of(self, uuid: str, after: int = 0) -> list[dict[str, Any]]:
        """The ``updates`` of every GuiUpdateMessage for ``uuid`` since ``after``."""
        return [
            m["updates"]
            for m in self.since(after)
            if m.get("type") == "GuiUpdateMessage" and m.get("uuid") == uuid
        ]

    def notices(self, after: int = 0) -> list[dict[str, Any]]:
        """The notifications shown to this client since ``after`` (their props)."""
        return [
            m["props"]
            for m in self.since(after)
            if m.get("type") == "NotificationShowMessage"
        ]
