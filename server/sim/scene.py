"""The compiled scene the loop runs: MuJoCo model and data, the state map, the
dynamics and the controller built on them, and the geom tables the contact and
fall checks read. Built once per loaded model (scenario)."""

from __future__ import annotations

import mujoco
import numpy as np

from server.control.balance_controller import BalanceController, EndEffector
from server.core.errors import CommandError
from server.robot.dynamics import RobotDynamics
from server.robot.model_loading import RobotModels, is_passive, start_configuration
from server.robot.state_mapping import StateMap
from server.scenarios.loading import Scenario
from server.sim.external_forces import robot_body_names
from server.sim.objects import ObjectAttachments
from server.sim.scene_geometry import scene_tree, static_world_boxes
from server.sim.values import SceneDescription


class Scene:
    """Model, data, controller and lookup tables of one loaded scenario."""

    def __init__(self, models: RobotModels, spec: Scenario | None) -> None:
        config = models.config
        self.models, self.spec = models, spec
        self.model = m = models.mj_model
        self.data = mujoco.MjData(m)
        self.map = StateMap(m, models.pin_model)
        ees = config.end_effectors
        self.feet = tuple(ee.name for ee in ees if ee.kind == "foot")
        hands = tuple(ee.name for ee in ees if ee.kind == "hand")
        self.dynamics = RobotDynamics(models.pin_model, tuple(ee.name for ee in ees))
        self.effort_limits = m.actuator_ctrlrange[self.map.mj_actuator, 1].copy()
        self.controller = BalanceController(
            self.dynamics,
            self.map.joint_names,
            [EndEffector(ee.name, ee.half_extents, ee.kind) for ee in ees],
            self.effort_limits,
        )
        self.initial_balancing = spec.balancing if spec else self.feet
        self.initial_interacting = spec.interacting if spec else hands
        self.base_body = mujoco.mj_name2id(
            m, mujoco.mjtObj.mjOBJ_BODY, config.base_link
        )
        self.robot_bodies = robot_body_names(m, self.base_body)
        self.body_aliases = {ee.name: ee.link for ee in ees} | {
            "torso": config.torso_link,
            "pelvis": config.base_link,
        }
        self._index_geoms()
        self.attachments = ObjectAttachments(m, models.objects, hands)
        self.q0 = self._start_pose()
        self.body_names = tuple(m.body(i).name for i in range(m.nbody))
        self.q = np.zeros(self.map.nq)
        self.v = np.zeros(self.map.nv)
        self.tau = np.zeros(self.map.n_joints)
        self._passive = np.array(
            [i for i, n in enumerate(self.map.joint_names) if is_passive(n)],
            dtype=np.intp,
        )
        """Joints MuJoCo holds itself (the grippers): their motors get 0."""
        self._passive_mj = [
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, n)
            for n in self.map.joint_names
            if is_passive(n)
        ]
        self.warnings = self.data.warning.number  # a live view, zeroed on reset

    def _index_geoms(self) -> None:
        """Per geom: robot or not, foot or not, and the end-effector it is part of."""
        m, config = self.model, self.models.config
        robot_body = np.zeros(m.nbody, dtype=bool)
        for name in self.robot_bodies:
            robot_body[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)] = True
        foot_links = {config.end_effector(f).link for f in self.feet}
        self.robot_geom = robot_body[m.geom_bodyid]
        self.foot_geom = np.array([m.body(b).name in foot_links for b in m.geom_bodyid])
        self.ee_of_geom: dict[int, str] = {}
        for ee in config.end_effectors:
            root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, ee.link)
            for g in range(m.ngeom):
                b = int(m.geom_bodyid[g])
                while b > 0 and b != root:
                    b = int(m.body_parentid[b])
                if b == root and self.robot_geom[g]:
                    self.ee_of_geom[g] = ee.name

    def _start_pose(self) -> np.ndarray:
        """The SRDF half-sitting pose with the scenario's ``[posture]`` applied."""
        pm = self.models.pin_model
        q0 = start_configuration(self.models.config, pm)
        posture = self.spec.posture if self.spec is not None else {}
        for joint, angle in posture.items():
            if not pm.existJointName(joint) or joint in ("universe", "root_joint"):
                raise CommandError(
                    f"posture: unknown joint '{joint}'; "
                    f"valid: {', '.join(self.map.joint_names)}"
                )
            idx = pm.idx_qs[pm.getJointId(joint)]
            lo, hi = pm.lowerPositionLimit[idx], pm.upperPositionLimit[idx]
            if not lo <= angle <= hi:
                raise CommandError(
                    f"posture: {joint} = {angle} outside its limits "
                    f"[{lo:.3f}, {hi:.3f}]"
                )
            q0[idx] = angle
        return q0

    # -- per reset and per tick --

    def reset_data(self) -> None:
        """MuJoCo data at the start pose, at rest, time 0; objects as they start."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.map.write_mj(self.q0, None, d.qpos, d.qvel)
        # the passive joints' springs hold the start pose (the grippers as posed)
        for j in self._passive_mj:
            m.qpos_spring[m.jnt_qposadr[j]] = d.qpos[m.jnt_qposadr[j]]
        mujoco.mj_forward(m, d)
        self.attachments.reset(d)

    def read_state(self) -> None:
        """MuJoCo's state into ``q``, ``v`` (Pinocchio's coordinates)."""
        d = self.data
        self.map.q_pin(d.qpos, self.q)
        self.map.v_pin(d.qpos, d.qvel, self.v)

    def write_torques(self) -> None:
        """``tau`` into MuJoCo's actuator controls (0 for the passive joints)."""
        self.tau[self._passive] = 0.0
        self.map.ctrl_from_tau(self.tau, self.data.ctrl)

    def describe(self, version: int) -> SceneDescription:
        """The scene as data for a viewer (meshes, tree, sites, names)."""
        m = self.model
        sites = {
            m.site(i).name: (int(m.site_bodyid[i]), m.site_pos[i].copy())
            for i in range(m.nsite)
        }
        body_ids = {m.body(i).name: i for i in range(m.nbody)}
        for alias, link in self.body_aliases.items():
            if link in body_ids:
                body_ids[alias] = body_ids[link]
        return SceneDescription(
            version=version,
            scenario=self.spec,
            nbody=m.nbody,
            nodes=tuple(scene_tree(m, self.base_body)),
            static_boxes=tuple(static_world_boxes(m)),
            sites=sites,
            body_ids=body_ids,
            robot_bodies=tuple(self.robot_bodies),
            body_aliases=dict(self.body_aliases),
            end_effectors=tuple(
                (ee.name, ee.kind) for ee in self.models.config.end_effectors
            ),
        )
