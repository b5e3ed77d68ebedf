"""The "External forces" folder of the control panel: sliders, presets, drag spring.

Each widget runs the same commands (server/sim/commands.py) as
``POST /api/forces`` / ``DELETE /api/forces``: the sliders put one force per body
(source ``gui:<body>``, replacing the previous one), the presets replace their own
earlier force (sources ``preset:hands``, ``preset:push``).

The sliders show the force that acts: :meth:`ForceControls.mirror` (4 Hz, from the
simulation's state) sets them to the ``gui:<body>`` force of the chosen body — or
zero — whenever that differs from what the panel last put there (a reset, a
scenario load, ``DELETE /api/forces``, a duration that ran out) and after every
reset or scenario load. The commands are built from the server-side slider
values, which only accepted client updates change (server/view/gui_guard.py).
"""

from __future__ import annotations

import threading

import viser

from server.sim.commands import AddForce, AddForces, ClearForces
from server.sim.values import StateSnapshot
from server.view.panel.context import PanelContext

Vector = tuple[float, float, float]
ZERO: Vector = (0.0, 0.0, 0.0)

FORCE_RANGE = 500.0
"""Force sliders span ±this [N]."""
BOX_FORCE = -245.0
"""The paper's 25 kg box: −m g = −245 N in z, split over both hands."""
TABLE_FORCE = -80.0
"""Table push reaction: −80 N in x on the hands, split over both."""
PUSH_FORCE = 300.0
"""Push from behind: +300 N in x at the torso…"""
PUSH_DURATION = 0.1
"""…for 0.1 s."""


def gui_force_source(body: str) -> str:
    """Source tag of the force the sliders put on ``body`` (one per body)."""
    return f"gui:{body}"


class ForceControls:
    """Force sliders on a chosen body, apply/clear, presets, the drag spring."""

    def __init__(self, panel: PanelContext) -> None:
        self.panel = panel
        self._lock = threading.Lock()
        """Held while a slider command runs and its result is recorded."""
        self._put: dict[str, Vector] = {}
        """Body -> the ``gui:<body>`` force the panel last put (absent: none)."""
        self._seen = (-1, "")
        """(step, scenario) of the last mirrored state: a reset lowers the step."""

    def build(self) -> None:
        """The folder's widgets, in the current GUI container."""
        self._build_widgets()
        self.panel.gate.gate(
            self.force_body,
            *self.force_sliders,
            self.force_duration,
            self.force_live,
            self.apply_button,
            self.clear_button,
            self.box_button,
            self.table_button,
            self.push_button,
            self.drag_stiffness,
        )
        self._bind_sliders()
        self._bind_buttons()

    def _build_widgets(self) -> None:
        """The body dropdown, force sliders, duration, buttons and drag spring."""
        gui = self.panel.server.gui
        aliases = tuple(self.panel.sim.scene_description.body_aliases)
        with gui.add_folder("External forces"):
            self.force_body = gui.add_dropdown(
                "Body", aliases, initial_value="right_hand"
            )
            self.force_sliders = [
                gui.add_slider(
                    f"F{axis} [N]",
                    -FORCE_RANGE,
                    FORCE_RANGE,
                    5.0,
                    0.0,
                    hint=f"World {axis} axis (x forward, y left, z up).",
                )
                for axis in "xyz"
            ]
            self.force_duration = gui.add_number(
                "Duration [s]",
                0.0,
                min=0.0,
                max=60.0,
                step=0.1,
                hint="0 = until cleared",
            )
            self.force_live = gui.add_checkbox(
                "Apply while sliding", True, hint="Off: only the Apply button applies."
            )
            # separate buttons, not a button group: viser cannot disable groups
            self.apply_button = gui.add_button("Apply force", icon=viser.Icon.CHECK)
            self.clear_button = gui.add_button("Clear all forces", icon=viser.Icon.X)
            gui.add_markdown("**Presets**")
            self.box_button = gui.add_button(
                "25 kg box in the hands", icon=viser.Icon.BOX
            )
            self.table_button = gui.add_button("80 N table push", icon=viser.Icon.TABLE)
            self.push_button = gui.add_button(
                "Push from behind", icon=viser.Icon.HAND_STOP
            )
            self.drag_stiffness = gui.add_slider(
                "Shift-drag spring [N/m]",
                50.0,
                3000.0,
                50.0,
                float(self.panel.drag_settings.stiffness),
            )

    def _bind_sliders(self) -> None:
        """Live sliders, the body dropdown (zeroes them) and the drag spring."""

        def on_slider(event: viser.GuiEvent) -> None:
            if event.client is not None and self.force_live.value:
                self.apply_slider_force(event)

        for slider in self.force_sliders:
            slider.on_update(on_slider)

        @self.force_body.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            # the sliders show what the sliders put on the newly chosen body
            self._show(self._put.get(str(event.target.value), ZERO))

        @self.drag_stiffness.on_update
        def _(event: viser.GuiEvent) -> None:
            if not self.panel.gate.allowed(event.client_id):
                return
            self.panel.drag_settings.stiffness = float(event.target.value)

    def _bind_buttons(self) -> None:
        """Apply, clear and the three presets."""

        @self.apply_button.on_click
        def _(event: viser.GuiEvent) -> None:
            self.apply_slider_force(event)

        @self.clear_button.on_click
        def _(event: viser.GuiEvent) -> None:
            with self._lock:
                if self.panel.run(event, "Clear all", ClearForces()):
                    self._put.clear()
                    self._show(ZERO)

        @self.box_button.on_click
        def _(event: viser.GuiEvent) -> None:
            half = (0.0, 0.0, BOX_FORCE / 2)
            self.panel.run(event, "Box preset", self._hands_preset(half))

        @self.table_button.on_click
        def _(event: viser.GuiEvent) -> None:
            half = (TABLE_FORCE / 2, 0.0, 0.0)
            self.panel.run(event, "Table preset", self._hands_preset(half))

        @self.push_button.on_click
        def _(event: viser.GuiEvent) -> None:
            self.panel.run(
                event,
                "Push",
                AddForce(
                    "torso",
                    (PUSH_FORCE, 0.0, 0.0),
                    duration=PUSH_DURATION,
                    source="preset:push",
                    replaces=("preset:push",),
                ),
            )

    def _hands_preset(self, half: tuple[float, float, float]) -> AddForces:
        """Every hand gets ``half`` [N], replacing any earlier hand preset."""
        source = "preset:hands"
        hands = [
            name
            for name, kind in self.panel.sim.scene_description.end_effectors
            if kind == "hand"
        ]
        return AddForces(
            tuple(AddForce(h, half, source=source, replaces=(source,)) for h in hands)
        )

    def apply_slider_force(self, event: viser.GuiEvent) -> None:
        """The sliders' force on the chosen body (replacing its previous one).

        Built from the server-side values; if the simulation refuses it, the
        sliders go back to what acts.
        """
        with self._lock:
            body = str(self.force_body.value)
            fx, fy, fz = (float(s.value) for s in self.force_sliders)
            force = (fx, fy, fz)
            duration = float(self.force_duration.value) or None
            source = gui_force_source(body)
            if not any(force):
                if self.panel.run(event, "Clear", ClearForces(source)):
                    self._put.pop(body, None)
                return
            command = AddForce(
                body, force, duration=duration, source=source, replaces=(source,)
            )
            if self.panel.run(event, "Force", command):
                self._put[body] = force
            elif self.panel.gate.allowed(event.client_id):
                self._show(self._put.get(body, ZERO))

    def mirror(self, snap: StateSnapshot) -> None:
        """Set the sliders from the simulation's forces when those changed by
        themselves (see the module docstring); called from the status refresh."""
        if not self._lock.acquire(blocking=False):
            return  # a slider command is running: its result is recorded first
        try:
            acting = {
                f.body: f.force
                for f in snap.forces
                if f.source == gui_force_source(f.body)
            }
            restarted = snap.step < self._seen[0] or snap.scenario != self._seen[1]
            self._seen = (snap.step, snap.scenario)
            if acting == self._put and not restarted:
                return
            self._put = {body: tuple(map(float, f)) for body, f in acting.items()}  # type: ignore[misc]
            self._show(self._put.get(str(self.force_body.value), ZERO))
        finally:
            self._lock.release()

    def _show(self, force: Vector) -> None:
        """Set the sliders (programmatic: the callbacks take no action)."""
        for slider, value in zip(self.force_sliders, force, strict=True):
            if slider.value != value:
                slider.value = value
