"""Real websocket viewers of the viser server, run in a separate process.

Each viewer opens viser's websocket with the version subprotocol a browser sends
(``viser-v<version>``), sends the camera message a browser sends first (viser
counts a client as connected after it), receives the scene backlog and then the
live stream, and counts what it gets. It does not render: rendering is the
browser's cost, on the viewer's machine. Running them in their own process keeps
their cost off the lab's GIL.

Used by benchmarks/bench_viewers.py and benchmarks/bench_load.py.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import time
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ViewerStats:
    """What one viewer saw."""

    connected: bool
    messages: int
    """Messages received after ``warmup`` (the live stream)."""
    received_bytes: int
    """Bytes received after ``warmup``."""
    dropped: str | None
    """Why the connection ended before the deadline (None: it lasted)."""


def browser_camera() -> Any:
    """The camera message a browser sends first (viser counts a client as
    connected after it): a 1280×800 view of the robot."""
    from viser._messages import ViewerCameraMessage

    return ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(3.0, -2.5, 2.0),
        fov=0.85,
        near=0.01,
        far=100.0,
        image_height=800,
        image_width=1280,
        look_at=(0.0, 0.0, 0.6),
        up_direction=(0.0, 0.0, 1.0),
    )


def hello() -> bytes:
    """:func:`browser_camera` as the bytes a raw client sends."""
    import msgspec

    return msgspec.msgpack.encode(browser_camera().as_serializable_dict())


def _run(
    port: int | list[int], count: int, seconds: float, warmup: float, out: mp.Queue
) -> None:
    """Child process: ``count`` viewers of each port for ``seconds``; puts a list
    of stats."""
    import viser
    import websockets

    greeting = hello()

    async def viewer(port: int) -> ViewerStats:
        connected, messages, size, dropped = False, 0, 0, None
        start = time.monotonic()
        deadline = start + seconds
        try:
            async with websockets.connect(
                f"ws://127.0.0.1:{port}",
                subprotocols=[f"viser-v{viser.__version__}"],
                max_size=None,
                compression=None,
                open_timeout=30,
            ) as ws:
                await ws.send(greeting)
                connected = True
                while (left := deadline - time.monotonic()) > 0:
                    try:
                        message = await asyncio.wait_for(ws.recv(), timeout=left)
                    except TimeoutError:
                        break
                    if time.monotonic() - start > warmup:  # the backlog is over
                        messages += 1
                        size += len(message)
        except Exception as exc:  # reported, not raised: the parent decides
            dropped = f"{type(exc).__name__}: {exc}"
        return ViewerStats(connected, messages, size, dropped)

    async def run() -> list[ViewerStats]:
        ports = port if isinstance(port, list) else [port]
        return list(
            await asyncio.gather(*(viewer(p) for p in ports for _ in range(count)))
        )

    out.put(asyncio.run(run()))


class ViewerProcess:
    """``count`` viewers of ``ws://127.0.0.1:port`` (of each port of a list) for
    ``seconds`` in a child."""

    def __init__(
        self, port: int | list[int], count: int, seconds: float, warmup: float
    ) -> None:
        ctx = mp.get_context("spawn")
        self._results: mp.Queue = ctx.Queue()
        self.seconds = seconds
        self._proc = ctx.Process(
            target=_run, args=(port, count, seconds, warmup, self._results)
        )

    def start(self) -> None:
        self._proc.start()

    @property
    def pid(self) -> int | None:
        return self._proc.pid

    def results(self, timeout: float = 60.0) -> list[ViewerStats]:
        """Block until the viewers are done; their stats."""
        try:
            stats = self._results.get(timeout=self.seconds + timeout)
        finally:
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.kill()
        return stats
