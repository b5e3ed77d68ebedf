"""Idle labs cost nothing: a lab that nobody uses for a while suspends itself.

:class:`IdleSuspend` keeps the time of the last *use* of a lab: a viewer connected
to the 3-D view (every check while one is connected counts), or a request to the
API other than ``GET /api/health`` (a proxy's or a supervisor's health check must
not keep a lab awake; it still answers, and says the lab is suspended). After
``after`` seconds without use it calls ``suspend`` (the app stops the simulation
loop, its state forwarding and the view's stream); the next use calls ``resume``
first, before that use goes on, so a request or a viewer finds the lab running,
in the state it was left in.

It knows nothing of what it suspends (plain callbacks), so the API and the view
can report and record use without importing the app that wires it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

DEFAULT_IDLE_SUSPEND = 300.0
"""Seconds without a viewer or a request before a lab suspends (``--idle-suspend``)."""
MAX_CHECK_PERIOD = 1.0
"""The idle check runs at least this often [s] (more often for short limits)."""


class IdleSuspend:
    """Suspends a lab after ``after`` seconds without use; resumes it on use.

    ``suspend()``: stop the lab's periodic work. ``resume(what, slept)``: start it
    again; ``what`` says which use woke it, ``slept`` for how long it slept [s].
    ``viewers()``: how many viewers are connected now (each keeps the lab awake).
    """

    def __init__(
        self,
        after: float,
        suspend: Callable[[], None],
        resume: Callable[[str, float], None],
        viewers: Callable[[], int],
    ) -> None:
        if not after > 0:
            raise ValueError(f"after must be > 0 [s], got {after}")
        self.after = float(after)
        self._suspend, self._resume, self._viewers = suspend, resume, viewers
        self._lock = threading.Lock()
        self._last_use = time.monotonic()
        self._since: float | None = None
        """When the lab was suspended (monotonic), None while it runs."""
        self._reason = ""
        self.last_wake: dict[str, Any] | None = None
        """What woke the lab last: ``by``, ``slept_seconds``, ``at`` (monotonic)."""
        self.suspensions = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def suspended(self) -> bool:
        return self._since is not None

    def use(self, what: str) -> None:
        """Record a use (``what`` names it, e.g. ``GET /api/state``); a suspended
        lab is resumed before this returns."""
        with self._lock:  # never between the idle check and its suspend
            self._last_use = time.monotonic()
            since = self._since
            if since is None:
                return
            slept = self._last_use - since
            try:
                self._resume(what, slept)
            except Exception:  # a lab that cannot resume is no better asleep
                log.exception("resuming the idle lab failed")
            self._since = None
            self.last_wake = {"by": what, "slept_seconds": round(slept, 3)}
            self.last_wake["at"] = time.monotonic()
        log.info("lab resumed by %s after %.1f s suspended", what, slept)

    def status(self) -> dict[str, Any]:
        """What ``GET /api/state`` and ``/api/health`` report about idling."""
        now = time.monotonic()
        since, wake = self._since, self.last_wake
        return {
            "suspended": since is not None,
            "suspended_reason": self._reason if since is not None else None,
            "suspended_seconds": round(now - since, 3) if since is not None else None,
            "idle_suspend_after": self.after,
            "idle_seconds": round(now - self._last_use, 3),
            "last_wake": None
            if wake is None
            else {
                "by": wake["by"],
                "slept_seconds": wake["slept_seconds"],
                "seconds_ago": round(now - wake["at"], 3),
            },
        }

    # -- the check --

    def start(self) -> None:
        self._stop.clear()
        self._last_use = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="idle", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        period = min(MAX_CHECK_PERIOD, self.after / 4)
        while not self._stop.wait(period):
            try:
                self.check()
            except Exception:  # the check must go on
                log.exception("the idle check failed")

    def check(self) -> None:
        """Count a connected viewer as use; suspend after ``after`` s unused."""
        if self._viewers() > 0:
            self.use("a viewer")
            return
        with self._lock:
            idle = time.monotonic() - self._last_use
            if self._since is not None or idle < self.after:
                return
            try:
                self._suspend()
            except Exception:  # e.g. the simulation is restarting: try again later
                log.warning("suspending the idle lab failed", exc_info=True)
                return
            self._since = time.monotonic()
            self._reason = (
                f"no viewer and no API request for {idle:.0f} s "
                f"(--idle-suspend {self.after:g})"
            )
            self.suspensions += 1
        log.info("lab suspended: %s", self._reason)
