"""The simulation in its own process: what ``python -m server`` runs by default.

In one process, the simulation thread, viser's websocket thread and the HTTP
server share one GIL. Measured on the 2-core machine with 20 viewers and 50 API
requests/s: the server used 0.89–0.9 of a core and the simulation fell to 0.7–0.8
× real time in places (README, Benchmarks). Here the child process owns the
:class:`~server.sim.loop.Simulation` (MuJoCo, Pinocchio, the controller, its
1 kHz thread) and the parent keeps the views and the API.

:class:`SimulationProcess` is the parent's implementation of
:class:`~server.sim.handle.SimulationHandle`. The parent imports neither MuJoCo nor
Pinocchio: what it draws comes from the child as data
(:class:`~server.sim.values.SceneDescription`).

* Snapshots and controller views flow child → parent over one pipe, at most every
  :data:`FORWARD_PERIOD` and after each command, so a reader sees what its
  command did (the reply follows the snapshot on the same pipe).
* ``run(command)`` pickles the command (a :mod:`server.sim.commands` dataclass),
  runs it in the child's simulation thread, and returns its result or raises its
  exception, as :meth:`Simulation.run` does. At most :data:`MAX_IN_FLIGHT`
  commands are outstanding; one more fails at once with SimulationUnavailable
  (HTTP 503, "busy; retry"): no caller ever blocks behind a full pipe.
* The scene description is sent once per loaded model (its ``version``).
* The GIWC in a view is unpickled once per stance change, so readers may key
  caches on its identity, as with the in-process controller.
* A reply's value travels pickled on its own, so one the parent cannot unpickle
  fails that command (:class:`~server.core.errors.CommandError`) and nothing else; an
  exception that would not survive the trip is sent as a CommandError with its
  type and message.
* A child that dies is logged and restarted on the scenario it was running (the
  state is lost: the robot starts over). Commands waiting on it, or sent while the
  new one starts, fail at once with :class:`~server.core.errors.SimulationUnavailable`
  (HTTP 503); the child drops a command whose caller has stopped waiting, so a
  retried request never runs twice.
* ``set_watched(False)`` (no viewer connected) lowers the child's forwarding and
  snapshot rate from 100 Hz to 20 Hz; a restarted child keeps the setting.
* ``suspend()`` / ``resume()`` (an idle lab, server/core/idle.py) stop and restart
  the child's loop and its forwarding; the watchdog does not count the silence of
  a suspended child. A child restarted meanwhile starts suspended.
* The child ignores SIGINT and SIGTERM (a terminal or a service manager signals
  the whole process group): the parent stops it, and it exits by itself when the
  parent's end of the pipe closes, however the parent died.
"""

from __future__ import annotations

import itertools
import logging
import multiprocessing
import pickle
import threading
import time
from concurrent.futures import Future
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any, TypeVar

from server.core.errors import BalanceLabError, CommandError, SimulationUnavailable
from server.scenarios.loading import load_scenario
from server.sim.commands import Command, OneLoadAtATime
from server.sim.process_child import child_main, dumps
from server.sim.values import ControllerView, SceneDescription, StateSnapshot

log = logging.getLogger(__name__)
T = TypeVar("T")

START_TIMEOUT = 120.0
"""Time for a child to import, load its models and publish [s]."""
MAX_RESTARTS = 5
"""Restarts of a dying child before the lab gives up on it."""
STALL_LIMIT = 1.0
"""A started child that reports its simulation thread has not run for this long
[s] (the thread ended while the process lives) is killed and restarted."""
SILENCE_LIMIT = 10.0
"""A started child that sends nothing for this long [s] (it hangs) is killed and
restarted. Longer than STALL_LIMIT: on a loaded machine the parent's reader may
not run for a second or more, and silence alone must not kill a healthy child."""
WATCH_PERIOD = 0.25
"""How often the parent checks its child [s]."""
HEALTHY_PERIOD = 60.0
"""A child that has run this long [s] refills the restart budget."""
MAX_IN_FLIGHT = 8
"""Most commands sent to the child and not yet answered. One more is refused at
once (SimulationUnavailable, HTTP 503) instead of queueing behind them: the child
runs commands one by one, so a deeper queue only makes every caller wait longer
(a scenario load takes seconds) and holds a server thread per caller."""


# --- the parent ------------------------------------------------------------------


class SimulationProcess:
    """The simulation in a child process (a
    :class:`~server.sim.handle.SimulationHandle`).

    ``variant``: the robot model variant, None = the scenario's own.
    """

    def __init__(
        self,
        scenario: str,
        realtime_factor: float = 1.0,
        auto_reset: float | None = None,
        variant: str | None = None,
    ) -> None:
        load_scenario(scenario)  # a bad name fails here, not in the child
        self._settings = (realtime_factor, auto_reset, variant)
        self._scenario = scenario
        self._lock = threading.Lock()  # sends
        self._life = threading.Lock()  # spawning, restarting and stopping
        self._ids = itertools.count()
        self._pending: dict[int, Future] = {}
        self._in_flight = threading.BoundedSemaphore(MAX_IN_FLIGHT)
        self.loads = OneLoadAtATime()
        """One scenario load at a time, from the API and the viewers alike."""
        self._stopping = False
        self._started = False
        self._ready = threading.Event()
        """Set while a child runs and has published (cleared when it dies)."""
        self.restarts = 0
        self._snapshot: StateSnapshot | None = None
        self._view: ControllerView | None = None
        self._scene: SceneDescription | None = None
        self._child_running = False
        self._suspended = False
        self._watched = True
        self._last_running = self._last_message = time.monotonic()
        """When the child last reported its simulation thread running."""
        with self._life:
            self._spawn()
        threading.Thread(target=self._watch, name="sim-watchdog", daemon=True).start()

    # -- the handle --

    @property
    def snapshot(self) -> StateSnapshot:
        assert self._snapshot is not None
        return self._snapshot

    def controller_view(self) -> ControllerView:
        assert self._view is not None
        return self._view

    @property
    def scene_description(self) -> SceneDescription:
        assert self._scene is not None
        return self._scene

    @property
    def running(self) -> bool:
        return self._ready.is_set() and self._proc.is_alive() and self._child_running

    @property
    def ready(self) -> bool:
        """A child is up and answering (False while one is being restarted)."""
        return self._ready.is_set()

    @property
    def pid(self) -> int | None:
        """The child's process id."""
        return self._proc.pid

    def run(self, command: Command[T], timeout: float = 5.0) -> T:
        """Run ``command`` in the child's simulation thread; its result. A second
        scenario load while one runs is refused at once (LoadInProgress)."""
        with self.loads.guard(command):
            return self._run(command, timeout)

    def _run(self, command: Command[T], timeout: float) -> T:
        if not self._ready.is_set():
            raise SimulationUnavailable("the simulation process is restarting; retry")
        payload = dumps(command)
        if not self._in_flight.acquire(blocking=False):
            raise SimulationUnavailable(
                f"the simulation is busy: {MAX_IN_FLIGHT} commands are already "
                f"waiting for it; {type(command).__name__} was not run; retry"
            )
        future: Future = Future()
        ident = next(self._ids)
        self._pending[ident] = future
        try:
            deadline = time.monotonic() + timeout
            self._send(("call", ident, payload, timeout, deadline))
            return future.result(timeout + 1.0)
        finally:
            self._pending.pop(ident, None)
            self._in_flight.release()

    def start(self) -> None:
        self._last_running = self._last_message = time.monotonic()
        self._started = True
        self._send(("start",))

    @property
    def suspended(self) -> bool:
        """The child neither steps nor publishes (:meth:`suspend`)."""
        return self._suspended

    def suspend(self) -> None:
        """Stop the child's loop and its state forwarding until :meth:`resume`."""
        self._suspended = True
        self._send(("suspend",))

    def set_watched(self, watched: bool) -> None:
        """Tell the child whether a viewer watches (its forwarding rate)."""
        self._watched = bool(watched)
        self._send(("watch", self._watched))

    def resume(self) -> None:
        """Let the child go on from where it stopped."""
        self._last_running = self._last_message = time.monotonic()
        self._suspended = False
        self._send(("resume",))

    def stop(self, timeout: float = 5.0) -> None:
        self._stopping = True  # a restart under way gives up (see _spawn)
        with self._life:
            try:
                self._send(("stop",))
            except SimulationUnavailable:
                pass
            self._proc.join(timeout)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(1.0)

    # -- internals --

    def _send(self, message: tuple) -> None:
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        with self._lock:
            try:
                self._conn.send_bytes(data)
            except (OSError, EOFError, ValueError) as exc:
                raise SimulationUnavailable(
                    f"the simulation process is down ({exc}); retry"
                ) from None

    def _spawn(self) -> None:
        """Start a child and wait for its first state (caller holds ``_life``)."""
        ctx = multiprocessing.get_context("spawn")
        parent, child = ctx.Pipe()
        rtf, auto_reset, variant = self._settings
        snap = self._snapshot
        scenario = self._scenario
        if snap is not None:  # a restart keeps the pacing and the scenario
            rtf, scenario = snap.target_realtime_factor, snap.scenario
            variant = snap.variant
        first = threading.Event()
        proc = ctx.Process(
            target=child_main,
            args=(
                child,
                scenario,
                variant,
                rtf,
                auto_reset,
                logging.getLogger().getEffectiveLevel(),
                self._watched,
            ),
            name="simulation",
            daemon=True,
        )
        with self._lock:
            self._conn, self._proc = parent, proc
        proc.start()
        child.close()
        threading.Thread(
            target=self._read, args=(parent, first), name="sim-reader", daemon=True
        ).start()
        self._await_first(proc, first)
        if self._started:
            self._send(("start",))
        if self._suspended:
            self._send(("suspend",))
        self._last_running = self._last_message = self._spawned_at = time.monotonic()
        self._ready.set()

    def _await_first(self, proc: Any, first: threading.Event) -> None:
        deadline = time.monotonic() + START_TIMEOUT
        while not first.wait(0.1):
            if self._stopping or not proc.is_alive() or time.monotonic() > deadline:
                code = proc.exitcode
                proc.kill()
                proc.join(1.0)
                raise BalanceLabError(
                    "stopping"
                    if self._stopping
                    else f"the simulation process did not start (exit code {code})"
                )

    def _read(self, conn: Connection, first: threading.Event) -> None:
        while True:
            try:
                data = conn.recv_bytes()
            except (OSError, EOFError):
                break
            try:
                self._dispatch(pickle.loads(data), first)
            except Exception:  # one bad message must not end the reader
                log.exception("a message from the simulation process was unreadable")
        self._ready.clear()
        self._child_running = False
        for future in list(self._pending.values()):
            if not future.done():
                future.set_exception(
                    SimulationUnavailable("the simulation process stopped; retry")
                )
        if not self._stopping and first.is_set():
            self._restart()

    def _dispatch(self, message: tuple, first: threading.Event) -> None:
        if message[0] == "state":
            _, snap, view, scene, running = message
            if view is not None:
                if isinstance(view.giwc, str):  # SAME_GIWC: keep our object
                    previous = self._view.giwc if self._view is not None else None
                    view = replace(view, giwc=previous)
                self._view = view
            if scene is not None:
                # a restarted child counts from 0 again: keep versions increasing
                old = self._scene.version + 1 if self._scene is not None else 0
                self._scene = replace(scene, version=max(scene.version, old))
            self._snapshot = snap
            self._child_running = running
            self._last_message = time.monotonic()
            if running:
                self._last_running = self._last_message
            first.set()
            return
        _, ident, ok, data = message
        future = self._pending.get(ident)
        if future is None or future.done():
            return
        try:
            value = pickle.loads(data)
        except Exception as exc:
            future.set_exception(CommandError(f"unreadable reply: {exc!r:.200}"))
            return
        if ok:
            future.set_result(value)
        else:
            future.set_exception(value)

    @property
    def given_up(self) -> bool:
        """The restart budget is spent and no child runs: the lab is dead (the
        command line exits non-zero so a supervisor restarts the whole server)."""
        return self.restarts >= MAX_RESTARTS and not self._proc.is_alive()

    def _watch(self) -> None:
        """Kill a child whose simulation thread stopped (its process alive); the
        reader then restarts it like any dead child."""
        while not self._stopping:
            time.sleep(WATCH_PERIOD)
            now = time.monotonic()
            if (
                self.restarts
                and self.running
                and now - self._spawned_at > HEALTHY_PERIOD
            ):
                log.info(
                    "the simulation ran %.0f s: restart budget refilled",
                    now - self._spawned_at,
                )
                self.restarts = 0
            # the child says its thread has not run (it ended), or says nothing
            ended = (
                self._last_message > self._last_running
                and now - self._last_running > STALL_LIMIT
            )
            silent = now - self._last_message > SILENCE_LIMIT
            if self._suspended:  # a suspended child is silent on purpose
                continue
            if self._started and self._ready.is_set() and (ended or silent):
                log.error(
                    "the simulation thread has not run for %.1f s (%s): restarting it",
                    now - self._last_running,
                    "it ended" if ended else "the process is silent",
                )
                self._last_running = self._last_message = time.monotonic()  # once
                self._proc.kill()

    def _restart(self) -> None:
        with self._life:
            if self._stopping:
                return
            code = self._proc.exitcode
            self._proc.join(1.0)
            if self.restarts >= MAX_RESTARTS:
                log.error(
                    "simulation process died (exit code %s); %d restarts, giving up",
                    code,
                    self.restarts,
                )
                return
            self.restarts += 1
            scenario = self._snapshot.scenario if self._snapshot else self._scenario
            log.error(
                "simulation process died (exit code %s); restarting it on '%s'",
                code,
                scenario,
            )
            try:
                self._spawn()
            except Exception:
                log.exception("restarting the simulation process failed")
