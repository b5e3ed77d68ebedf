"""Teaching overlays in the 3-D view: the toggles, their legends, and the composer.

Each overlay has a GUI checkbox and a legend (:data:`SPECS`). The scene nodes are
created once by the parts, each in its own module:

* server/view/overlays/ground.py — CoM and its shadow, ZMPs, support polygon, CoM
  region, level sets of H and −k_b∇H;
* server/view/overlays/giwc_slice.py — the GIWC force slice;
* server/view/overlays/force_arrows.py — contact, hand and external force arrows,
  friction pyramids;
* server/view/overlays/floor_map.py — the magnified top view of the floor drawings;

drawn from pure geometry (server/view/overlays/geometry.py) and one
:class:`~server.view.overlays.frame.Frame` per refresh (server/view/overlays/frame.py).
:class:`Overlays` moves markers and arrows every refresh; the costly geometry (CoM
region + level sets, GIWC slice: a few ms each) is rebuilt only when its inputs
changed by more than a threshold, one piece per refresh, at most
:data:`REBUILD_HZ` times a second per piece.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from server.stability.contact_model import Contact
from server.stability.giwc import Giwc
from server.view.overlays.floor_map import FloorMap
from server.view.overlays.force_arrows import PUSH_AFTERGLOW, ForceArrows
from server.view.overlays.frame import Frame, Stance
from server.view.overlays.geometry import COLOURS, Rgb, hex_colour, slice_moment_at_com
from server.view.overlays.giwc_slice import SLICE_NEWTONS_PER_METRE, GiwcSliceOverlay
from server.view.overlays.ground import GroundOverlays
from server.view.overlays.nodes import MAP_SCALE, NodeRegistry

REBUILD_HZ = 2.0
"""Largest rebuild rate of each costly geometry piece [Hz]."""
WRENCH_FORCE_TOLERANCE = 5.0
"""Interaction force change [N] that triggers a rebuild of region and level sets."""
WRENCH_MOMENT_TOLERANCE = 4.0
"""Interaction moment change [N·m] that triggers a rebuild."""
SLICE_COM_TOLERANCE = 0.015
"""CoM displacement [m] that triggers a rebuild of the GIWC slice."""
DEFAULT_NEWTONS_PER_METRE = 1000.0
"""Default contact-force arrow scale [N/m] (a foot carries ≈ 440 N)."""
DEFAULT_PUSH_NEWTONS_PER_METRE = 300.0
"""Default push arrow scale [N/m] (pushes are tens to hundreds of N)."""
FALLEN_HIDDEN = frozenset(
    {
        "zmp",
        "support_polygon",
        "com_region",
        "feasible_region",
        "potential",
        "giwc_slice",
        "friction",
        "contact_forces",
    }
)
"""Overlays hidden while the robot lies fallen: they draw the controller's
contacts and forces, which then mean nothing (huge arrows into the sky)."""
DEFAULT_ROBOT_OPACITY = 0.5
"""The robot is drawn see-through by default: CoM and foot forces are inside it."""


@dataclass
class OverlaySpec:
    """One toggleable overlay: its GUI label, legend and default visibility."""

    key: str
    label: str
    legend: str
    """HTML (colour swatches and short words)."""
    visible: bool = True


def _swatch(colour: Rgb, text: str, shape: str = "■") -> str:
    return (
        f"<span style='color:{hex_colour(colour)};font-size:1.1em'>{shape}</span>"
        f"&nbsp;{text}"
    )


SPECS: tuple[OverlaySpec, ...] = (
    OverlaySpec(
        "com",
        "CoM and margin",
        _swatch(COLOURS["good"], "CoM, colour = stability margin", "●")
        + " (green large → "
        + _swatch(COLOURS["bad"], "none", "●")
        + "); shadow = its ground projection",
    ),
    OverlaySpec(
        "zmp",
        "ZMP",
        "posts where the feet's pressure is centred: "
        + _swatch(COLOURS["commanded"], "commanded (QP), thick", "▮")
        + " &nbsp; "
        + _swatch(COLOURS["measured"], "measured (F/T), thin and taller", "▮"),
    ),
    OverlaySpec(
        "support_polygon",
        "Support polygon",
        _swatch(COLOURS["support"], "hull of the feet on the ground", "▭"),
    ),
    OverlaySpec(
        "com_region",
        "CoM region",
        _swatch(
            COLOURS["region"], "static-equilibrium CoM positions under the hand forces"
        ),
    ),
    OverlaySpec(
        "feasible_region",
        "Feasible region (joints)",
        _swatch(
            COLOURS["feasible"],
            "CoM positions the joints can hold too, with Controller ▸ "
            "Actuation-aware sets on (off: the CoM region again)",
            "▭",
        ),
        visible=False,
    ),
    OverlaySpec(
        "potential",
        "Level sets of H",
        _swatch(COLOURS["good"], "H = 1.1 H<sub>min</sub>", "◯")
        + " … "
        + _swatch(COLOURS["bad"], "4 H<sub>min</sub>", "◯")
        + "; "
        + _swatch(COLOURS["gradient"], "−k<sub>b</sub>∇H [N] at the CoM", "➜"),
    ),
    OverlaySpec(
        "giwc_slice",
        "GIWC force slice",
        _swatch(COLOURS["slice"], "contact forces that can balance the robot")
        + f" (1 m = {SLICE_NEWTONS_PER_METRE:.0f} N); "
        + _swatch(COLOURS["slice_dot"], "required force", "●"),
    ),
    OverlaySpec(
        "friction",
        "Friction pyramids",
        _swatch(
            COLOURS["friction"],
            "|f<sub>t</sub>| ≤ μ f<sub>n</sub> at each balancing contact",
            "△",
        ),
        visible=False,
    ),
    OverlaySpec(
        "contact_forces",
        "Contact forces",
        "side by side: "
        + _swatch(COLOURS["commanded"], "commanded (QP), thin", "➜")
        + " &nbsp; "
        + _swatch(COLOURS["measured"], "measured (MuJoCo), thick", "➜")
        + " &nbsp; "
        + _swatch(COLOURS["interaction"], "expected at the hands", "➜"),
    ),
    OverlaySpec(
        "floor_map",
        f"Floor map ×{MAP_SCALE:g}",
        "the floor drawings magnified, seen from above (x forward, y left)",
    ),
    OverlaySpec(
        "external_forces",
        "External forces",
        _swatch(COLOURS["external"], "pushes and loads", "➜")
        + f" (a push that ended stays {PUSH_AFTERGLOW:g} s, fading) &nbsp; "
        + _swatch(COLOURS["drag"], "your shift-drag", "➜"),
    ),
)
"""Overlays in GUI order."""


class _Throttle:
    """At most ``rate`` triggers per second, and only when marked dirty."""

    def __init__(self, rate: float) -> None:
        self.period = 1.0 / rate
        self.last = -math.inf
        self.dirty = True

    def due(self, now: float) -> bool:
        return self.dirty and now - self.last >= self.period

    def done(self, now: float) -> None:
        self.last = now
        self.dirty = False


class Overlays:
    """All overlay scene nodes, created once; :meth:`update` moves them each frame."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.newtons_per_metre = DEFAULT_NEWTONS_PER_METRE
        """Scale of the contact-force arrows [N/m]."""
        self.push_newtons_per_metre = DEFAULT_PUSH_NEWTONS_PER_METRE
        """Scale of the push, drag and −k_b∇H arrows [N/m] (tens of N, not hundreds)."""
        self.visible = {spec.key: spec.visible for spec in SPECS}
        self.checkboxes: dict[str, viser.GuiCheckboxHandle] = {}
        self.on_robot_opacity: Callable[[float], None] | None = None
        """Called with the robot-opacity slider's value (set by the scene view)."""
        self.allowed: Callable[[int | None], bool] = lambda client_id: True
        """Whether a viewer may change the shared view (the lecture-token gate)."""
        self.controls: list[viser.GuiInputHandle] = []
        """The overlay tab's widgets (gated like the other controls)."""
        self.stance: Stance | None = None
        self._stance_key: object = None
        self._region_throttle = _Throttle(REBUILD_HZ)
        self._slice_throttle = _Throttle(REBUILD_HZ)
        self._region_wrench = np.full(6, np.inf)
        self._slice_inputs = (np.full(3, np.inf), np.full(3, np.inf))
        self.rebuilds = 0
        self.reg = NodeRegistry(server.scene)
        self.ground = GroundOverlays(self.reg)
        self.arrows = ForceArrows(self.reg)
        self.floor_map = FloorMap(self.reg)
        self.slice = GiwcSliceOverlay(self.reg)
        for handles in self.reg.nodes.values():
            for h in handles:
                h.visible = False

    @property
    def nodes(self) -> dict[str, list[viser.SceneNodeHandle]]:
        """Overlay key -> its scene nodes (map copies included)."""
        return self.reg.nodes

    # -- GUI --

    def build_gui(self) -> None:
        """Robot opacity, checkboxes with legends, arrow scale (current container)."""
        opacity = self._add_opacity_slider()
        self._add_checkboxes()
        contact_scale, push_scale = self._add_scale_sliders()
        self.controls = [opacity, *self.checkboxes.values(), contact_scale, push_scale]

    def _add_opacity_slider(self) -> viser.GuiInputHandle:
        """The robot opacity slider (drives :attr:`on_robot_opacity`)."""
        opacity = self.server.gui.add_slider(
            "Robot opacity",
            min=0.1,
            max=1.0,
            step=0.05,
            initial_value=DEFAULT_ROBOT_OPACITY,
            hint="See-through robot: the CoM and the contact forces are inside it.",
        )

        @opacity.on_update
        def _(event: viser.GuiEvent) -> None:
            if self.on_robot_opacity is not None and self.allowed(event.client_id):
                self.on_robot_opacity(float(event.target.value))

        return opacity

    def _add_checkboxes(self) -> None:
        """One checkbox per overlay of :data:`SPECS`, its legend below it."""
        gui = self.server.gui
        for spec in SPECS:
            box = gui.add_checkbox(spec.label, initial_value=spec.visible)
            gui.add_html(
                "<div style='font-size:0.8em;line-height:1.35;margin:-0.3em 0 0.35em "
                f"1.9em;color:#3d444d'>{spec.legend}</div>"
            )
            self.checkboxes[spec.key] = box

            def on_toggle(event: viser.GuiEvent, key: str = spec.key) -> None:
                if not self.allowed(event.client_id):
                    return
                self.set_visible(key, bool(event.target.value))

            box.on_update(on_toggle)

    def _add_scale_sliders(
        self,
    ) -> tuple[viser.GuiInputHandle, viser.GuiInputHandle]:
        """The contact and push arrow scales: how many newtons 1 m of arrow
        stands for (a drawing scale, not a stiffness)."""
        gui = self.server.gui
        contact_scale = gui.add_slider(
            "Contact arrows: 1 m = … N",
            min=100.0,
            max=4000.0,
            step=50.0,
            initial_value=self.newtons_per_metre,
            hint="Contact and hand forces: an arrow 1 m long stands for this many "
            "newtons (larger: shorter arrows).",
        )
        push_scale = gui.add_slider(
            "Push arrows: 1 m = … N",
            min=50.0,
            max=2000.0,
            step=25.0,
            initial_value=self.push_newtons_per_metre,
            hint="Pushes, loads, shift-drag and −k_b∇H: an arrow 1 m long stands "
            "for this many newtons.",
        )

        @contact_scale.on_update
        def _(event: viser.GuiEvent) -> None:
            if not self.allowed(event.client_id):
                return
            self.newtons_per_metre = float(event.target.value)

        @push_scale.on_update
        def _(event: viser.GuiEvent) -> None:
            if not self.allowed(event.client_id):
                return
            self.push_newtons_per_metre = float(event.target.value)

        return contact_scale, push_scale

    def set_visible(self, key: str, visible: bool) -> None:
        """Show or hide one overlay (its nodes follow on the next frame)."""
        if key not in self.visible:
            raise KeyError(f"Unknown overlay '{key}'; valid: {', '.join(self.visible)}")
        self.visible[key] = visible
        if visible:  # geometry may be stale: rebuild soon
            self._region_throttle.dirty = True
            self._slice_throttle.dirty = True

    def node_visible(self, key: str) -> bool:
        """Whether any scene node of the overlay is currently shown (tests)."""
        return any(bool(h.visible) for h in self.nodes[key])

    # -- stance --

    def set_stance(
        self, contacts: tuple[Contact, ...], giwc: Giwc | None, mass: float
    ) -> None:
        """Adopt the controller's contacts and GIWC (no-op when unchanged)."""
        key = (id(giwc), tuple(c.name for c in contacts))
        if key == self._stance_key:
            return
        self._stance_key = key
        if giwc is None or not contacts:
            self.stance = None
            return
        stance = Stance.from_contacts(contacts, giwc, mass)
        self.stance = stance
        self._region_throttle.dirty = True
        self._slice_throttle.dirty = True
        self._region_wrench = np.full(6, np.inf)
        # the map: the board sits beside the stance; its drawings are centred on
        # the optimum CoM position (the node frame of the map copies)
        focus = self.floor_map.set_stance(stance)
        self.ground.set_support(stance, focus)
        self.arrows.set_friction(contacts)

    # -- per frame --

    def update(self, frame: Frame) -> None:
        """Move markers and arrows to ``frame``; rebuild one stale geometry piece."""
        v = self.visible
        if v["com"]:
            self.ground.update_com(frame)
        if v["zmp"]:
            self.ground.update_zmp(frame)
        if v["potential"]:
            self.ground.update_gradient(frame, self.push_newtons_per_metre)
        if v["contact_forces"]:
            self.arrows.update_contacts(frame, self.newtons_per_metre)
        if v["external_forces"]:
            self.arrows.update_external(frame, self.push_newtons_per_metre)
        self._rebuild_one(frame)
        self._apply_visibility(frame.fallen)

    def _apply_visibility(self, fallen: bool = False) -> None:
        """A node is shown iff its overlay is on and it has content; map copies
        also need the floor map on; after a fall the controller's overlays
        (:data:`FALLEN_HIDDEN`) are hidden."""
        reg = self.reg
        map_on = self.visible["floor_map"] and self.stance is not None
        for key, handles in reg.nodes.items():
            on = self.visible[key] and (self.stance is not None or key == "com")
            on = on and not (fallen and key in FALLEN_HIDDEN)
            for h in handles:
                shown = on and reg.has_content.get(h.name, True)
                if h.name in reg.map_nodes:
                    shown = shown and map_on
                h.visible = shown

    # -- geometry rebuilds (costly; one per frame, throttled) --

    def _rebuild_one(self, frame: Frame) -> None:
        stance = self.stance
        if stance is None:
            return
        now = time.monotonic()
        w = frame.w_int_at_origin
        dw = np.abs(w - self._region_wrench)
        if (
            dw[:3].max() > WRENCH_FORCE_TOLERANCE
            or dw[3:].max() > WRENCH_MOMENT_TOLERANCE
        ):
            self._region_throttle.dirty = True
        moment = slice_moment_at_com(w, frame.com)
        last_moment, last_com = self._slice_inputs
        if (
            np.abs(moment - last_moment).max() > WRENCH_MOMENT_TOLERANCE
            or np.linalg.norm(frame.com - last_com) > SLICE_COM_TOLERANCE
        ):
            self._slice_throttle.dirty = True
        v = self.visible
        wants_region = v["com_region"] or v["potential"] or v["feasible_region"]
        if wants_region and self._region_throttle.due(now):
            if v["com_region"] or v["potential"]:
                self.ground.rebuild_region(stance, w)
            if v["feasible_region"]:
                self.ground.rebuild_feasible(stance, w)
            self._region_wrench = w.copy()
            self._region_throttle.done(now)
            self.rebuilds += 1
        elif self.visible["giwc_slice"] and self._slice_throttle.due(now):
            self.slice.rebuild(stance, frame, moment)
            self._slice_inputs = (moment, frame.com.copy())
            self._slice_throttle.done(now)
            self.rebuilds += 1
