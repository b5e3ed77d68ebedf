"""The equilibrium analyses run here: a few worker processes, each request with a
time limit, and a short queue in front of them.

An analysis is CPU-bound (qhull, cdd, scipy) and its cost depends on the stance:
milliseconds for two feet, over a minute for eight contacts with a force cap
(server/api/analysis.py has the table). In the server's process it would hold
the GIL of the API and the 3-D view for that long; here it runs in a worker
process of its own, at a lower priority (``nice`` +:data:`WORKER_NICE`), so the
simulation, the view and ``/api/health`` keep their CPU.

* **Workers**: :data:`DEFAULT_WORKERS` processes (``LAB_ANALYSIS_WORKERS``),
  started in the background when the server starts (:meth:`AnalysisPool.prestart`;
  1–5 s each to import numpy, scipy and cdd, ≈ 100 MiB each) and kept; an app
  that is not served (a test client) starts them on first use. Each is named
  ``lab-analysis`` in ``ps`` and ``top`` (its ``comm``).
* **Time limit**: a request that runs longer than :data:`DEFAULT_TIMEOUT` seconds
  (``LAB_ANALYSIS_TIMEOUT``, wall time in the worker, not counting its start) is
  answered 504 (not 422: finishing in time depends on the machine's load, so it is
  the server's limit rather than an invalid request; not 503: the same stance
  sent again would not finish either) and its worker is killed (SIGKILL), which
  releases the CPU at
  once; the next request starts a new one (not before: a lab flooded with heavy
  requests does not also pay for restarts nobody asked for).
* **Queue**: at most :data:`DEFAULT_QUEUE` requests (``LAB_ANALYSIS_QUEUE``) wait
  for a busy worker; one more is refused at once (429, with ``Retry-After`` the
  seconds until the first running request must end) instead of piling up
  threads and memory in the server.

Public API: :class:`AnalysisPool`, :class:`PoolBusy`, :class:`AnalysisTimeout`,
:class:`WorkerFailed`, :func:`pool_settings`.
"""

from __future__ import annotations

import importlib
import itertools
import logging
import math
import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from server.core.errors import BalanceLabError

log = logging.getLogger(__name__)

DEFAULT_WORKERS = 1
"""Worker processes: one, so that on the 2-core machine a running analysis leaves
the other core to the simulation, the view and the API."""
DEFAULT_QUEUE = 1
"""Requests that may wait for a busy worker; one more is answered 429."""
DEFAULT_TIMEOUT = 10.0
"""Longest analysis [s]; the largest accepted stance takes ≈ 0.4 s of CPU."""
WORKER_NICE = 10
"""Niceness added in a worker: the simulation's process keeps its share of the CPU."""
START_TIMEOUT = 60.0
"""Time for a worker to import its libraries and say it is ready [s]."""
WORKER_NAME = "lab-analysis"
"""A worker's process name (``comm``), as ``ps`` and ``top`` show it."""

_LIMITS = {
    "LAB_ANALYSIS_WORKERS": (1, 8),
    "LAB_ANALYSIS_QUEUE": (0, 16),
    "LAB_ANALYSIS_TIMEOUT": (0.1, 600.0),
}


class PoolBusy(BalanceLabError):
    """Every worker is busy and the queue is full (HTTP 429)."""

    def __init__(self, message: str, retry_after: int) -> None:
        super().__init__(message)
        self.retry_after = retry_after


class AnalysisTimeout(BalanceLabError):
    """The analysis ran out of time; its worker was killed (HTTP 504)."""


class WorkerFailed(BalanceLabError):
    """A worker died or could not start (HTTP 500: the server's fault)."""


def pool_settings(environ: dict[str, str] | None = None) -> tuple[int, int, float]:
    """(workers, queue, timeout) from ``LAB_ANALYSIS_*`` (defaults above); a bad
    value raises :class:`BalanceLabError` naming the valid range."""
    env = os.environ if environ is None else environ
    values = []
    defaults = (DEFAULT_WORKERS, DEFAULT_QUEUE, DEFAULT_TIMEOUT)
    for (name, (low, high)), default in zip(_LIMITS.items(), defaults, strict=True):
        text = env.get(name)
        kind = float if isinstance(default, float) else int
        if text is None or text == "":
            values.append(default)
            continue
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not (low <= value <= high) or not math.isfinite(value):
            raise BalanceLabError(f"{name} must be in [{low}, {high}], got {text!r}")
        values.append(value)
    workers, waiting, timeout = values
    return int(workers), int(waiting), float(timeout)


def _resolve(target: str) -> Callable[[Any], Any]:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def _worker_main(conn: Connection, target: str) -> None:
    """A worker: one thread of BLAS, a lower priority, then requests until EOF."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        os.nice(WORKER_NICE)
        with open("/proc/self/comm", "w") as comm:
            comm.write(WORKER_NAME)
    except OSError:
        pass
    function = _resolve(target)  # the heavy imports happen here
    conn.send(("ready", os.getpid()))
    while True:
        try:
            request = conn.recv()
        except (EOFError, OSError):
            return
        try:
            reply: tuple[str, Any] = ("ok", function(request))
        except Exception as exc:  # the caller re-raises it
            reply = ("raised", exc)
        try:
            conn.send(reply)
        except (EOFError, OSError):
            return
        except Exception as exc:  # an unpicklable result or exception
            conn.send(("raised", RuntimeError(f"{type(exc).__name__}: {exc}"[:500])))


class _Worker:
    """One worker process and its end of the pipe."""

    def __init__(self, target: str) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=_worker_main, args=(child, target), name=WORKER_NAME, daemon=True
        )
        self.proc.start()
        child.close()
        if not self.conn.poll(START_TIMEOUT):
            self.kill()
            raise WorkerFailed(f"an analysis worker did not start in {START_TIMEOUT} s")
        try:
            self.conn.recv()
        except (EOFError, OSError):
            self.kill()
            raise WorkerFailed(
                f"an analysis worker died while starting (exit code "
                f"{self.proc.exitcode})"
            ) from None

    @property
    def pid(self) -> int | None:
        return self.proc.pid

    def call(self, request: Any, timeout: float) -> tuple[str, Any] | None:
        """The worker's reply, or None when ``timeout`` passed first."""
        self.conn.send(request)
        if not self.conn.poll(timeout):
            return None
        return self.conn.recv()

    def kill(self) -> None:
        self.proc.kill()
        self.proc.join(5.0)
        self.conn.close()


class AnalysisPool:
    """Runs ``target(request)`` in worker processes, each call within ``timeout``.

    ``target``: ``"module:function"``, imported in each worker. :meth:`run`
    returns its result or raises the exception it raised; raises
    :class:`PoolBusy`, :class:`AnalysisTimeout` or :class:`WorkerFailed`.
    """

    def __init__(
        self,
        target: str,
        workers: int = DEFAULT_WORKERS,
        waiting: int = DEFAULT_QUEUE,
        timeout: float = DEFAULT_TIMEOUT,
    ) -> None:
        if workers < 1 or waiting < 0 or not timeout > 0:
            raise BalanceLabError("a pool needs ≥ 1 worker, a queue ≥ 0, timeout > 0")
        self.target = target
        self.workers, self.waiting, self.timeout = workers, waiting, timeout
        self._admitted = threading.BoundedSemaphore(workers + waiting)
        self._idle: queue.Queue[_Worker | None] = queue.Queue()
        for _ in range(workers):
            self._idle.put(None)  # an empty slot: a worker starts on first use
        self._lock = threading.Lock()
        self._deadlines: dict[int, float] = {}
        self._ids = itertools.count()
        self._live: dict[int, _Worker] = {}
        self.timeouts = 0
        """Requests stopped at their time limit since the pool started."""
        self.refused = 0
        """Requests answered 429 since the pool started."""
        self._closed = False

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers alive now."""
        with self._lock:
            return [w.pid for w in self._live.values() if w.pid is not None]

    def _retry_after(self) -> int:
        now = time.monotonic()
        with self._lock:
            soonest = min(self._deadlines.values(), default=now + 1.0)
        return max(1, math.ceil(soonest - now))

    def run(self, request: Any) -> Any:
        """``target(request)`` in a worker (blocks while it runs or waits)."""
        if not self._admitted.acquire(blocking=False):
            with self._lock:
                self.refused += 1
            raise PoolBusy(
                f"all {self.workers} analysis worker(s) are busy and "
                f"{self.waiting} request(s) already wait; retry later",
                self._retry_after(),
            )
        try:
            return self._run_admitted(request)
        finally:
            self._admitted.release()

    def _run_admitted(self, request: Any) -> Any:
        try:  # a running request ends within its timeout: this wait is bounded
            slot = self._idle.get(timeout=self.timeout * (1 + self.waiting) + 30.0)
        except queue.Empty:
            raise AnalysisTimeout("no analysis worker became free; retry") from None
        worker: _Worker | None = None
        ident = next(self._ids)
        try:
            worker = slot if slot is not None else self._start(ident)
            with self._lock:
                self._deadlines[ident] = time.monotonic() + self.timeout
            try:
                reply = worker.call(request, self.timeout)
            except (EOFError, OSError) as exc:
                self._drop(worker)
                worker = None
                raise WorkerFailed(f"the analysis worker died ({exc!r})") from None
            if reply is None:
                self._drop(worker)
                worker = None
                with self._lock:
                    self.timeouts += 1
                raise AnalysisTimeout(
                    f"the analysis took longer than {self.timeout:g} s and was "
                    "stopped (its worker was killed); a stance with fewer contacts "
                    "with max_normal_force, or method 'fast', is cheaper"
                )
            kind, value = reply
            if kind == "raised":
                raise value
            return value
        finally:
            with self._lock:
                self._deadlines.pop(ident, None)
            self._idle.put(worker)

    def prestart(self) -> None:
        """Start the workers now, in the background (the server is starting), so
        that the first analysis does not wait for their imports."""

        def fill() -> None:
            for _ in range(self.workers):
                try:
                    slot = self._idle.get_nowait()
                except queue.Empty:  # requests hold them all: they start their own
                    return
                if slot is None:
                    try:
                        slot = self._start(-1)
                    except WorkerFailed as exc:
                        if not self._closed:  # else: the server is stopping
                            log.error("%s", exc)
                self._idle.put(slot)

        threading.Thread(target=fill, name="analysis-prestart", daemon=True).start()

    def _start(self, ident: int) -> _Worker:
        worker = _Worker(self.target)
        with self._lock:
            closed = self._closed
            if not closed:
                self._live[id(worker)] = worker
        if closed:  # closed while it started: it must not outlive the pool
            worker.kill()
            raise WorkerFailed("the analysis pool is closed")
        log.info("analysis worker %s started (pid %s)", ident, worker.pid)
        return worker

    def _drop(self, worker: _Worker) -> None:
        log.warning("analysis worker pid %s killed (timeout or death)", worker.pid)
        with self._lock:
            self._live.pop(id(worker), None)
        worker.kill()

    def close(self) -> None:
        """Kill every worker (the server is stopping)."""
        with self._lock:
            self._closed = True
            workers = list(self._live.values())
            self._live.clear()
        for worker in workers:
            worker.kill()
