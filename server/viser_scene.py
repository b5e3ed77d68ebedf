"""The browser view: TALOS and its world in viser, streamed from the snapshots.

Performance rules (viser's): scene nodes are created once — one mesh handle per
MuJoCo body, all the body's visual geoms merged — and only their poses change,
grouped in one ``server.atomic()`` per frame, at ``STREAM_HZ``. The streaming
thread only reads :attr:`Simulation.snapshot`; it never touches MuJoCo data.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
import viser

from server.model_loading import COLLISION_GROUP, VISUAL_GROUP
from server.simulation import Simulation

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]

STREAM_HZ = 40.0
"""Pose streaming rate [Hz] (viser recommends 30–60)."""


@dataclass(frozen=True)
class BodyMesh:
    """The merged visual geometry of one MuJoCo body, in the body frame."""

    body_id: int
    name: str
    vertices: FloatArray
    faces: npt.NDArray[np.int32]
    color: tuple[int, int, int]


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


def body_meshes(model: mujoco.MjModel, robot_root: int) -> list[BodyMesh]:
    """Merged visual meshes of the robot's bodies (group 1) and of free objects.

    Robot bodies show their visual geoms; other bodies (objects) show what they
    have. Static world geoms (the floor) are drawn separately.
    """
    out = []
    for body in range(1, model.nbody):
        in_robot = _is_descendant(model, body, robot_root)
        wanted = VISUAL_GROUP if in_robot else COLLISION_GROUP
        geoms = [
            g
            for g in range(
                model.body_geomadr[body],
                model.body_geomadr[body] + model.body_geomnum[body],
            )
            if model.geom_group[g] == wanted
        ]
        meshes, colors = [], []
        for g in geoms:
            mesh = _geom_mesh(model, g)
            if mesh is not None:
                meshes.append(mesh)
                colors.append(_geom_color(model, g)[:3])
        if not meshes:
            continue
        merged = trimesh.util.concatenate(meshes)
        rgb = np.clip(np.mean(colors, axis=0), 0.0, 1.0)
        if in_robot and np.all(rgb > 0.45):  # keep TALOS's dark/light contrast readable
            rgb = 0.85 * rgb
        out.append(
            BodyMesh(
                body,
                model.body(body).name,
                np.asarray(merged.vertices, dtype=np.float32),
                np.asarray(merged.faces, dtype=np.int32),
                tuple(int(255 * c) for c in rgb),
            )
        )
    return out


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = model.body_parentid[body]
    return False


class SceneView:
    """Builds the viser scene once and streams poses and status from snapshots."""

    def __init__(self, server: viser.ViserServer, sim: Simulation) -> None:
        self.server = server
        self.sim = sim
        model = sim.model
        robot_root = mujoco.mj_name2id(
            model, mujoco.mjtObj.mjOBJ_BODY, sim.models.config.base_link
        )
        server.scene.set_up_direction("+z")
        server.scene.add_box(
            "/floor/plane",
            dimensions=(8.0, 8.0, 0.01),
            color=(214, 219, 225),
            position=(0, 0, -0.0051),
        )
        server.scene.add_grid(
            "/floor/grid",
            width=8.0,
            height=8.0,
            cell_size=0.25,
            section_size=1.0,
            position=(0, 0, 0.0),
        )
        self._bodies = body_meshes(model, robot_root)
        self._handles: list[tuple[int, viser.MeshHandle]] = []
        for body in self._bodies:
            handle = server.scene.add_mesh_simple(
                f"/robot/{body.name}",
                vertices=body.vertices,
                faces=body.faces,
                color=body.color,
                flat_shading=False,
            )
            self._handles.append((body.body_id, handle))
        self._build_status_panel()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_sent = 0
        server.on_client_connect(self._on_connect)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        client.camera.position = (2.1, -1.7, 1.35)
        client.camera.look_at = (0.0, 0.0, 0.75)
        client.camera.up_direction = (0.0, 0.0, 1.0)

    def _build_status_panel(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Status"):
            self._status_html = gui.add_html("starting…")

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name="viser-stream", daemon=True
        )
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        period = 1.0 / STREAM_HZ
        last_status = 0.0
        next_frame = time.monotonic()
        while not self._stop.is_set():
            try:
                self.push_frame()
                now = time.monotonic()
                if now - last_status > 0.25:
                    self._update_status()
                    last_status = now
            except Exception:  # a viewer hiccup must never stop the stream
                log.exception("Streaming a frame failed")
            next_frame += period
            delay = next_frame - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_frame = time.monotonic()

    def push_frame(self) -> None:
        """Send the newest snapshot's body poses, in one atomic update."""
        snap = self.sim.snapshot
        with self.server.atomic():
            for body_id, handle in self._handles:
                handle.position = snap.body_xpos[body_id]
                handle.wxyz = snap.body_xquat[body_id]
        self.frames_sent += 1

    def _update_status(self) -> None:
        snap = self.sim.snapshot
        colour = {"standing": "#1a7f37", "fallen": "#cf222e", "paused": "#9a6700"}[
            snap.status
        ]
        target = snap.target_realtime_factor
        reason = f" — {snap.fall_reason}" if snap.fall_reason else ""
        target_text = "max" if target == 0 else f"{target:g}"
        rows = [
            ("sim time", f"{snap.time:.2f} s"),
            (
                "real-time factor",
                f"{snap.realtime_factor:.2f} (target {target_text})",
            ),
            ("controller", str(snap.controller.get("mode", "?"))),
        ]
        table = "".join(
            f"<tr><td style='padding-right:0.8em;color:#57606a'>{k}</td>"
            f"<td><code>{v}</code></td></tr>"
            for k, v in rows
        )
        self._status_html.content = (
            f"<div style='font-size:0.85em'>"
            f"<b style='color:{colour}'>● {snap.status.upper()}</b>"
            f"{reason}<table>{table}</table></div>"
        )
