"""Build the TALOS models: MuJoCo for the simulation, Pinocchio for the controller.

Both are built from the *same* URDF text, read at run time from the installed
``example-robot-data`` package (never copied into this repository), so that their
dynamics agree to round-off (tests/robot/test_model_agreement.py). What this project
adds — end-effector frames, the scene, actuators, sensors, model variants — is
described in ``models/talos.toml`` (read by :mod:`server.robot.config`, re-exported
here) and ``models/scene.xml``.

Pitfalls handled here (docs/design-notes.md, "Model pitfalls"): MuJoCo does not
resolve ``package://`` mesh paths, so they are made absolute; it reads compiler
options only from a ``<mujoco><compiler .../></mujoco>`` block inside the URDF; the
free joint is added before compiling (else the root's mass is lost); robot geoms
collide with the world but not with each other (the start pose has self-contacts);
Pinocchio is built from the URDF text, not from MuJoCo's saved MJCF (which drops
frames and rounds numbers). The scene's gravity is copied into the Pinocchio model.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import logging
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt
import pinocchio as pin

from server.core.errors import ModelError
from server.core.paths import MODELS_DIR

# the configuration is re-exported ("as" names): callers may import it from here
from server.robot.config import ROBOT_CONFIG_PATH as ROBOT_CONFIG_PATH
from server.robot.config import EndEffectorConfig as EndEffectorConfig
from server.robot.config import EndEffectorKind as EndEffectorKind
from server.robot.config import RobotConfig as RobotConfig
from server.robot.config import SceneObject as SceneObject
from server.robot.config import VariantConfig as VariantConfig
from server.robot.config import load_robot_config as load_robot_config
from server.robot.config import weld_name as weld_name
from server.robot.dynamics import vertical_gravity

log = logging.getLogger(__name__)

SCENE_PATH = MODELS_DIR / "scene.xml"

ROOT_JOINT = "root"
"""Name of the MuJoCo free joint added on the base link."""

# Collision bits (see models/scene.xml): robot geoms touch the world, never the robot.
ROBOT_CONTYPE, ROBOT_CONAFFINITY = 2, 1
VISUAL_GROUP, COLLISION_GROUP = 1, 0


@cache
def robot_data_dir() -> Path:
    """The ``robots/`` folder of the installed ``example-robot-data`` package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise ModelError(
            "The pip package 'example-robot-data' is not installed; "
            "run `make demo` or `pip install example-robot-data`"
        ) from exc
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    if not path.is_dir():
        raise ModelError(f"example-robot-data is installed but {path} is missing")
    return path


def _package_path(config: RobotConfig, relative: str) -> Path:
    path = robot_data_dir() / config.package_dir / relative
    if not path.is_file():
        raise ModelError(f"{path} not found in the example-robot-data package")
    return path


def urdf_text(
    config: RobotConfig, variant: str = "talos", for_mujoco: bool = False
) -> str:
    """The TALOS URDF with mesh paths made absolute and the variant's limits applied.

    For MuJoCo the ``<mujoco><compiler/></mujoco>`` extension is inserted: keep the
    visual meshes, keep fixed links as bodies (their names are our frames), and use
    the URDF inertias as they are (so Pinocchio and MuJoCo see the same numbers).
    """
    variant_cfg = config.variant(variant)
    tree = ET.parse(_package_path(config, config.urdf))
    root = tree.getroot()
    data_dir = str(robot_data_dir()) + "/"
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "")
        if name.startswith("package://example-robot-data/robots/"):
            mesh.set(
                "filename",
                data_dir + name.removeprefix("package://example-robot-data/robots/"),
            )
    joints = {j.get("name"): j for j in root.findall("joint")}
    for joint_name, effort in variant_cfg.effort_overrides.items():
        limit = joints[joint_name].find("limit") if joint_name in joints else None
        if limit is None:
            raise ModelError(
                f"Variant '{variant}' overrides '{joint_name}', which is not an "
                f"actuated joint of {config.urdf}"
            )
        limit.set("effort", repr(effort))
    if for_mujoco:
        ext = ET.Element("mujoco")
        ET.SubElement(
            ext,
            "compiler",
            discardvisual="false",
            fusestatic="false",
            balanceinertia="false",
            strippath="false",
            angle="radian",
        )
        root.insert(0, ext)
    return ET.tostring(root, encoding="unicode")


def build_pinocchio_model(config: RobotConfig, variant: str = "talos") -> pin.Model:
    """Pinocchio model with a free-flyer root and one frame per end-effector."""
    model = pin.buildModelFromXML(urdf_text(config, variant), pin.JointModelFreeFlyer())
    for ee in config.end_effectors:
        if not model.existFrame(ee.link):
            raise ModelError(
                f"Link '{ee.link}' of end-effector '{ee.name}' not in URDF"
            )
        parent = model.frames[model.getFrameId(ee.link)]
        placement = parent.placement * pin.SE3(np.eye(3), np.array(ee.offset))
        model.addFrame(
            pin.Frame(
                ee.name,
                parent.parentJoint,
                model.getFrameId(ee.link),
                placement,
                pin.FrameType.OP_FRAME,
            )
        )
    return model


def build_mujoco_spec(
    config: RobotConfig,
    variant: str = "talos",
    objects: Sequence[SceneObject] = (),
) -> mujoco.MjSpec:
    """Scene (models/scene.xml) + TALOS: free base, motors, sole sites, F/T sensors."""
    robot = mujoco.MjSpec.from_string(urdf_text(config, variant, for_mujoco=True))
    base = robot.body(config.base_link)
    if base is None:
        raise ModelError(f"Base link '{config.base_link}' not in URDF")
    base.add_freejoint(name=ROOT_JOINT)
    if not config.joint_friction:
        for joint in robot.joints:
            joint.frictionloss = 0.0
    for geom in robot.geoms:
        if geom.contype or geom.conaffinity:
            geom.contype, geom.conaffinity = ROBOT_CONTYPE, ROBOT_CONAFFINITY
            geom.group = COLLISION_GROUP
        else:
            geom.group = VISUAL_GROUP
    _add_end_effector_sites(robot, config)
    _add_motors(robot)
    scene = mujoco.MjSpec.from_file(str(SCENE_PATH))
    frame = scene.worldbody.add_frame()
    frame.attach_body(robot.body(config.base_link), "", "")
    hand_links = {e.name: e.link for e in config.end_effectors if e.kind == "hand"}
    for obj in objects:
        _add_object(scene, obj, hand_links)
    return scene


def _add_end_effector_sites(robot: mujoco.MjSpec, config: RobotConfig) -> None:
    """A site per end-effector frame, each with a force/torque sensor (the feet's
    ankle sensors; the hands' wrist sensors, which TALOS has too)."""
    for ee in config.end_effectors:
        body = robot.body(ee.link)
        if body is None:
            raise ModelError(
                f"Link '{ee.link}' of end-effector '{ee.name}' not in URDF"
            )
        hx, hy = ee.half_extents
        body.add_site(
            name=ee.name,
            pos=list(ee.offset),
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[max(hx, 0.01), max(hy, 0.01), 0.001],
            rgba=[0.2, 0.6, 1.0, 0.0],
        )
        for quantity, kind in (
            ("force", mujoco.mjtSensor.mjSENS_FORCE),
            ("torque", mujoco.mjtSensor.mjSENS_TORQUE),
        ):
            robot.add_sensor(
                name=f"{ee.name}_{quantity}",
                type=kind,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=ee.name,
            )


PASSIVE_JOINTS = ("gripper",)
"""Joints (names containing these) that MuJoCo holds with a passive spring-damper
instead of the controller: the grippers. Their fingers weigh 0.03–0.17 kg; the
controller's posture and joint damping (6 N·m·s/rad, computed from the last
tick's velocity) on that inertia alternated ±1 N·m every tick (500 Hz chatter),
which shook the wrist F/T reading by ±10 N. MuJoCo integrates joint damping
implicitly, which is stable at any value."""
PASSIVE_STIFFNESS = 40.0
"""[N·m/rad] towards the start pose (the simulation sets the spring's rest angle
at each reset): the controller's posture stiffness, which held them before."""
PASSIVE_DAMPING = 0.5
"""[N·m·s/rad]"""


def is_passive(joint_name: str) -> bool:
    """Whether MuJoCo holds this joint (its motor gets no torque), see
    :data:`PASSIVE_JOINTS`."""
    return any(word in joint_name for word in PASSIVE_JOINTS)


def _add_motors(robot: mujoco.MjSpec) -> None:
    """A torque motor per hinge joint, limited to the URDF's effort limit; the
    passive joints' spring-damper."""
    for joint in robot.joints:
        if joint.type != mujoco.mjtJoint.mjJNT_HINGE:
            continue
        if is_passive(joint.name):
            joint.stiffness = [PASSIVE_STIFFNESS, 0.0, 0.0]
            joint.damping = [PASSIVE_DAMPING, 0.0, 0.0]
        effort = float(joint.actfrcrange[1]) if joint.actfrclimited else 0.0
        act = robot.add_actuator(name=joint.name, target=joint.name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_motor()
        if effort > 0:
            act.ctrlrange = [-effort, effort]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE


def _add_object(
    scene: mujoco.MjSpec, obj: SceneObject, hand_links: dict[str, str]
) -> None:
    half = [s / 2 for s in obj.size]
    parent = (
        scene.worldbody
        if obj.fixed
        else scene.worldbody.add_body(name=obj.name, pos=list(obj.position))
    )
    if not obj.fixed:
        parent.add_freejoint(name=f"{obj.name}_free")
    geom = parent.add_geom(
        name=obj.name if obj.fixed else f"{obj.name}_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=half,
        pos=list(obj.position) if obj.fixed else [0, 0, 0],
        rgba=list(obj.rgba),
        friction=[obj.friction, 0.005, 0.0001],
        # contype 4 meets the floor and other objects (conaffinity 1) but not the
        # robot (contype 2, conaffinity 1)
        contype=1 if obj.robot_collision else 4,
        conaffinity=3 if obj.robot_collision else 1,
    )
    if not obj.fixed:
        geom.mass = obj.mass
        for target, link in {"world": "world", **hand_links}.items():
            scene.add_equality(
                name=weld_name(obj.name, target),
                type=mujoco.mjtEq.mjEQ_WELD,
                objtype=mujoco.mjtObj.mjOBJ_BODY,
                # body1 the holder, body2 the object: with the object as body1,
                # MuJoCo 4.0.1 let a welded box sag (measured: 25 cm in 0.3 s)
                name1=link,
                name2=obj.name,
                active=False,
            )
    if obj.floor_friction is not None:
        mu = obj.floor_friction
        # the explicit pair replaces the automatic floor contact (which would use
        # the larger friction of the two geoms): exclude world-object pairs
        scene.add_exclude(bodyname1="world", bodyname2=obj.name)
        scene.add_pair(
            geomname1="floor",
            geomname2=geom.name,
            condim=3,
            friction=[mu, mu, 0.005, 0.0001, 0.0001],
        )


def srdf_pose(
    config: RobotConfig, model: pin.Model, name: str | None = None
) -> npt.NDArray[np.float64]:
    """A named SRDF group state as a Pinocchio configuration (nq,), base as given."""
    name = name or config.start_pose
    tree = ET.parse(_package_path(config, config.srdf))
    states = {gs.get("name"): gs for gs in tree.getroot().iter("group_state")}
    if name not in states:
        raise ModelError(f"Pose '{name}' not in SRDF; available: {', '.join(states)}")
    q = pin.neutral(model)
    for joint in states[name].iter("joint"):
        values = [float(x) for x in joint.get("value", "").split()]
        jname = joint.get("name", "")
        if jname == "root_joint":
            q[:7] = values
        elif model.existJointName(jname):
            jid = model.getJointId(jname)
            q[model.idx_qs[jid]] = values[0]
    return q


def start_configuration(
    config: RobotConfig, model: pin.Model
) -> npt.NDArray[np.float64]:
    """The SRDF start pose with the base placed so both soles rest flat on z = 0.

    Returns the Pinocchio configuration (nq,): base position, quaternion x-y-z-w,
    joint angles.
    """
    q = srdf_pose(config, model)
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    heights = [
        data.oMf[model.getFrameId(ee.name)].translation[2]
        for ee in config.end_effectors
        if ee.kind == "foot"
    ]
    q[2] -= min(heights)
    return q


@contextlib.contextmanager
def _mujoco_warnings_logged() -> Iterator[None]:
    """Route MuJoCo's C warnings to logging while compiling.

    Attaching the robot with an empty name prefix (so link names stay the URDF's)
    makes MuJoCo warn that the model may not save to XML; we never save it.
    """

    def handler(message: str) -> None:
        level = logging.DEBUG if "empty prefix" in message else logging.WARNING
        log.log(level, "MuJoCo: %s", message.strip())

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(handler)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*empty prefix.*")
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


@dataclass(frozen=True)
class RobotModels:
    """The compiled pair of models and the names that tie them together."""

    config: RobotConfig
    variant: str
    mj_model: mujoco.MjModel
    pin_model: pin.Model
    objects: tuple[SceneObject, ...] = ()

    def __post_init__(self) -> None:
        mj_gravity = np.asarray(self.mj_model.opt.gravity, dtype=float)
        pin_gravity = np.asarray(self.pin_model.gravity.linear, dtype=float)
        if not np.array_equal(mj_gravity, pin_gravity):
            raise ModelError(
                f"MuJoCo gravity {mj_gravity.tolist()} and Pinocchio gravity "
                f"{pin_gravity.tolist()} differ [m/s²]"
            )
        vertical_gravity(mj_gravity)

    @property
    def gravity_acceleration(self) -> float:
        """g [m/s²] of both models: gravity is (0, 0, −g) in the world."""
        return vertical_gravity(self.mj_model.opt.gravity)


def load_models(
    variant: str = "talos", objects: Sequence[SceneObject] = ()
) -> RobotModels:
    """Compile MuJoCo and Pinocchio models of TALOS (variant) in the scene."""
    config = load_robot_config()
    try:
        with _mujoco_warnings_logged():
            spec = build_mujoco_spec(config, variant, objects)
            mj_model = spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo could not compile the scene: {exc}") from exc
    pin_model = build_pinocchio_model(config, variant)
    # the scene (models/scene.xml) sets gravity; the controller's model takes it
    pin_model.gravity.linear = np.array(mj_model.opt.gravity, dtype=float)
    log.info(
        "Loaded %s: MuJoCo nq=%d nv=%d nu=%d, Pinocchio nq=%d nv=%d, mass %.2f kg",
        variant,
        mj_model.nq,
        mj_model.nv,
        mj_model.nu,
        pin_model.nq,
        pin_model.nv,
        pin.computeTotalMass(pin_model),
    )
    return RobotModels(config, variant, mj_model, pin_model, tuple(objects))
