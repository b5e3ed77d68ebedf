"""The values the loop publishes: the state snapshot and the controller view,
built from the loop's parts (server/sim/loop.py) in the simulation thread."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from server.control.balance_controller import BalanceController
from server.sim.values import ControllerView, StateSnapshot, Status, frozen_copy

if TYPE_CHECKING:
    from server.sim.loop import Simulation


def controller_view(
    ctrl: BalanceController, auto_contacts: bool = False
) -> ControllerView:
    """The balance controller as a value (for readers in other threads)."""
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
        active=True,
        actuation_aware=bool(ctrl.actuation_aware),
        auto_contacts=auto_contacts,
    )


def status(sim: Simulation) -> Status:
    if sim.monitor.fall_reason is not None:
        return "fallen"
    if sim.guard.fault is not None:
        return "fault"
    return "paused" if sim.paused else "standing"


def build_snapshot(sim: Simulation) -> StateSnapshot:
    """The state now: what every reader may know (arrays are read-only copies)."""
    s, d = sim.scene, sim.data
    r = s.map.root_qadr
    return StateSnapshot(
        time=float(d.time),
        step=sim.step_count,
        status=status(sim),
        fall_reason=sim.monitor.fall_reason,
        last_fault=sim.faults.last_fault,
        faults=sim.faults.counts,
        controller_fault=sim.guard.fault,
        auto_reset=sim.auto_reset,
        realtime_factor=sim.pacer.measured,
        target_realtime_factor=sim.pacer.target,
        scenario=sim.scenario,
        variant=sim.models.variant,
        base_position=frozen_copy(d.qpos[r : r + 3]),
        base_quat_wxyz=frozen_copy(d.qpos[r + 3 : r + 7]),
        com=frozen_copy(d.subtree_com[1]),
        com_velocity=frozen_copy(s.dynamics.com_velocity),
        joint_names=s.map.joint_names,
        joint_angles=frozen_copy(d.qpos[s.map.mj_qadr]),
        joint_torques=frozen_copy(s.tau),
        body_names=s.body_names,
        body_xpos=frozen_copy(d.xpos),
        body_xquat=frozen_copy(d.xquat),
        foot_wrenches=sim.monitor.foot_wrenches(),
        controller=sim.balance_controller.diagnostics(),
        forces=sim.forces.views(d.time),
        health=sim.watch.health,
        wall_time=time.monotonic(),
    )
