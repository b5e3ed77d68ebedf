"""The simulation thread: the only code that touches MuJoCo data.

Each tick it drains the command queue, runs the controller, steps physics (1 ms),
checks the state, and publishes an immutable :class:`StateSnapshot`. Everyone else
talks to it through :meth:`Simulation.submit` (a function run in the simulation
thread between two ticks, its result handed back) and reads
:attr:`Simulation.snapshot`.

Pacing: simulated time advances ``realtime_factor`` times as fast as the wall
clock (0 = as fast as possible). The thread sleeps only when it is ahead by more
than a couple of milliseconds, and forgives lateness larger than 0.1 s instead of
racing to catch up.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, TypeVar

import mujoco
import numpy as np

from server.control.balance_controller import (
    BalanceController,
    BalanceGains,
    EndEffector,
)
from server.control.standing_controller import StandingController
from server.core.errors import CommandError
from server.core.types import FloatArray
from server.robot.dynamics import RobotDynamics
from server.robot.model_loading import RobotModels, start_configuration
from server.robot.state_mapping import StateMap
from server.scenarios.loading import Scenario
from server.sim.contacts import ContactStateMixin
from server.sim.events import ScenarioEventsMixin
from server.sim.external_forces import (
    ExternalForce,
    apply_forces,
    make_force,
    robot_body_names,
)
from server.sim.faults import FaultHandlingMixin
from server.sim.monitoring import RobotMonitoringMixin
from server.sim.objects import ObjectAttachments
from server.sim.values import ControllerView, StateSnapshot, Status, frozen_copy

log = logging.getLogger(__name__)
T = TypeVar("T")

FALL_CHECK_PERIOD = 10
"""Ticks between fall checks (a fall takes hundreds of ms; the check scans contacts)."""
MAX_SLEEP_AHEAD = 0.002
"""Sleep only when this far ahead of the pacing target [s]."""
MAX_LATENESS = 0.1
"""Lateness above this is forgiven (re-anchor the pacing clock) [s]."""
PUBLISH_PERIOD = 0.005
"""Publish at most this often in wall time [s] (200 Hz: the 3-D view streams at
30 Hz, API clients poll at most ~50 Hz). A snapshot costs ~60 µs, ~185 µs with the
candidate potentials of a three-contact stance (measured): at every tick it was as
much as the controller itself. Commands still publish the state they made at once."""
RTF_WINDOW = 0.5
"""Wall-clock window over which the real-time factor is measured [s]."""


class Simulation(
    ContactStateMixin, ScenarioEventsMixin, RobotMonitoringMixin, FaultHandlingMixin
):
    """Owns MjData, the controller and the loop thread."""

    def __init__(
        self,
        models: RobotModels,
        realtime_factor: float = 1.0,
        scenario: str = "standing",
        controller: str = "balance",
        auto_reset: float | None = None,
    ) -> None:
        if not math.isfinite(realtime_factor) or realtime_factor < 0:
            raise CommandError(f"realtime_factor must be >= 0, got {realtime_factor}")
        if auto_reset is not None and not (
            math.isfinite(auto_reset) and auto_reset >= 0
        ):
            raise CommandError(
                f"auto_reset must be a delay >= 0 [s] or None (off), got {auto_reset}"
            )
        self.auto_reset = auto_reset
        """Reset this many simulated seconds after a fall; None = never."""
        self.last_fault: dict[str, Any] | None = None
        """The newest fault (kind, message, time); survives resets (JSON-ready)."""
        self.fault_counts: dict[str, int] = {}
        """Faults per kind since start; replaced, never mutated (snapshots share it)."""
        self.controller_fault: str | None = None
        """Set while the controller fails and safe torques are applied."""
        self._fault_logged = 0.0
        self._fall_time = 0.0
        self._controller_kind = controller
        self._commands: queue.SimpleQueue[
            tuple[Callable[[Simulation], Any], Future]
        ] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.target_rtf = float(realtime_factor)
        self.paused = False
        self.fall_reason: str | None = None
        self._rtf = 0.0
        self._rtf_mark = (time.monotonic(), 0.0)
        self._anchor = (time.monotonic(), 0.0)
        self.step_count = 0
        self._last_publish = 0.0
        self.scene_version = 0
        """Incremented whenever a new model is loaded (viewers rebuild meshes)."""
        self._build(models, scenario)
        self.reset()

    def _build(self, models: RobotModels, scenario: str | Scenario) -> None:
        """Everything that depends on the compiled model (run before reset)."""
        self.scenario_spec: Scenario | None = (
            scenario if isinstance(scenario, Scenario) else None
        )
        self.scenario = scenario.name if isinstance(scenario, Scenario) else scenario
        controller = self._controller_kind
        self.models = models
        self.model = models.mj_model
        self.data = mujoco.MjData(self.model)
        self.map = StateMap(self.model, models.pin_model)
        self.dt = float(self.model.opt.timestep)
        ee_names = tuple(ee.name for ee in models.config.end_effectors)
        self.feet = tuple(
            ee.name for ee in models.config.end_effectors if ee.kind == "foot"
        )
        self.dynamics = RobotDynamics(models.pin_model, ee_names)
        self.effort_limits = self.model.actuator_ctrlrange[
            self.map.mj_actuator, 1
        ].copy()
        self.standing_controller = StandingController(
            self.dynamics, self.map.joint_names, self.feet, self.effort_limits
        )
        self.balance_controller = BalanceController(
            self.dynamics,
            self.map.joint_names,
            [
                EndEffector(ee.name, ee.half_extents, ee.kind)
                for ee in models.config.end_effectors
            ],
            self.effort_limits,
        )
        self.controller: BalanceController | StandingController = (
            self.balance_controller
            if controller == "balance"
            else self.standing_controller
        )
        self.initial_balancing: tuple[str, ...] = self.feet
        hands = tuple(
            ee.name for ee in models.config.end_effectors if ee.kind == "hand"
        )
        self.initial_interacting: tuple[str, ...] = hands
        if self.scenario_spec is not None:
            self.initial_balancing = self.scenario_spec.balancing
            self.initial_interacting = self.scenario_spec.interacting
        base_body = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, models.config.base_link
        )
        self.base_body = base_body
        self.robot_bodies = robot_body_names(self.model, base_body)
        self.forces: list[ExternalForce] = []
        robot_body = np.zeros(self.model.nbody, dtype=bool)
        for name in self.robot_bodies:
            robot_body[
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
            ] = True
        foot_links = {models.config.end_effector(f).link for f in self.feet}
        self._robot_geom = robot_body[self.model.geom_bodyid]
        self._foot_geom = np.array(
            [self.model.body(b).name in foot_links for b in self.model.geom_bodyid]
        )
        self._ee_of_geom: dict[int, str] = {}
        for ee in models.config.end_effectors:
            root = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, ee.link)
            for g in range(self.model.ngeom):
                b = int(self.model.geom_bodyid[g])
                while b > 0 and b != root:
                    b = int(self.model.body_parentid[b])
                if b == root and self._robot_geom[g]:
                    self._ee_of_geom[g] = ee.name
        self._floor_geom = mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_GEOM, "floor"
        )
        self.attachments = ObjectAttachments(self.model, models.objects, hands)
        self.q0 = start_configuration(models.config, models.pin_model)
        if self.scenario_spec is not None:
            pm = models.pin_model
            for joint, angle in self.scenario_spec.posture.items():
                if not pm.existJointName(joint) or joint in ("universe", "root_joint"):
                    raise CommandError(
                        f"posture: unknown joint '{joint}'; "
                        f"valid: {', '.join(self.map.joint_names)}"
                    )
                jid = pm.getJointId(joint)
                lo, hi = (
                    pm.lowerPositionLimit[pm.idx_qs[jid]],
                    pm.upperPositionLimit[pm.idx_qs[jid]],
                )
                if not lo <= angle <= hi:
                    raise CommandError(
                        f"posture: {joint} = {angle} outside its limits "
                        f"[{lo:.3f}, {hi:.3f}]"
                    )
                self.q0[pm.idx_qs[jid]] = angle
        self.body_names = tuple(
            self.model.body(i).name for i in range(self.model.nbody)
        )
        self._foot_ids = {
            foot: (
                mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, foot),
                self.model.sensor(f"{foot}_force").adr[0],
                self.model.sensor(f"{foot}_torque").adr[0],
                self.model.site_bodyid[
                    mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, foot)
                ],
            )
            for foot in self.feet
        }
        self._q = np.zeros(self.map.nq)
        self._v = np.zeros(self.map.nv)
        self._tau = np.zeros(self.map.n_joints)
        self._good_tau = np.zeros(self.map.n_joints)
        self._warnings = self.data.warning.number  # a live view, zeroed on reset

    # --- public, thread-safe ----------------------------------------------------
    @property
    def snapshot(self) -> StateSnapshot:
        """The newest published state (never blocks)."""
        return self._snapshot

    def controller_view(self) -> ControllerView:
        """The balance controller as a value (for readers in other threads)."""
        ctrl = self.balance_controller
        pot = ctrl.potential
        return ControllerView(
            mode=ctrl.mode,
            gains=ctrl.gains,
            k_b=float(ctrl.k_b),
            balancing=tuple(ctrl.balancing),
            interacting=tuple(ctrl.interacting),
            switching=ctrl.switch is not None,
            contacts=tuple(ctrl.contacts),
            giwc=pot.giwc if pot is not None else None,
            mass=float(ctrl.mass),
            active=self.controller is ctrl,
        )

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
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def submit(self, command: Callable[[Simulation], T], timeout: float = 5.0) -> T:
        """Run ``command(sim)`` in the simulation thread; return its result.

        A command validates first and mutates after, so one that raises changes
        nothing. Without a running thread the command runs here and now.
        """
        if not self.running:
            return command(self)
        future: Future = Future()
        self._commands.put((command, future))
        return future.result(timeout)

    # --- commands (run in the simulation thread) -------------------------------
    def reset(self) -> None:
        """Back to the start pose, at rest, time 0; keeps pause and pacing."""
        mujoco.mj_resetData(self.model, self.data)
        self.map.write_mj(self.q0, None, self.data.qpos, self.data.qvel)
        mujoco.mj_forward(self.model, self.data)
        self.forces = []
        self.data.xfrc_applied[:] = 0.0
        self.attachments.reset(self.data)
        if isinstance(self.controller, BalanceController):
            spec = self.scenario_spec
            if spec is not None:
                self.balance_controller.mode = spec.mode  # type: ignore[assignment]
                self.balance_controller.gains = BalanceGains().updated(spec.gains)
            self.controller.reset(
                self.q0, self.initial_balancing, self.initial_interacting
            )
        else:
            self.controller.reset(self.q0)
        self._next_event = 0
        self._moves: dict[str, tuple[FloatArray, FloatArray, float, float]] = {}
        self._move_start: dict[str, FloatArray] = {
            name: ee.target_position.copy()
            for name, ee in self.balance_controller.ee.items()
        }
        self._in_contact_cache: tuple[int, tuple[str, ...]] = (-1, ())
        self._candidate_key: tuple[str, ...] | None = None
        self.event_log: list[str] = []
        self.fall_reason = None
        self.controller_fault = None
        self.step_count = 0
        self._tau[:] = 0.0
        self._good_tau[:] = 0.0
        self._reanchor()
        self._publish()

    def set_paused(self, paused: bool) -> None:
        self.paused = paused
        self._reanchor()
        self._publish()

    def set_realtime_factor(self, factor: float) -> None:
        if not math.isfinite(factor) or factor < 0 or factor > 100:
            raise CommandError(
                f"realtime_factor must be a number in [0, 100] (0 = as fast as "
                f"possible), got {factor}"
            )
        self.target_rtf = float(factor)
        self._reanchor()

    def add_force(
        self,
        body: str,
        force: object,
        point: object | None = None,
        duration: float | None = None,
        source: str = "api",
        replace_same_source: bool = False,
        ramp: float = 0.0,
    ) -> ExternalForce:
        """Validate and add an external force (see server/sim/external_forces.py)."""
        ext = make_force(
            self.model,
            self.robot_bodies,
            body,
            force,
            point,
            duration,
            self.data.time,
            source,
            ramp,
        )
        if replace_same_source:
            self.forces = [f for f in self.forces if f.source != source]
        self.forces = [*self.forces, ext]
        return ext

    def clear_forces(self, source: str | None = None) -> None:
        self.forces = (
            [] if source is None else [f for f in self.forces if f.source != source]
        )
        self.data.xfrc_applied[:] = 0.0

    def _expire_forces(self) -> None:
        now = self.data.time
        kept = [f for f in self.forces if f.expires_at is None or f.expires_at > now]
        if len(kept) != len(self.forces):
            self.forces = kept
            self.data.xfrc_applied[:] = 0.0

    # --- scenarios, moves, contacts ------------------------------------------------
    def load(self, models: RobotModels, scenario: Scenario) -> None:
        """Replace the scene (robot variant, objects) and scenario; then reset."""
        self._build(models, scenario)
        self.scene_version += 1
        self.reset()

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
            self._drain_commands()
            if self.paused:
                self._measure_rtf()
                time.sleep(0.005)
                continue
            try:
                self._tick()
            except Exception as exc:  # nothing may kill the simulation thread
                self._record_fault("loop", f"{type(exc).__name__}: {exc}", exc)
                self._reset_after_fault()
            self._pace()
        self._drain_commands()
        log.info("Simulation thread stopped at t = %.3f s", self.data.time)

    def _drain_commands(self) -> None:
        while True:
            try:
                command, future = self._commands.get_nowait()
            except queue.Empty:
                return
            if not future.set_running_or_notify_cancel():
                continue
            try:
                result = command(self)
            except Exception as exc:  # handed back to the caller, loop goes on
                future.set_exception(exc)
            else:
                self._publish()  # the caller reads the state its command made
                future.set_result(result)

    def _tick(self, publish: bool = True) -> None:
        m, d = self.model, self.data
        if self.scenario_spec is not None:
            self._run_events()
        if self._moves:
            self._advance_moves()
        self.map.q_pin(d.qpos, self._q)
        self.map.v_pin(d.qpos, d.qvel, self._v)
        self._control()
        self.map.ctrl_from_tau(self._tau, d.ctrl)
        if self.forces:
            self._expire_forces()
            apply_forces(m, d, self.forces, d.time)
        mujoco.mj_step(m, d)
        self.step_count += 1
        if not self._physics_ok():
            self._reset_after_fault()
            return
        if self.step_count % FALL_CHECK_PERIOD == 0:
            self._check_fall()
            if (
                self.fall_reason is not None
                and self.auto_reset is not None
                and d.time - self._fall_time >= self.auto_reset
            ):
                log.info(
                    "Auto-reset %.1f s after the fall (%s)",
                    self.auto_reset,
                    self.fall_reason,
                )
                self.reset()
                return
        if publish and time.monotonic() - self._last_publish >= PUBLISH_PERIOD:
            self._publish()

    def _reanchor(self) -> None:
        self._anchor = (time.monotonic(), self.data.time)

    def _pace(self) -> None:
        self._measure_rtf()
        if self.target_rtf <= 0:
            return
        wall0, sim0 = self._anchor
        ahead = (self.data.time - sim0) / self.target_rtf - (time.monotonic() - wall0)
        if ahead > MAX_SLEEP_AHEAD:
            time.sleep(ahead)
        elif ahead < -MAX_LATENESS:
            self._reanchor()

    def _measure_rtf(self) -> None:
        now = time.monotonic()
        wall, sim = self._rtf_mark
        if now - wall >= RTF_WINDOW:
            self._rtf = max(0.0, (self.data.time - sim) / (now - wall))
            self._rtf_mark = (now, self.data.time)

    # --- publishing ---------------------------------------------------------------
    def _status(self) -> Status:
        if self.fall_reason is not None:
            return "fallen"
        if self.controller_fault is not None:
            return "fault"
        return "paused" if self.paused else "standing"

    def _publish(self) -> None:
        d = self.data
        r = self.map.root_qadr
        self._snapshot = StateSnapshot(
            time=float(d.time),
            step=self.step_count,
            status=self._status(),
            fall_reason=self.fall_reason,
            last_fault=self.last_fault,
            faults=self.fault_counts,
            controller_fault=self.controller_fault,
            auto_reset=self.auto_reset,
            realtime_factor=self._rtf,
            target_realtime_factor=self.target_rtf,
            scenario=self.scenario,
            variant=self.models.variant,
            base_position=frozen_copy(d.qpos[r : r + 3]),
            base_quat_wxyz=frozen_copy(d.qpos[r + 3 : r + 7]),
            com=frozen_copy(d.subtree_com[1]),
            com_velocity=frozen_copy(self.dynamics.com_velocity),
            joint_names=self.map.joint_names,
            joint_angles=frozen_copy(d.qpos[self.map.mj_qadr]),
            joint_torques=frozen_copy(self._tau),
            body_names=self.body_names,
            body_xpos=frozen_copy(d.xpos),
            body_xquat=frozen_copy(d.xquat),
            foot_wrenches=self._foot_wrenches(),
            controller=self.controller.info(),
            forces=tuple(f.as_json(d.time) for f in self.forces),
            wall_time=time.monotonic(),
        )
        self._last_publish = self._snapshot.wall_time
