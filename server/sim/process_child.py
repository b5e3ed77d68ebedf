"""The child's side of the simulation process (server/sim/process.py): builds the
simulation, forwards its state, runs the commands the parent sends."""

from __future__ import annotations

import logging
import pickle
import signal
import threading
import time
from dataclasses import replace
from multiprocessing.connection import Connection
from typing import Any

from server.core.errors import CommandError, SimulationUnavailable
from server.scenarios.loading import load_scenario
from server.sim.commands import Command

log = logging.getLogger("server.sim.process")

FORWARD_PERIOD = 0.01
"""The child forwards the newest snapshot at most this often [s] (100 Hz: the view
streams at ≤ 30 Hz; API clients poll at ≤ 50 Hz), and no faster than the loop
publishes (every 50 ms while no viewer watches: :meth:`_Child.watch`)."""
HEARTBEAT = 0.2
"""The state is sent at least this often [s], changed or not (paused): the parent
restarts a child it has not heard running from for a second."""
SAME_GIWC = "same"
"""Sent in place of a view's GIWC that the parent already has (same object)."""


def dumps(value: object) -> bytes:
    return pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling both ways, else a CommandError saying it."""
    try:
        pickle.loads(dumps(exc))
        return exc
    except Exception:
        return CommandError(f"{type(exc).__name__}: {exc}"[:500])


class _Child:
    """The child's side of the pipe: forwards the simulation's state, runs
    commands. One lock covers every send, from reading the state to writing it,
    and a command's "its state, then its reply": the pipe never carries an older
    snapshot after a newer one, nor a reply before the state it made."""

    def __init__(self, conn: Connection, sim: Any) -> None:
        self.conn, self.sim = conn, sim
        self.lock = threading.RLock()
        self.stop = threading.Event()
        self.awake = threading.Event()
        """Cleared while the simulation is suspended: nothing is forwarded."""
        self.awake.set()
        self.period = FORWARD_PERIOD
        """Seconds between forwarded snapshots (:meth:`watch`)."""
        self.sent: dict[str, Any] = {"snap": None, "key": None, "giwc": None}
        self.scene_version = -1
        self.last_sent = 0.0

    def forward(self) -> None:
        """Send the newest snapshot (and the view and scene when they changed)."""
        sim, sent = self.sim, self.sent
        with self.lock:
            snap = sim.snapshot
            view = sim.controller_view()
            key = view.key()
            changed = key != sent["key"] or view.giwc is not sent["giwc"]
            scene = None
            if sim.scene_version != self.scene_version:
                scene = sim.scene_description
                self.scene_version = scene.version
            quiet = time.monotonic() - self.last_sent < HEARTBEAT
            if snap is sent["snap"] and not changed and scene is None and quiet:
                return
            out = None
            if changed:  # the GIWC itself only when it is a new one
                out = (
                    view
                    if view.giwc is not sent["giwc"]
                    else replace(view, giwc=SAME_GIWC)
                )
            sent.update(snap=snap, key=key, giwc=view.giwc)
            self.conn.send_bytes(dumps(("state", snap, out, scene, sim.running)))
            self.last_sent = time.monotonic()

    def watch(self, watched: bool) -> None:
        """A viewer watches (or none does): the loop's publishing rate
        (:meth:`Simulation.set_watched`), capped at the forwarding rate, which
        follows it. No one in this process reads a snapshot but the forwarder and
        the commands (which publish their own), so none is built in between."""
        self.sim.set_watched(watched)
        self.period = max(FORWARD_PERIOD, self.sim.publish_period)
        self.sim.publish_period = self.period

    def forwarder(self) -> None:
        while not self.stop.wait(self.period):
            self.awake.wait()  # suspended: no snapshots, no heartbeats
            try:
                self.forward()
            except (OSError, EOFError):  # the parent is gone
                self.stop.set()
            except Exception:
                log.exception("forwarding the simulation state failed")
                self.stop.wait(1.0)

    def run(self, ident: int, payload: bytes, timeout: float, deadline: float) -> None:
        ok, value = False, None
        if time.monotonic() > deadline:
            value = SimulationUnavailable("the command waited too long; retry")
        else:
            try:
                command = pickle.loads(payload)
                if not isinstance(command, Command):
                    raise CommandError(f"not a command: {type(command).__name__}")
                value, ok = self.sim.run(command, timeout), True
            except Exception as exc:  # the command's own error, for the caller
                value = _portable(exc)
        try:
            data = dumps(value)
        except Exception as exc:  # an unpicklable result
            ok, data = False, dumps(CommandError(f"unsendable result: {exc!r:.200}"))
        with self.lock:  # the state the command made, then its answer
            self.sent["snap"] = None
            try:
                self.forward()
            except (OSError, EOFError):
                raise
            except Exception:
                log.exception("forwarding the simulation state failed")
            self.conn.send_bytes(dumps(("reply", ident, ok, data)))

    def serve(self) -> None:
        """Forward the state and run commands until the parent stops us."""
        self.forward()
        threading.Thread(target=self.forwarder, name="forwarder", daemon=True).start()
        try:
            while not self.stop.is_set():
                try:
                    message = pickle.loads(self.conn.recv_bytes())
                except (OSError, EOFError):
                    break
                if message[0] == "stop":
                    break
                if message[0] == "start":
                    self.sim.start()
                    continue
                if message[0] == "watch":  # viewers connected, or none
                    self.watch(bool(message[1]))
                    continue
                if message[0] in ("suspend", "resume"):  # an idle lab
                    self.suspend(message[0] == "suspend")
                    continue
                try:
                    self.run(*message[1:])
                except (OSError, EOFError):
                    break
        finally:
            self.stop.set()
            self.awake.set()
            self.sim.stop()

    def suspend(self, suspended: bool) -> None:
        """Suspend (or resume) the loop and the forwarding of its state."""
        if suspended:
            self.awake.clear()
            self.sim.suspend()
        else:
            self.sim.resume()
            self.awake.set()


PROCESS_NAME = "lab-simulation"
"""The child's process name (``comm``), as ``ps`` and ``top`` show it: beside the
server and its analysis workers (``lab-analysis``) it says which one is which."""


def _name_process(name: str) -> None:
    """Set this process's ``comm`` (Linux; elsewhere nothing happens)."""
    try:
        with open("/proc/self/comm", "w") as comm:
            comm.write(name)
    except OSError:
        pass


def child_main(
    conn: Connection,
    scenario: str,
    variant: str | None,
    realtime_factor: float,
    auto_reset: float | None,
    log_level: int,
    watched: bool = True,
) -> None:
    """The child: build the simulation, forward its state, run commands."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _name_process(PROCESS_NAME)
    logging.basicConfig(
        level=log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    # the heavy imports (MuJoCo, Pinocchio, piqp), in the child only
    from server.robot.model_loading import load_models
    from server.sim.loop import Simulation

    spec = load_scenario(scenario)
    models = load_models(variant or spec.variant, spec.objects)
    sim = Simulation(models, realtime_factor, spec, auto_reset=auto_reset)
    child = _Child(conn, sim)
    child.watch(watched)
    child.serve()
