"""The "External forces" folder of the control panel: sliders, presets, drag spring.

Each widget runs the same commands (server/sim/commands.py) as
``POST /api/forces`` / ``DELETE /api/forces``: the sliders put one force per body
(source ``gui:<body>``, replacing the previous one), the presets replace their own
earlier force (sources ``preset:hands``, ``preset:push``).
"""

from __future__ import annotations

import viser

from server.sim.commands import AddForce, AddForces, ClearForces
from server.view.panel.context import PanelContext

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
            for slider in self.force_sliders:  # programmatic: no callback action
                slider.value = 0.0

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
            self.panel.run(event, "Clear all", ClearForces())
            for slider in self.force_sliders:
                slider.value = 0.0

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
        """The sliders' force on the chosen body (replacing its previous one)."""
        body = str(self.force_body.value)
        fx, fy, fz = (float(s.value) for s in self.force_sliders)
        force = (fx, fy, fz)
        duration = float(self.force_duration.value) or None
        source = gui_force_source(body)
        if not any(force):
            self.panel.run(event, "Clear", ClearForces(source))
            return
        self.panel.run(
            event,
            "Force",
            AddForce(body, force, duration=duration, source=source, replaces=(source,)),
        )
