"""The browser view: TALOS and its world in viser, streamed from the snapshots.

:class:`SceneView` owns the scene and one streaming thread. It composes the
robot meshes (nodes from server/sim/scene_geometry.py, poses written by
server/view/pose_streaming.py) in a static world (server/view/world.py), the
control panel (server/view/panel/control_panel.py), the overlays
(server/view/overlays/toggles.py), drag-to-push (server/view/drag_push.py) and the
live plots (server/view/live_plots.py).

Performance rules (viser's): scene nodes are created once — one mesh handle per
MuJoCo body, all the body's visual geoms merged — and only their poses change,
grouped in one ``server.atomic()`` per frame, at :data:`STREAM_HZ`; a body whose
pose moved less than :data:`POSE_TOLERANCE` is not resent. Overlays update at
:data:`OVERLAY_HZ`, plots at their own rate, the status at :data:`STATUS_HZ`. The
streaming thread only reads :attr:`Simulation.snapshot` and immutable controller
objects; it never touches MuJoCo data, and all viewers share its output (no
per-viewer work).

:meth:`SceneView.rebind` follows a new scene (a scenario loaded through the API or
the panel raises the simulation's ``scene_description.version``): the body meshes
are rebuilt from the new description, the GUI stays. The view reads the simulation
only through its handle (server/sim/handle.py) and never imports MuJoCo.
"""

from __future__ import annotations

import functools
import html
import logging
import threading
import time

import numpy as np
import viser

from server.core.errors import BalanceLabError
from server.scenarios.loading import load_scenario
from server.sim.handle import SimulationHandle
from server.sim.values import BodyNode
from server.view.drag_push import DragPush
from server.view.gui_guard import GuiGuard
from server.view.live_plots import PUSH_HZ, SAMPLE_HZ, LivePlots
from server.view.overlays.frame import Frame, SiteTable, derive_frame
from server.view.overlays.toggles import DEFAULT_ROBOT_OPACITY, Overlays
from server.view.panel.control_panel import ControlPanel
from server.view.panel.status_text import status_html, status_rows
from server.view.pose_streaming import (
    PoseWriter,
    relative_poses,
    resend_label_positions,
)
from server.view.world import build_world

log = logging.getLogger(__name__)

STREAM_HZ = 30.0
"""Pose streaming rate [Hz] (viser recommends 30–60; poses are most of the
traffic: ≈ 100 bytes per moving body and frame)."""
OVERLAY_HZ = 15.0
"""Overlay refresh rate [Hz] (≈ 20 small messages per refresh and viewer)."""
STATUS_HZ = 4.0
"""Status panel refresh rate [Hz]."""
UNWATCHED_HZ = SAMPLE_HZ
"""With no viewer connected the loop runs this often [Hz], only to keep the live
plots' history for the next viewer: no poses, status or labels are sent, no
overlay is moved (the first watched frame moves them), and the simulation is told
to publish less often
(:meth:`~server.sim.handle.SimulationHandle.set_watched`). A viewer connecting
wakes it at once."""
WAKE_NOTE_SECONDS = 60.0
"""How long the status panel says the lab had been asleep after it woke [s]."""
VIEWER_FRAME_BUDGET = 240.0
"""Viewer-frames per second the stream may send in all [1/s]. viser serializes and
sends every frame to every viewer in this process, next to the simulation (one
GIL): with 20 viewers at 30 Hz its thread took ~25 % of a core and the simulation
fell to 0.6 × real time (py-spy, bench_load). Above 8 viewers the pose and overlay
rates drop so that viewers × rate stays within this budget (12 Hz at 20 viewers)."""
MIN_STREAM_HZ = 12.0
"""The pose rate never drops below this [Hz]."""


def stream_rate(viewers: int) -> float:
    """Pose rate [Hz] for ``viewers`` connected clients (see VIEWER_FRAME_BUDGET)."""
    if viewers <= 0:
        return STREAM_HZ
    return max(MIN_STREAM_HZ, min(STREAM_HZ, VIEWER_FRAME_BUDGET / viewers))


POSE_TOLERANCE = (5e-4, 4e-4)
"""A node is resent when its position in its parent moved more than 0.5 mm or
its relative quaternion changed by more than 4e-4 (≈ 0.05°; a chain of 7 joints
then errs by < 0.4°, 4 mm at the hand): a still robot costs no bandwidth."""
REFRESH_PERIOD = 1.0
"""Every this many seconds [s] all nodes are brought exactly up to date."""
OBJECT_OPACITY = 0.55
"""Scene objects (tables, walls, boxes) are see-through: from the default camera
the wall of contact_switching hides the hand on it, the table of table_push the
hands and the GIWC slice."""
LABEL_PERIOD = 3.0
"""Every this many seconds [s] the text labels are resent (see
:meth:`SceneView.resend_labels`)."""
CAMERA_POSITION = (4.2, -2.2, 2.2)
CAMERA_LOOK_AT = (0.2, -0.2, 0.55)
"""The default camera: from the front right, far enough back that the robot, the
GIWC slice (left of it) and the floor map (front right) all fit the 3-D view
beside the docked panels (636 px wide at 1024×768)."""
CAMERA_FOV = 0.85
"""Vertical field of view [rad] (≈ 49°): less distortion than viser's 75°."""
Vec3 = tuple[float, float, float]
WALL_CAMERA: tuple[Vec3, Vec3] = ((4.2, 0.8, 2.2), (0.1, 0.2, 0.55))
"""(position, look-at) of the default camera in a scenario with a fixed wall on
the robot's right (foot_push, contact_switching, auto_contacts: y = −0.61 m): the
wall stands between the front-right camera and the right hand on it, so the
camera looks from the front, from the robot's side of the wall."""


@functools.lru_cache(maxsize=64)
def scenario_camera(name: str) -> tuple[Vec3, Vec3]:
    """The default camera of scenario ``name``: :data:`WALL_CAMERA` when its scene
    has a fixed object named ``wall`` on the right (y < 0), else the default."""
    try:
        spec = load_scenario(name)
    except BalanceLabError:
        return CAMERA_POSITION, CAMERA_LOOK_AT
    if any(o.name == "wall" and o.fixed and o.position[1] < 0 for o in spec.objects):
        return WALL_CAMERA
    return CAMERA_POSITION, CAMERA_LOOK_AT


class SceneView:
    """Builds the viser scene once and streams poses, overlays, plots and status."""

    def __init__(
        self,
        server: viser.ViserServer,
        sim: SimulationHandle,
        token: str | None = None,
    ) -> None:
        self.server = server
        self.sim = sim
        self.token = token
        """The lecture token (None: every viewer may change the simulation)."""
        self._lock = threading.RLock()
        """Held while a frame is pushed and while rebinding (never across frames)."""
        build_world(server.scene)
        self._build_components()
        self._poses = PoseWriter()
        self._nodes: list[BodyNode] = []
        self._handles: list[tuple[int, viser.SceneNodeHandle]] = []
        self._static: list[viser.SceneNodeHandle] = []
        self._scene_version = -1
        self._build_bodies()
        self._stop = threading.Event()
        self._awake = threading.Event()
        """Cleared while the lab is suspended (idle): nothing is streamed."""
        self._awake.set()
        self._wake_note: tuple[str, float] | None = None
        """(what the status panel says about the last sleep, until when)."""
        self._kick = threading.Event()
        """Set by a viewer connecting (and by stop): the loop runs its next frame
        now instead of after the unwatched period."""
        self.watched: bool | None = None
        """A viewer was connected at the last frame (None before the first)."""
        self._thread: threading.Thread | None = None
        self.frames_sent = 0
        self.last_frame: Frame | None = None
        self.frame_seconds = 0.0
        """Wall time of the last full iteration of the stream loop [s]."""
        self.busy_seconds = 0.0
        """CPU time the streaming thread has used so far [s] (benchmarks)."""
        server.on_client_connect(self._on_connect)

    def _build_components(self) -> None:
        """The overlays, live plots, drag-to-push and control panel, wired up."""
        server = self.server
        self.overlays = Overlays(server)
        self.robot_opacity = DEFAULT_ROBOT_OPACITY
        self.overlays.on_robot_opacity = self.set_robot_opacity
        self.plots = LivePlots(
            server,
            [
                n
                for n, kind in self.sim.scene_description.end_effectors
                if kind == "hand"
            ],
        )
        self.drag = DragPush(
            server, lambda: self.sim, lambda: self.overlays.push_newtons_per_metre
        )
        self.panel = ControlPanel(
            server,
            lambda: self.sim,
            self.overlays.build_gui,
            self._build_plots,
            self.drag,
            get_token=lambda: self.token,
        )
        self.drag.allowed = self.panel.gate.allowed
        # the overlays and the lesson shown are shared by all viewers: the
        # teacher's choice on the projector, gated like the controls
        self.overlays.allowed = self.panel.gate.allowed
        self.panel.gate.gate(*self.overlays.controls)
        self.panel.gate.refresh()  # gated from the start when a token is set
        self._build_status_panel()
        # what clients may change, checked before viser applies it (gui_guard.py)
        self.guard = GuiGuard(server, self.panel.gate)
        self.guard.install()

    def _build_status_panel(self) -> None:
        """The status in a panel of its own, above the controls: it never scrolls
        away while the controls are used, and the panels sit beside the 3-D view
        instead of over it (the control panel's first folder keeps the shift-drag
        hint and the lecture-token field)."""
        gui = self.server.gui
        self.status_panel = gui.add_panel()
        with self.status_panel.add_tab("Status", viser.Icon.ACTIVITY):
            self.status_html = gui.add_html("<i>starting…</i>")
        gui.main_panel.dock_right()
        self.status_panel.dock_above(gui.main_panel)

    @property
    def streaming(self) -> bool:
        """The streaming thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def body_nodes(self) -> tuple[BodyNode, ...]:
        """The scene nodes shown now (one per moving body)."""
        return tuple(self._nodes)

    def set_token(self, token: str | None) -> None:
        """Gate the controls with ``token`` from now on (None: open to all)."""
        self.token = token
        self.panel.gate.refresh()  # gate (or open) the controls right away

    def _build_plots(self, folder: viser.GuiFolderHandle) -> None:
        self.plots.set_container(folder)
        self.plots.build_gui()

    # -- bodies --

    def _build_bodies(self) -> None:
        """The kinematic tree of the current model; drag bindings on the robot.

        Each node carries its pose relative to its parent node: across a hinge the
        relative position is constant, so a moving link costs one orientation
        message per frame instead of a position and an orientation.
        """
        scene_description = self.sim.scene_description
        self._scene_version = scene_description.version
        self._nodes = list(scene_description.nodes)
        self._handles = []
        drag_targets = {}
        scene = self.server.scene
        for node in self._nodes:
            if node.vertices is None:
                handle = scene.add_frame(node.name, show_axes=False)
            else:
                handle = scene.add_mesh_simple(
                    node.name,
                    vertices=node.vertices,
                    faces=node.faces,
                    color=node.color,
                    flat_shading=False,
                    opacity=self._robot_opacity_prop()
                    if node.in_robot
                    else OBJECT_OPACITY,
                )
                if node.in_robot:
                    drag_targets[node.link] = (handle, node.body_id)
            self._handles.append((node.body_id, handle))
        for box in scene_description.static_boxes:
            self._static.append(
                scene.add_box(
                    f"/objects/static/{box.name}",
                    dimensions=tuple(box.size),
                    color=box.color,
                    position=box.position,
                    opacity=OBJECT_OPACITY,
                )
            )
        self.drag.attach(drag_targets)
        self._node_bodies = np.array([n.body_id for n in self._nodes], dtype=np.intp)
        self._node_parents = np.array([n.parent_id for n in self._nodes], dtype=np.intp)
        self._nbody = scene_description.nbody
        self._sent_pos = np.full((len(self._nodes), 3), np.inf)
        self._sent_quat = np.full((len(self._nodes), 4), np.inf)
        self._last_refresh = 0.0
        self._sites = SiteTable.from_description(scene_description)

    def _robot_opacity_prop(self) -> float | None:
        return None if self.robot_opacity >= 1.0 else self.robot_opacity

    def set_robot_opacity(self, opacity: float) -> None:
        """Robot meshes' opacity in (0, 1] (1 = opaque)."""
        self.robot_opacity = opacity
        with self._lock, self.server.atomic():
            for node, (_, handle) in zip(self._nodes, self._handles, strict=True):
                if node.in_robot and node.vertices is not None:
                    handle.opacity = self._robot_opacity_prop()

    def _remove_bodies(self) -> None:
        for _, handle in reversed(self._handles):  # children before parents
            handle.remove()
        for handle in self._static:
            handle.remove()
        self._handles = []
        self._static = []

    def rebind(self) -> None:
        """Show the simulation's new scene: new meshes, same GUI (a call for what
        is already shown does nothing)."""
        if self.sim.scene_description.version == self._scene_version and self._handles:
            return
        self.drag.cancel()
        with self._lock:
            self._remove_bodies()
            self._build_bodies()
            self.overlays.set_stance((), None, 1.0)
            self.plots.clear()
            self.panel.on_rebind()
        for client in self.server.get_clients().values():
            self._aim_camera(client)  # the new scenario's default view
        log.info("3-D view rebound to scenario '%s'", self.sim.snapshot.scenario)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self.panel.on_connect(client)
        self._aim_camera(client)
        self._kick.set()  # stream at once, not after the unwatched period

    def _aim_camera(self, client: viser.ClientHandle) -> None:
        """The scenario's default camera (:func:`scenario_camera`)."""
        position, look_at = scenario_camera(self.sim.snapshot.scenario)
        client.camera.position = position
        client.camera.look_at = look_at
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.fov = CAMERA_FOV

    def resend_labels(self) -> None:
        """Resend the overlay text labels to each viewer (see
        :func:`~server.view.pose_streaming.resend_label_positions`)."""
        labels = [
            h
            for handles in self.overlays.nodes.values()
            for h in handles
            if isinstance(h, viser.LabelHandle) and h.visible
        ]
        resend_label_positions(self.server, labels)

    # -- the streaming thread --

    def start(self) -> None:
        self._stop.clear()
        self.drag.start()
        self.panel.scenarios.start()
        self._thread = threading.Thread(
            target=self._run, name="viser-stream", daemon=True
        )
        self._thread.start()

    def suspend(self) -> None:
        """Stop streaming and polling (an idle lab: no viewer is connected)."""
        self._awake.clear()
        self.panel.scenarios.awake.clear()

    def resume(self, note: str | None = None) -> None:
        """Stream again; ``note`` (plain text) shows in the status panel for
        :data:`WAKE_NOTE_SECONDS`."""
        if note:
            self._wake_note = (note, time.monotonic() + WAKE_NOTE_SECONDS)
        self.panel.scenarios.awake.set()
        self._awake.set()

    @property
    def suspended(self) -> bool:
        """The stream is suspended (:meth:`suspend`)."""
        return not self._awake.is_set()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._awake.set()
        self._kick.set()
        self.drag.stop(timeout)
        self.panel.scenarios.stop(timeout)
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        self.overlay_period = 1.0 / OVERLAY_HZ
        last = {
            "overlay": 0.0,
            "status": 0.0,
            "sample": 0.0,
            "push": 0.0,
            "labels": 0.0,
        }
        next_frame = time.monotonic()
        while not self._stop.is_set():
            if not self._awake.is_set():  # an idle lab: wait for a viewer
                self._awake.wait()
                next_frame = time.monotonic()
                continue
            start = time.monotonic()
            viewers = len(self.server.get_clients())
            self._follow_watchers(viewers > 0)
            rate = stream_rate(viewers) if viewers else UNWATCHED_HZ
            period = 1.0 / rate
            self.overlay_period = STREAM_HZ / (rate * OVERLAY_HZ)
            try:
                with self._lock, self.server.atomic():
                    if viewers:
                        self._iteration(start, last)
                    else:
                        self._unwatched_iteration(start, last)
            except Exception:  # a viewer hiccup must never stop the stream
                log.exception("Streaming a frame failed")
            self.frame_seconds = time.monotonic() - start
            self.busy_seconds = time.thread_time()
            next_frame += period
            delay = next_frame - time.monotonic()
            if delay > 0 and not self._kick.wait(delay):
                continue
            self._kick.clear()
            next_frame = time.monotonic()

    def _follow_watchers(self, watched: bool) -> None:
        """Tell the simulation when the first viewer comes or the last one goes."""
        if watched == self.watched:
            return
        try:
            self.sim.set_watched(watched)
        except BalanceLabError as exc:  # restarting: the next frame tries again
            log.debug("set_watched(%s) not taken: %s", watched, exc)
            return
        self.watched = watched

    def _unwatched_iteration(self, now: float, last: dict[str, float]) -> None:
        """No viewer: the plots' history (and the overlays' quantities it samples),
        nothing sent, no overlay moved (:data:`UNWATCHED_HZ`)."""
        if self.sim.scene_description.version != self._scene_version:
            self.rebind()
        frame = self.update_overlays(move=False)
        if frame is not None:
            self.plots.sample(frame, self.sim.snapshot.controller.candidate_potentials)
            last["sample"] = now

    def _iteration(self, now: float, last: dict[str, float]) -> None:
        if self.sim.scene_description.version != self._scene_version:
            self.rebind()  # the simulation loaded another scene
        self.push_frame()
        frame = None
        if now - last["overlay"] >= self.overlay_period:
            frame = self.update_overlays()
            last["overlay"] = now
        if frame is not None and now - last["sample"] >= 1.0 / SAMPLE_HZ:
            self.plots.sample(frame, self.sim.snapshot.controller.candidate_potentials)
            last["sample"] = now
        if now - last["push"] >= 1.0 / PUSH_HZ:
            self.plots.push()
            last["push"] = now
        if now - last["labels"] >= LABEL_PERIOD:
            self.resend_labels()
            last["labels"] = now
        if now - last["status"] >= 1.0 / STATUS_HZ:
            self.update_status()
            last["status"] = now

    def update_status(self) -> None:
        """The status panel (student words, server/view/panel/status_text.py) and
        the controls that mirror the simulation."""
        snap = self.sim.snapshot
        frame = self.last_frame
        self.panel.update_status(snap)
        margin = frame.margin if frame is not None else snap.controller.margin
        ratio = frame.margin_ratio if frame is not None else 0.0
        rows = status_rows(
            snap, margin, ratio, self.panel.scenarios.label_of(snap.scenario)
        )
        note = (
            " <span style='color:#57606a'>· controls need the lecture token</span>"
            if self.panel.gate.active
            else ""
        )
        wake = self._wake_note
        if wake is not None and time.monotonic() < wake[1]:
            note += (
                "<div style='color:#0969da;margin:0.2em 0'>"
                f"{html.escape(wake[0])}</div>"
            )
        self.status_html.content = status_html(snap, rows, note)

    def push_frame(self) -> None:
        """Send the node poses that changed since they were last sent (one batch).

        Poses are relative to the parent node. Every :data:`REFRESH_PERIOD` the
        tolerance drops to zero, so a robot that came to rest is shown exactly.
        """
        snap = self.sim.snapshot
        if len(snap.body_xpos) != self._nbody:
            return  # a model change is being rebound
        pos, quat = relative_poses(
            snap.body_xpos, snap.body_xquat, self._node_bodies, self._node_parents
        )
        now = time.monotonic()
        exact = now - self._last_refresh >= REFRESH_PERIOD
        if exact:
            self._last_refresh = now
        tol_p, tol_q = (1e-7, 1e-7) if exact else POSE_TOLERANCE
        moved_p = np.abs(pos - self._sent_pos).max(axis=1) > tol_p
        moved_q = np.abs(quat - self._sent_quat).max(axis=1) > tol_q
        with self.server.atomic():
            for k in np.flatnonzero(moved_p | moved_q):
                handle = self._handles[k][1]
                self._poses.write(
                    handle,
                    pos[k] if moved_p[k] else None,
                    quat[k] if moved_q[k] else None,
                )
        self._sent_pos[moved_p] = pos[moved_p]
        self._sent_quat[moved_q] = quat[moved_q]
        self.frames_sent += 1

    def update_overlays(self, move: bool = True) -> Frame | None:
        """Derive this instant's overlay quantities and (``move``) move the overlay
        nodes: with nobody watching they stay where they are (moving them was
        ≈ 1 ms of the 1.4 ms an unwatched refresh took); the first watched
        frame moves them."""
        sim = self.sim
        snap = sim.snapshot
        if len(snap.body_xpos) != self._nbody:
            return None
        ctrl = sim.controller_view()
        self.overlays.set_stance(ctrl.contacts, ctrl.giwc, ctrl.mass)
        frame = derive_frame(snap, self._sites, self.overlays.stance, float(ctrl.k_b))
        if move:
            with self.server.atomic():
                self.overlays.update(frame)
        self.last_frame = frame
        return frame
