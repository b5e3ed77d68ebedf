"""What the simulation measures about the robot: falls and the F/T sensors of the
end-effectors (ankles and wrists)."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import mujoco
import numpy as np

from server.core.types import FloatArray
from server.sim.values import frozen_copy

log = logging.getLogger("server.sim")

FALL_HEIGHT_RATIO = 0.6
"""Fallen when the base is below this share of its start height."""
FALL_TILT_DEG = 60.0
"""Fallen when the base tilts more than this from upright [deg] (a bowing pelvis
recovers from 40°; lying robots are caught by the floor-contact test first)."""


class RobotMonitor:
    """Fall detection and the ground wrench on each foot.

    ``robot_geom`` / ``foot_geom``: per MuJoCo geom, whether it belongs to the
    robot / to a foot; ``root_qadr``: the free joint's qpos address.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        feet: Sequence[str],
        end_effectors: Sequence[str],
        robot_geom: np.ndarray,
        foot_geom: np.ndarray,
        root_qadr: int,
    ) -> None:
        self.model, self.data = model, data
        self._robot_geom, self._foot_geom = robot_geom, foot_geom
        self._root = root_qadr
        self._floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.gravity = float(-model.opt.gravity[2])
        """[m/s²], the model's own (models/scene.xml)."""
        self._sensors: dict[str, tuple[int, int, int, int]] = {}
        """End-effector -> (site, force sensor address, torque sensor address,
        the sensor's body)."""
        for name in end_effectors:
            site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
            self._sensors[name] = (
                site,
                model.sensor(f"{name}_force").adr[0],
                model.sensor(f"{name}_torque").adr[0],
                model.site_bodyid[site],
            )
        self._feet = {foot: self._sensors[foot] for foot in feet}
        self.start_height = 0.0
        self.fall_reason: str | None = None
        self.fall_time = 0.0

    def reset(self, start_height: float) -> None:
        self.start_height = start_height
        self.fall_reason = None

    def check_fall(self) -> str | None:
        """The fall's reason, when this check finds one (else None). Fallen: a
        link other than a foot touches the floor, the base sinks below
        FALL_HEIGHT_RATIO of its start height, or it tilts past FALL_TILT_DEG."""
        if self.fall_reason is not None:
            return None
        d = self.data
        reason = self._floor_touch() or self._low_or_tilted()
        if reason is None:
            return None
        self.fall_reason = reason
        self.fall_time = float(d.time)
        log.warning("Robot fell at t = %.2f s: %s", d.time, reason)
        return reason

    def _floor_touch(self) -> str | None:
        # the contacts' geom pairs at once (a d.contact[i] struct per contact
        # cost ≈ 2 µs each)
        pairs = self.data.contact.geom
        floor = self._floor
        others = np.where(pairs[:, 0] == floor, pairs[:, 1], pairs[:, 0])
        floored = (pairs == floor).any(axis=1)
        hit = floored & self._robot_geom[others] & ~self._foot_geom[others]
        if hit.any():
            other = int(others[np.argmax(hit)])
            body = self.model.body(self.model.geom_bodyid[other]).name
            return f"{body} touches the floor"
        return None

    def _low_or_tilted(self) -> str | None:
        qpos = self.data.qpos
        height = qpos[self._root + 2]
        if height < FALL_HEIGHT_RATIO * self.start_height:
            return (
                f"base height {height:.2f} m < "
                f"{FALL_HEIGHT_RATIO * self.start_height:.2f} m"
            )
        quat = qpos[self._root + 3 : self._root + 7]
        # z axis of the base in the world: cos(tilt) = R[2, 2].
        cos_tilt = 1.0 - 2.0 * (quat[1] ** 2 + quat[2] ** 2)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, cos_tilt))))
        if tilt > FALL_TILT_DEG:
            return f"base tilt {tilt:.0f} deg > {FALL_TILT_DEG:.0f} deg"
        return None

    def sole_poses(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Each foot's sole site now: (position (3,), rotation (3, 3)), world."""
        d = self.data
        return {
            foot: (d.site_xpos[site].copy(), d.site_xmat[site].reshape(3, 3).copy())
            for foot, (site, _, _, _) in self._feet.items()
        }

    def foot_wrenches(self) -> dict[str, FloatArray]:
        """Ground wrench on each foot at its sole frame, world axes, from F/T data."""
        out = {}
        for foot in self._feet:
            wrench = np.empty(6)
            self.external_wrench(foot, wrench)
            out[foot] = frozen_copy(wrench)
        return out

    def external_wrench(self, name: str, out: FloatArray) -> None:
        """Write into ``out`` (6,) the wrench the environment exerts on the
        end-effector ``name`` (its link and what hangs below it: a foot, a gripper
        with its fingers), at its frame, world axes [N, N·m], from its F/T sensor.

        MuJoCo's force/torque sensor gives the wrench the parent link exerts on the
        sensor body's subtree, in the site frame. In statics the wrench of
        everything else on the subtree is minus that, minus the subtree's own
        weight (0, 0, −w) at its CoM c, whose moment about the site p is
        (c − p) × (0, 0, −w) = w (−(c_y − p_y), c_x − p_x, 0). The subtree's
        inertial forces are not removed (its links weigh 1–2 kg).
        """
        m, d = self.model, self.data
        site, fadr, tadr, body = self._sensors[name]
        rot = d.site_xmat[site].reshape(3, 3)
        np.dot(rot, d.sensordata[fadr : fadr + 3], out=out[:3])
        np.dot(rot, d.sensordata[tadr : tadr + 3], out=out[3:])
        np.negative(out, out=out)
        weight = m.body_subtreemass[body] * self.gravity
        lever = d.subtree_com[body] - d.site_xpos[site]
        out[2] += weight
        out[3] += weight * lever[1]
        out[4] -= weight * lever[0]
