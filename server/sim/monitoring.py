"""What the simulation measures about the robot: falls and the feet's F/T sensors.

Part of :class:`server.sim.loop.Simulation` (a mixin).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from server.core.types import FloatArray
from server.sim.values import frozen_copy

log = logging.getLogger("server.sim.loop")

FALL_HEIGHT_RATIO = 0.6
"""Fallen when the base is below this share of its start height."""
FALL_TILT_DEG = 60.0
"""Fallen when the base tilts more than this from upright [deg] (a bowing pelvis
recovers from 40°; lying robots are caught by the floor-contact test first)."""
GRAVITY = 9.81
"""[m/s²], as in models/scene.xml."""


class RobotMonitoringMixin:
    """Fall detection and the ground wrench on each foot."""

    def _check_fall(self) -> None:
        """Fallen: a link other than a foot touches the floor, the base sinks below
        FALL_HEIGHT_RATIO of its start height, or it tilts past FALL_TILT_DEG."""
        if self.fall_reason is not None:
            return
        d = self.data
        for i in range(d.ncon):
            contact = d.contact[i]
            g1, g2 = contact.geom[0], contact.geom[1]
            other = (
                g2 if g1 == self._floor_geom else g1 if g2 == self._floor_geom else -1
            )
            if other >= 0 and self._robot_geom[other] and not self._foot_geom[other]:
                body = self.model.body(self.model.geom_bodyid[other]).name
                self.fall_reason = f"{body} touches the floor"
                break
        height = d.qpos[self.map.root_qadr + 2]
        if self.fall_reason is None and height < FALL_HEIGHT_RATIO * self.q0[2]:
            self.fall_reason = (
                f"base height {height:.2f} m < {FALL_HEIGHT_RATIO * self.q0[2]:.2f} m"
            )
        if self.fall_reason is None:
            quat = d.qpos[self.map.root_qadr + 3 : self.map.root_qadr + 7]
            # z axis of the base in the world: cos(tilt) = R[2, 2].
            cos_tilt = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
            if tilt > FALL_TILT_DEG:
                self.fall_reason = f"base tilt {tilt:.0f} deg > {FALL_TILT_DEG:.0f} deg"
        if self.fall_reason is not None:
            log.warning("Robot fell at t = %.2f s: %s", d.time, self.fall_reason)
            self._fall_time = float(d.time)
            self._record_fault("fall", self.fall_reason)

    def _foot_wrenches(self) -> dict[str, FloatArray]:
        """Ground wrench on each foot at its sole frame, world axes, from F/T data.

        MuJoCo's force/torque sensor gives the wrench the parent link exerts on the
        foot's subtree, in the site frame. In statics the ground wrench on the foot
        is minus that, minus the foot's own weight (moment taken at the sole).
        """
        m, d = self.model, self.data
        out = {}
        for foot, (site, fadr, tadr, body) in self._foot_ids.items():
            rot = d.site_xmat[site].reshape(3, 3)
            force = -rot @ d.sensordata[fadr : fadr + 3]
            moment = -rot @ d.sensordata[tadr : tadr + 3]
            # Remove the foot's weight (0, 0, -w) acting at its CoM c: moment
            # about the sole p is (c - p) x (0, 0, -w) = w (-(c_y - p_y), c_x - p_x, 0).
            weight = m.body_subtreemass[body] * GRAVITY
            lever = d.subtree_com[body] - d.site_xpos[site]
            force[2] += weight
            moment[0] -= weight * lever[1]
            moment[1] += weight * lever[0]
            out[foot] = frozen_copy(np.concatenate([force, moment]))
        return out
