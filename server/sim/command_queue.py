"""Commands into the simulation thread: callers wait for a future, the loop drains
the queue between two ticks."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

T = TypeVar("T")


class CommandQueue:
    """Functions of the simulation, queued by other threads, run by its own."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[tuple[Callable[[Any], Any], Future]]
        self._queue = queue.SimpleQueue()
        self.arrived = threading.Event()
        """Set when a command is queued, cleared by :meth:`drain`: the loop's pacing
        sleeps on it, so a command does not wait for the sleep to end."""

    def call(self, command: Callable[[Any], T], timeout: float) -> T:
        """Queue ``command`` and wait for its result (or its exception)."""
        future: Future = Future()
        self._queue.put((command, future))
        self.arrived.set()
        return future.result(timeout)

    def drain(self, target: Any, after: Callable[[], None]) -> None:
        """Run every queued command on ``target``; ``after()`` follows each one
        that succeeded, before its caller is answered. A command whose caller
        stopped waiting (cancelled) is dropped."""
        self.arrived.clear()  # before reading: a command queued from here on sets it
        while True:
            try:
                command, future = self._queue.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                result = command(target)
            except Exception as exc:  # handed back to the caller, loop goes on
                future.set_exception(exc)
            else:
                after()
                future.set_result(result)
