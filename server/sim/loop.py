"""The simulation thread: the only code that touches MuJoCo data.

Each tick it drains the command queue, runs the controller, steps physics (1 ms),
checks the state, and publishes an immutable :class:`StateSnapshot`. It is one
implementation of :class:`~server.sim.handle.SimulationHandle`: readers hand it
commands (:meth:`Simulation.run`) and read :attr:`Simulation.snapshot`.

The loop composes its parts, each owning its state: the scene
(:class:`~server.sim.scene.Scene`: models, data, geom tables), the guarded
controller and the fault log (server/sim/faults.py), the contact tracker
(server/sim/contacts.py), the scenario script and the end-effector moves
(server/sim/events.py), the robot monitor (server/sim/monitoring.py) and the
external forces (server/sim/external_forces.py).

Pacing against the wall clock: server/sim/pacing.py.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import mujoco

from server.control.balance_controller import BalanceGains
from server.control.config import checked_mode
from server.core.errors import CommandError
from server.robot.model_loading import RobotModels, load_models
from server.scenarios.loading import Scenario, load_scenario
from server.sim.balance_health import CHECK_PERIOD as HEALTH_CHECK_PERIOD
from server.sim.balance_health import BalanceWatch, observe
from server.sim.command_queue import CommandQueue
from server.sim.commands import Command, OneLoadAtATime
from server.sim.contacts import ContactTracker, load_bearing_geoms
from server.sim.events import EndEffectorMoves, ScenarioScript
from server.sim.external_forces import ExternalForce, ForceSet
from server.sim.faults import FaultKind, FaultLog, GuardedController, physics_fault
from server.sim.monitoring import RobotMonitor
from server.sim.pacing import UNWATCHED_BURST, WATCHED_BURST, Pacer, check_factor
from server.sim.publishing import build_snapshot, controller_view
from server.sim.scene import Scene
from server.sim.values import (
    ContactState,
    ControllerView,
    SceneDescription,
    StateSnapshot,
)

log = logging.getLogger("server.sim")
T = TypeVar("T")

FALL_CHECK_PERIOD = 25
"""Ticks between fall checks and contact scans (a fall takes hundreds of ms; each
scans the contacts). The health checks' period is a multiple of it."""
PUBLISH_PERIOD = 0.005
"""Publish at most this often in wall time [s] while a viewer watches (200 Hz: the
3-D view streams at 30 Hz, API clients poll at most ~50 Hz). A snapshot costs
~60 µs, ~185 µs with the candidate potentials of a three-contact stance (measured
warm; 130 µs cold at real time): at every tick it was as much as the controller
itself. Commands still publish the state they made at once."""
UNWATCHED_PUBLISH_PERIOD = 0.05
"""…and this often [s] while no viewer watches (:meth:`Simulation.set_watched`):
API readers then see a state at most 50 ms old (its ``time`` says which), and
every command's answer still carries the state it made."""
SUSPENDED_POLL = 0.25
"""A suspended loop (an idle lab, server/core/idle.py) wakes this often [s] to run
commands that came in anyway; :meth:`Simulation.resume` wakes it at once."""
PARK_TIMEOUT = 1.0
""":meth:`Simulation.suspend` waits at most this long [s] for the loop to stop (a
command under way, e.g. a scenario load, may take that long)."""


def _check_settings(realtime_factor: float, auto_reset: float | None) -> None:
    try:
        check_factor(realtime_factor)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if auto_reset is not None and not (math.isfinite(auto_reset) and auto_reset >= 0):
        raise CommandError(
            f"auto_reset must be a delay >= 0 [s] or None (off), got {auto_reset}"
        )


class Simulation:
    """Owns the scene's MjData, the controller and the loop thread."""

    def __init__(
        self,
        models: RobotModels,
        realtime_factor: float = 1.0,
        scenario: str | Scenario = "standing",
        auto_reset: float | None = None,
    ) -> None:
        _check_settings(realtime_factor, auto_reset)
        self.auto_reset = auto_reset
        """Reset this many simulated seconds after a fall; None = never."""
        self.faults = FaultLog()
        self._commands = CommandQueue()
        self.loads = OneLoadAtATime()
        """One scenario load at a time (as SimulationProcess)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.pacer = Pacer(realtime_factor, wake=self._commands.arrived)
        self.paused = False
        self.suspended = False
        """The loop neither steps nor publishes (an idle lab): see :meth:`suspend`."""
        self._awake = threading.Event()
        self._awake.set()
        self._parked = threading.Event()
        """Set by the loop thread once it sits in the suspended branch."""
        self._last_publish = 0.0
        self.publish_period = PUBLISH_PERIOD
        """Wall time between published snapshots [s] (:meth:`set_watched`)."""
        self.scene_version = 0
        """Incremented whenever a new model is loaded (viewers rebuild meshes)."""
        self._description: SceneDescription | None = None
        self._build(models, scenario)
        self.reset()

    def _build(self, models: RobotModels, scenario: str | Scenario) -> None:
        """Everything that depends on the compiled model (run before reset)."""
        spec = scenario if isinstance(scenario, Scenario) else None
        self.scene = Scene(models, spec)
        s = self.scene
        self.scenario_spec = spec
        self.scenario = spec.name if spec is not None else str(scenario)
        self.models, self.model, self.data = models, s.model, s.data
        self.dt = float(s.model.opt.timestep)
        self.balance_controller = s.controller
        self.guard = GuardedController(s.controller, s.effort_limits, self.faults)
        self.script = ScenarioScript(spec)
        self.moves = EndEffectorMoves(s.controller)
        self.contacts = ContactTracker(
            *(s.data, s.controller, s.robot_geom, s.ee_of_geom),
            load_bearing=load_bearing_geoms(s.model),
            moves=self.moves,
        )
        self.monitor = RobotMonitor(
            *(s.model, s.data, s.feet, tuple(s.controller.ee)),
            *(s.robot_geom, s.foot_geom, s.map.root_qadr),
        )
        # the controller's F/T readings of its interaction end-effectors
        s.controller.compliances.sensor = self.monitor.external_wrench
        s.controller.compliances.dt = self.dt
        self.forces = ForceSet(s.model, s.robot_bodies, s.body_aliases)
        self.watch = BalanceWatch(s.map.joint_names, s.effort_limits)
        # parts of the scene that headless runs and tests read
        self.dynamics, self.map, self.feet = s.dynamics, s.map, s.feet
        self.attachments, self.effort_limits = s.attachments, s.effort_limits
        self._description = None

    # --- the handle (server/sim/handle.py) ---------------------------------------
    @property
    def snapshot(self) -> StateSnapshot:
        """The newest published state (never blocks)."""
        return self._snapshot

    def controller_view(self) -> ControllerView:
        """The balance controller as a value (for readers in other threads)."""
        return controller_view(self.balance_controller, self.contacts.auto)

    @property
    def scene_description(self) -> SceneDescription:
        """What the view draws (built once per loaded model)."""
        description = self._description
        if description is None or description.version != self.scene_version:
            description = self.scene.describe(self.scene_version)
            self._description = description
        return description

    def run(self, command: Command[T], timeout: float = 5.0) -> T:
        """Run ``command`` in the simulation thread; return its result. A second
        scenario load while one runs is refused at once (LoadInProgress)."""
        with self.loads.guard(command):
            return self.submit(command.apply, timeout)

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name="simulation", daemon=True
        )
        self._thread.start()

    def stop(self, timeout: float = 3.0) -> None:
        self._stop.set()
        self._awake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def suspend(self) -> None:
        """Stop stepping and publishing until :meth:`resume` (an idle lab): the
        state stays exactly as it is; simulated time stands still.

        Called from another thread, it returns once the loop has stopped: a tick
        under way when it is called still ends and publishes, and the state and
        time read after this returns are the ones kept (measured: without the
        wait, the time read right after advanced by one more tick)."""
        self._parked.clear()
        self.suspended = True
        self._awake.clear()
        thread = self._thread
        if (
            thread is not None
            and thread.is_alive()
            and thread is not threading.current_thread()
        ):
            self._parked.wait(PARK_TIMEOUT)

    def resume(self) -> None:
        """Go on from the state :meth:`suspend` left, paced from now."""
        self.suspended = False
        self._awake.set()

    def set_watched(self, watched: bool) -> None:
        """Publish at :data:`PUBLISH_PERIOD` and pace in short bursts while a viewer
        watches; else publish at :data:`UNWATCHED_PUBLISH_PERIOD` and pace in long
        bursts (fewer sleeps, less CPU: server/sim/pacing.py)."""
        self.publish_period = PUBLISH_PERIOD if watched else UNWATCHED_PUBLISH_PERIOD
        self.pacer.set_burst(WATCHED_BURST if watched else UNWATCHED_BURST)

    def submit(self, command: Callable[[Simulation], T], timeout: float = 5.0) -> T:
        """Run ``command(sim)`` in the simulation thread; return its result.

        A command validates first and mutates after, so one that raises changes
        nothing. Without a running thread the command runs here and now.
        """
        if not self.running:
            return command(self)
        return self._commands.call(command, timeout)

    # --- what commands do (run in the simulation thread) --------------------------
    def reset(self) -> None:
        """Back to the start pose, at rest, time 0; keeps pause and pacing."""
        s = self.scene
        s.reset_data()
        self.forces.clear(s.data)
        ctrl = self.balance_controller
        spec = self.scenario_spec
        if spec is not None:
            ctrl.mode = spec.mode  # type: ignore[assignment]
            ctrl.gains = BalanceGains().updated(spec.gains)
            ctrl.actuation_aware = spec.actuation_aware
        ctrl.reset(s.q0, s.initial_balancing, s.initial_interacting)
        self.moves.reset()
        self.contacts.reset()
        if spec is not None:
            self.contacts.auto = spec.auto_contacts
        self.script.reset()
        self.monitor.reset(start_height=float(s.q0[2]))
        self.guard.reset()
        self.watch.reset()
        self.step_count = 0
        s.tau[:] = 0.0
        self._reanchor()
        self._publish()

    @property
    def target_rtf(self) -> float:
        return self.pacer.target

    @property
    def fall_reason(self) -> str | None:
        return self.monitor.fall_reason

    @property
    def controller_fault(self) -> str | None:
        return self.guard.fault

    @property
    def event_log(self) -> list[str]:
        return self.script.log

    def set_paused(self, paused: bool) -> None:
        self.paused = bool(paused)
        self._reanchor()
        self._publish()

    def set_realtime_factor(self, factor: float) -> None:
        try:
            self.pacer.set_target(check_factor(factor), self.data.time)
        except ValueError as exc:
            raise CommandError(str(exc)) from None

    def configure_controller(
        self,
        mode: str | None,
        gains: dict[str, float],
        actuation_aware: bool | None = None,
        auto_contacts: bool | None = None,
    ) -> None:
        """Mode, gains, the actuation-aware sets and/or the automatic contact
        choice; all validated before any changes (a refused set change restores
        the old sets)."""
        ctrl = self.balance_controller
        if gains:
            ctrl.gains.updated(gains)  # raises, changing nothing, if invalid
        if mode is not None:
            checked_mode(mode)
        if actuation_aware is not None:
            ctrl.set_actuation_aware(actuation_aware)  # restores itself if refused
        if mode is not None:
            ctrl.set_mode(mode)
        if gains:
            ctrl.set_gains(gains)
        if auto_contacts is not None:
            self.contacts.auto = bool(auto_contacts)

    def add_force(
        self,
        body: str,
        force: object,
        point: object | None = None,
        duration: float | None = None,
        source: str = "api",
        replaces: Sequence[str] = (),
        ramp: float = 0.0,
    ) -> ExternalForce:
        """Validate and add an external force (server/sim/external_forces.py)."""
        return self.forces.add(
            body, force, point, duration, self.data.time, source, replaces, ramp
        )

    def add_forces(self, requests: Sequence[tuple]) -> None:
        """Several (body, force, point, duration, source, replaces) at once, all
        validated before any is added."""
        self.forces.add_many(requests, self.data.time)

    def clear_forces(self, source: str | None = None) -> None:
        self.forces.clear(self.data, source)

    def move_end_effector(self, name: str, target: object, duration: float) -> None:
        """Move an interaction end-effector's compliance target (world, [m])."""
        self.moves.move(name, target, duration, self.data.time)

    def contact_state(self) -> ContactState:
        """What GET /api/contacts reports."""
        com_xy = self.scene.dynamics.com[:2].copy()
        return self.contacts.contact_state(self.step_count, com_xy)

    def start_contact_switch(self, configuration: Sequence[str]) -> dict[str, Any]:
        """Validate and start Algorithm 1 towards ``configuration``."""
        return self.contacts.start_switch(configuration, self.step_count, self.dt)

    def attach_object(self, name: str, holders: Sequence[str]) -> None:
        """Weld object ``name`` to exactly ``holders`` ([] releases it)."""
        self.scene.attachments.attach(self.data, name, holders)

    def load(self, models: RobotModels, scenario: Scenario) -> None:
        """Replace the scene (robot variant, objects) and scenario; then reset."""
        self._build(models, scenario)
        self.scene_version += 1
        self.reset()

    def load_scenario(self, name: str) -> None:
        """Load scenario ``name`` (a file stem of scenarios/): its models and
        events, then reset."""
        scenario = load_scenario(name)
        self.load(load_models(scenario.variant, scenario.objects), scenario)

    def measured_state(self) -> tuple[Any, Any]:
        """Copies of the last tick's (q, v) in Pinocchio's coordinates."""
        return self.scene.q.copy(), self.scene.v.copy()

    def step(self, n: int = 1) -> None:
        """Advance n ticks synchronously (tests, headless runs; not while running)."""
        for _ in range(n):
            self._tick(publish=False)
        self._publish()

    # --- the loop ---------------------------------------------------------------
    def _run(self) -> None:
        log.info(
            "Simulation thread started (target real-time factor %.2f)", self.target_rtf
        )
        self._reanchor()
        while not self._stop.is_set():
            try:
                self._iteration()
            except Exception as exc:  # nothing may kill the simulation thread
                self._fault("loop", f"{type(exc).__name__}: {exc}", exc)
                self._reset_after_fault()
                time.sleep(0.001)  # a fault every iteration must not spin a core
        self._drain_commands()
        log.info("Simulation thread stopped at t = %.3f s", self.data.time)

    def _iteration(self) -> None:
        """Commands, then pacing, then a tick (unless paused or a burst ahead)."""
        if self.suspended:  # idle: wake for commands now and then, else sleep
            self._parked.set()
            self._awake.wait(SUSPENDED_POLL)
            self._drain_commands()
            self._reanchor()  # the wall clock ran on: pace from here
            return
        self._drain_commands()
        if self.paused:
            self.pacer.measure(self.data.time)
            self._commands.arrived.wait(0.005)  # a command ends the wait
            return
        if self.pacer.pace(self.data.time):
            return  # a burst ahead: slept (a command may end it early), no tick
        self._tick()

    def _drain_commands(self) -> None:
        # the caller reads the state its command made: publish before answering
        self._commands.drain(self, self._publish)

    def _tick(self, publish: bool = True) -> None:
        s = self.scene
        m, d = s.model, s.data
        self.script.run_due(self, d.time)
        self.contacts.advance(self.step_count, self.dt)
        self.moves.advance(d.time)
        s.read_state()
        if self.step_count % FALL_CHECK_PERIOD == 0 and (
            (gains := self.balance_controller.gains).measured_interaction
            or gains.arm_yield_force
        ):
            # which interaction end-effectors touch the environment (neither
            # option acts on them); the scan is skipped while both are off
            self.balance_controller.compliances.touching = frozenset(
                self.contacts.in_contact(self.step_count)
            )
        self.guard.torques(s.q, s.v, s.tau, d.time)
        s.write_torques()
        self.forces.apply(d)
        mujoco.mj_step(m, d)
        self.step_count += 1
        fault = physics_fault(s.warnings, d)
        if fault is not None:
            self._fault("physics", fault)
            self._reset_after_fault()
            return
        if self.step_count % FALL_CHECK_PERIOD == 0:
            if self._check_fall():
                return
            # after a fall, what gave way stays as it was
            fallen = self.monitor.fall_reason is not None
            if not fallen and self.step_count % HEALTH_CHECK_PERIOD == 0:
                self._check_health()
        if publish and time.monotonic() - self._last_publish >= self.publish_period:
            self._publish()

    def _check_fall(self) -> bool:
        """Check for a fall; True if it led to an auto-reset."""
        reason = self.monitor.check_fall()
        if reason is not None:
            self._fault("fall", reason)
        monitor, d = self.monitor, self.data
        if (
            monitor.fall_reason is not None
            and self.auto_reset is not None
            and d.time - monitor.fall_time >= self.auto_reset
        ):
            log.info(
                "Auto-reset %.1f s after the fall (%s)",
                self.auto_reset,
                monitor.fall_reason,
            )
            self.reset()
            return True
        return False

    def _check_health(self) -> None:
        """What is about to give way (server/sim/balance_health.py)."""
        observe(self.watch, self)

    def _fault(
        self, kind: FaultKind, message: str, exc: BaseException | None = None
    ) -> None:
        self.faults.record(kind, message, float(self.data.time), exc)

    def _reset_after_fault(self) -> None:
        """Reset to the start pose; the fault stays in ``last_fault``."""
        try:
            self.reset()
        except Exception as exc:  # a broken reset must not kill the thread either
            self._fault("loop", f"reset failed: {exc}", exc)
            self.paused = True

    def _reanchor(self) -> None:
        self.pacer.reanchor(self.data.time)

    # --- publishing ---------------------------------------------------------------
    def _publish(self) -> None:
        self._snapshot = build_snapshot(self)
        self._last_publish = self._snapshot.wall_time
