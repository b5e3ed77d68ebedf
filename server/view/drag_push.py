"""Drag-to-push: shift + drag on a robot link pulls it with a spring, like MuJoCo's
simulate viewer (``mjv_applyPerturbForce``).

viser reports a drag on a scene node with the grabbed point (``start_position``,
world) and the pointer projected on the camera-aligned plane through the point
grabbed at drag start (``end_position``). The grabbed point is frozen in the link's
frame at drag start; from then on, at :data:`PUSH_HZ`, the spring force

    F = k (p_pointer − p_grab) − c ṗ_grab,   |F| ≤ F_max

(p_grab from the newest snapshot's link pose, ṗ_grab by finite differences of
simulated time) is sent to the simulation with
an :class:`~server.sim.commands.AddForce` (source ``drag``, replacing the previous
one), and removed with ``ClearForces("drag")`` when the drag ends. Plain drags are not
bound, so they still orbit the camera.

Callbacks only record the pointer (they run on viser's event loop and must not
block); a small worker thread does the physics and the submits. One drag at a time:
a new drag, from any viewer, takes over.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import viser

from server.core.errors import BalanceLabError
from server.core.types import FloatArray
from server.sim.commands import AddForce, ClearForces
from server.sim.handle import SimulationHandle
from server.view.overlays.geometry import COLOURS, point_in_body, point_in_world
from server.view.overlays.nodes import LABEL_SCALE

log = logging.getLogger(__name__)

PUSH_HZ = 30.0
"""Rate at which the spring force is recomputed and sent [Hz]."""
RETRY_PERIOD = 0.25
"""Wait before retrying a release the simulation refused (busy) [s]."""
MODIFIER = "shift"
"""Key that turns a drag on a link into a push (plain drag orbits)."""
DEFAULT_STIFFNESS = 600.0
"""k [N/m]: 0.5 m of pull gives 300 N."""
DEFAULT_DAMPING = 60.0
"""c [N·s/m] on the grabbed point's velocity."""
MAX_FORCE = 600.0
"""F_max [N]: the spring is capped (about 2/3 of TALOS's weight)."""


def spring_force(
    target: npt.ArrayLike,
    grabbed: npt.ArrayLike,
    grabbed_velocity: npt.ArrayLike,
    stiffness: float,
    damping: float,
    max_force: float = MAX_FORCE,
) -> FloatArray:
    """(3,) F = k (target − grabbed) − c v, scaled down to |F| ≤ max_force [N]."""
    f = stiffness * (np.asarray(target, float) - np.asarray(grabbed, float))
    f -= damping * np.asarray(grabbed_velocity, float)
    norm = float(np.linalg.norm(f))
    if norm > max_force:
        f *= max_force / norm
    return f


@dataclass
class _Grab:
    """The drag in progress."""

    client_id: int
    link: str
    body_id: int
    local_point: FloatArray
    """(3,) grabbed point in the link frame [m]."""
    target: FloatArray
    """(3,) pointer on the drag plane, world [m]."""
    last_point: FloatArray | None = None
    last_time: float = math.nan
    velocity: FloatArray | None = None


class DragPush:
    """Shift-drag on robot links applies a capped spring force, drawn as an arrow."""

    def __init__(
        self,
        server: viser.ViserServer,
        get_sim: Callable[[], SimulationHandle],
        newtons_per_metre: Callable[[], float],
    ) -> None:
        self.server = server
        self._get_sim = get_sim
        self._npm = newtons_per_metre
        self.stiffness = DEFAULT_STIFFNESS
        self.damping = DEFAULT_DAMPING
        self.max_force = MAX_FORCE
        self._lock = threading.Lock()
        self._grab: _Grab | None = None
        self._released = False
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._links: dict[str, tuple[str, int]] = {}
        self.pushes_sent = 0
        self.allowed: Callable[[int], bool] = lambda client_id: True
        """Whether a viewer may push (the lecture-token gate sets this)."""
        self.last_force = np.zeros(3)
        scene = server.scene
        self._spring = scene.add_line_segments(
            "/drag/spring",
            np.zeros((1, 2, 3)),
            colors=COLOURS["drag"],
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        self._arrow = scene.add_arrows(
            "/drag/force",
            np.zeros((1, 2, 3)),
            colors=COLOURS["drag"],
            shaft_radius=0.014,
            head_radius=0.032,
            head_length=0.07,
            visible=False,
        )
        self._label = scene.add_label(
            "/drag/label",
            "",
            anchor="bottom-left",
            visible=False,
            font_screen_scale=LABEL_SCALE,
        )
        server.on_client_disconnect(self._on_disconnect)

    # -- binding --

    def attach(self, handles: Mapping[str, tuple[viser.MeshHandle, int]]) -> None:
        """Bind shift-drag on each robot link mesh: link name -> (handle, body id)."""
        self._links = {}
        for link, (handle, body_id) in handles.items():
            self._links[handle.name] = (link, body_id)
            handle.on_drag("left", modifier=MODIFIER)(self._on_drag)

    async def _on_drag(self, event: viser.SceneNodeDragEvent) -> None:
        entry = self._links.get(event.target.name)
        if entry is None:
            return
        pointer = np.asarray(event.end_position, dtype=float)
        with self._lock:
            if event.phase == "start":
                if not self.allowed(event.client_id):
                    return
                link, body_id = entry
                snap = self._get_sim().snapshot
                if body_id >= len(snap.body_xpos):
                    return
                local = point_in_body(
                    snap.body_xpos[body_id],
                    snap.body_xquat[body_id],
                    event.start_position,
                )
                self._grab = _Grab(event.client_id, link, body_id, local, pointer)
                self._released = False
                self._wake.set()
            elif self._grab is not None and self._grab.client_id == event.client_id:
                self._grab.target = pointer
                if event.phase == "end":
                    self._grab = None
                    self._released = True
                    self._wake.set()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            if self._grab is not None and self._grab.client_id == client.client_id:
                self._grab = None
                self._released = True
                self._wake.set()

    def cancel(self) -> None:
        """End any drag (e.g. before the simulation is replaced)."""
        with self._lock:
            self._grab = None
            self._released = True
        self._wake.set()

    # -- worker --

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="drag-push", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        period = 1.0 / PUSH_HZ
        while not self._stop.is_set():
            with self._lock:
                grab, released = self._grab, self._released
                self._released = False
            try:
                if released:
                    try:
                        self._release()
                    except BaseException:
                        # the push must not outlive the drag: retry until it is
                        # cleared (e.g. the command pipe was full), unless a new
                        # grab took over (its own push replaces the force)
                        with self._lock:
                            if self._grab is None:
                                self._released = True
                        raise
                if grab is None:
                    self._wake.wait(1.0)
                    self._wake.clear()
                    continue
                self._push(grab)
            except BalanceLabError as exc:
                log.warning("Drag push refused: %s", exc)
                self._stop.wait(RETRY_PERIOD)
            except Exception:  # the worker must survive a bad frame
                log.exception("Drag push failed")
            self._stop.wait(period)

    def _push(self, grab: _Grab) -> None:
        sim = self._get_sim()
        snap = sim.snapshot
        if grab.body_id >= len(snap.body_xpos):
            return
        point = point_in_world(
            snap.body_xpos[grab.body_id],
            snap.body_xquat[grab.body_id],
            grab.local_point,
        )
        dt = snap.time - grab.last_time
        if grab.last_point is not None and dt > 1e-4:
            velocity = (point - grab.last_point) / dt
            grab.velocity = (
                velocity if grab.velocity is None else 0.5 * (grab.velocity + velocity)
            )
        elif not dt >= 0:  # reset or first sample
            grab.velocity = None
        grab.last_point, grab.last_time = point, snap.time
        v = np.zeros(3) if grab.velocity is None else grab.velocity
        force = spring_force(
            grab.target, point, v, self.stiffness, self.damping, self.max_force
        )
        link, local = grab.link, grab.local_point.copy()
        fx, fy, fz = (float(x) for x in force)
        px, py, pz = (float(x) for x in local)
        sim.run(
            AddForce(
                link,
                (fx, fy, fz),
                point=(px, py, pz),
                source="drag",
                replaces=("drag",),
            )
        )
        self.pushes_sent += 1
        self.last_force = force
        self._draw(point, grab.target, force)

    def _release(self) -> None:
        self._get_sim().run(ClearForces("drag"))
        self.last_force = np.zeros(3)
        with self.server.atomic():
            self._spring.visible = False
            self._arrow.visible = False
            self._label.visible = False

    def _draw(self, point: FloatArray, target: FloatArray, force: FloatArray) -> None:
        npm = max(self._npm(), 1.0)
        tip = point + force / npm
        with self.server.atomic():
            self._spring.points = np.array([[point, target]], dtype=np.float32)
            self._arrow.points = np.array([[point, tip]], dtype=np.float32)
            self._label.text = f"drag {np.linalg.norm(force):.0f} N"
            self._label.position = np.round(tip, 3)
            self._spring.visible = True
            self._arrow.visible = bool(np.linalg.norm(force) > 1.0)
            self._label.visible = True
