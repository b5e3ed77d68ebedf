"""The scene of a MuJoCo model as data for the view: one node per moving body.

A node per body with a joint (or a child of the world), all its visual geoms merged
into one mesh; bodies welded to it (TALOS's grippers, F/T sensors, IMU) are merged
into it with their constant relative pose, so they cost no messages of their own.
Robot bodies show their visual geoms, objects their collision geoms; the world's
fixed boxes (walls, fixed tables) are listed by :func:`static_world_boxes`.
"""

from __future__ import annotations

import mujoco
import numpy as np
import trimesh

from server.core.types import FloatArray
from server.robot.model_loading import COLLISION_GROUP, VISUAL_GROUP
from server.sim.values import BodyNode, StaticBox


def _geom_mesh(model: mujoco.MjModel, geom: int) -> trimesh.Trimesh | None:
    """One geom as a triangle mesh in its body's frame (meshes, boxes, spheres...)."""
    kind = model.geom_type[geom]
    size = model.geom_size[geom]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh_id = model.geom_dataid[geom]
        v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        mesh = trimesh.Trimesh(
            model.mesh_vert[v0 : v0 + nv].copy(),
            model.mesh_face[f0 : f0 + nf].copy(),
            process=False,
        )
    elif kind == mujoco.mjtGeom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1])
    elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(radius=size[0], height=2 * size[1])
    else:
        return None
    transform = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    transform[:3, :3] = rot.reshape(3, 3)
    transform[:3, 3] = model.geom_pos[geom]
    mesh.apply_transform(transform)
    return mesh


def _geom_color(model: mujoco.MjModel, geom: int) -> FloatArray:
    mat = model.geom_matid[geom]
    return model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom]


def _body_geometry(
    model: mujoco.MjModel, body: int, in_robot: bool
) -> tuple[list[trimesh.Trimesh], list[FloatArray]]:
    """The body's drawn geoms (visual group for the robot, all for objects)."""
    wanted = VISUAL_GROUP if in_robot else COLLISION_GROUP
    meshes, colors = [], []
    start = model.body_geomadr[body]
    for g in range(start, start + model.body_geomnum[body]):
        if model.geom_group[g] != wanted:
            continue
        mesh = _geom_mesh(model, g)
        if mesh is not None:
            meshes.append(mesh)
            colors.append(_geom_color(model, g)[:3])
    return meshes, colors


def _local_transform(model: mujoco.MjModel, body: int) -> FloatArray:
    """(4, 4) the body's constant pose in its parent (welded bodies)."""
    out = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.body_quat[body])
    out[:3, :3] = rot.reshape(3, 3)
    out[:3, 3] = model.body_pos[body]
    return out


def scene_tree(model: mujoco.MjModel, robot_root: int) -> list[BodyNode]:
    """The scene nodes of ``model``, parents before children.

    A node per moving body (a joint, or a child of the world); welded bodies are
    merged into their moving ancestor with their constant relative pose. Robot
    bodies show their visual geoms; objects show their collision geoms. Static
    world geoms are drawn separately (:func:`static_world_boxes`).
    """
    moving = [
        b
        for b in range(1, model.nbody)
        if model.body_jntnum[b] > 0 or model.body_parentid[b] == 0
    ]
    anchor = _anchors(model, moving)
    geometry = _merged_geometry(model, moving, anchor, robot_root)
    names: dict[int, str] = {0: ""}
    out = []
    for b in moving:  # body ids grow from parents to children in MuJoCo
        parent = anchor[model.body_parentid[b]][0] if model.body_parentid[b] else 0
        in_robot = _is_descendant(model, b, robot_root)
        prefix = names[parent] or ("/robot" if in_robot else "/objects")
        names[b] = f"{prefix}/b{b}"
        vertices, faces, rgb = _merged_mesh(*geometry[b], in_robot)
        out.append(
            BodyNode(
                b,
                parent,
                names[b],
                model.body(b).name,
                vertices,
                faces,
                tuple(int(255 * c) for c in rgb),
                in_robot,
            )
        )
    return out


def _anchors(
    model: mujoco.MjModel, moving: list[int]
) -> dict[int, tuple[int, FloatArray]]:
    """Body -> (its moving ancestor, (4, 4) its constant pose in it)."""
    anchor = {}
    for b in range(1, model.nbody):
        if b in moving:
            anchor[b] = (b, np.eye(4))
        else:
            parent_anchor, to_parent = anchor[model.body_parentid[b]]
            anchor[b] = (parent_anchor, to_parent @ _local_transform(model, b))
    return anchor


def _merged_geometry(
    model: mujoco.MjModel,
    moving: list[int],
    anchor: dict[int, tuple[int, FloatArray]],
    robot_root: int,
) -> dict[int, tuple[list[trimesh.Trimesh], list[FloatArray]]]:
    """Moving body -> the meshes (in its frame) and colours of it and its welds."""
    geometry: dict[int, tuple[list[trimesh.Trimesh], list[FloatArray]]] = {
        b: ([], []) for b in moving
    }
    for b in range(1, model.nbody):
        in_robot = _is_descendant(model, b, robot_root)
        meshes, colors = _body_geometry(model, b, in_robot)
        target, transform = anchor[b]
        for mesh in meshes:
            mesh.apply_transform(transform)
        geometry[target][0].extend(meshes)
        geometry[target][1].extend(colors)
    return geometry


def _merged_mesh(
    meshes: list[trimesh.Trimesh], colors: list[FloatArray], in_robot: bool
) -> tuple[np.ndarray | None, np.ndarray | None, FloatArray]:
    """One node's (vertices, faces, RGB in [0, 1]); no mesh: (None, None, grey)."""
    vertices = faces = None
    rgb = np.full(3, 0.5)
    if meshes:
        merged = trimesh.util.concatenate(meshes)
        vertices = np.asarray(merged.vertices, dtype=np.float32)
        faces = np.asarray(merged.faces, dtype=np.int32)
        rgb = np.clip(np.mean(colors, axis=0), 0.0, 1.0)
        if in_robot and np.all(rgb > 0.45):  # keep TALOS's contrast readable
            rgb = 0.85 * rgb
    return vertices, faces, rgb


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


def static_world_boxes(model: mujoco.MjModel) -> list[StaticBox]:
    """Fixed boxes of the world body (walls, fixed tables)."""
    out = []
    for g in range(
        model.body_geomadr[0], model.body_geomadr[0] + model.body_geomnum[0]
    ):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        rgb = np.clip(_geom_color(model, g)[:3], 0, 1)
        out.append(
            StaticBox(
                model.geom(g).name or f"geom{g}",
                2 * model.geom_size[g].copy(),
                model.geom_pos[g].copy(),
                tuple(int(255 * c) for c in rgb),
            )
        )
    return out
