"""Rate limits for log records that clients can cause at will.

A client can make the servers log: a websocket that sends one garbage byte makes
the websocket library log "connection handler failed" with a traceback (about
460 bytes a frame, measured: 140 MB an hour from one script). :class:`RateLimit`
is a logging filter that lets through at most ``burst`` records of a logger per
``period`` seconds and then one summary of how many it dropped, so the log stays
readable and the disk stays free however a client behaves.

Public API: :class:`RateLimit`, :func:`limit_client_caused_logs`.
"""

from __future__ import annotations

import logging
import threading
import time

CLIENT_CAUSED = (
    "websockets",
    "websockets.server",
    "websockets.asyncio.server",
    "server.view.origin_check",
)
"""Loggers whose records a remote client can cause (bad frames, bad handshakes,
refused upgrades)."""


class RateLimit(logging.Filter):
    """At most ``burst`` records per ``period`` [s]; then a count of the dropped."""

    def __init__(self, burst: int = 5, period: float = 60.0) -> None:
        super().__init__()
        self.burst, self.period = burst, period
        self._lock = threading.Lock()
        self._window_start = -float("inf")
        self._passed = 0
        self.dropped = 0
        """Records dropped in the current window (reported when it ends)."""

    def filter(self, record: logging.LogRecord) -> bool:
        now = time.monotonic()
        with self._lock:
            if now - self._window_start >= self.period:
                if self.dropped:
                    record.msg = (
                        f"[{self.dropped} similar records dropped in the last "
                        f"{self.period:.0f} s] {record.msg}"
                    )
                self._window_start, self._passed, self.dropped = now, 0, 0
            if self._passed < self.burst:
                self._passed += 1
                return True
            self.dropped += 1
            return False


def limit_client_caused_logs(burst: int = 5, period: float = 60.0) -> None:
    """Rate-limit the loggers of :data:`CLIENT_CAUSED` (each its own limit)."""
    for name in CLIENT_CAUSED:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RateLimit) for f in logger.filters):
            logger.addFilter(RateLimit(burst, period))
