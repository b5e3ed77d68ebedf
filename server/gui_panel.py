"""The control panel of the 3-D view: status, simulation, controller, forces, lessons.

Every action goes through the same :class:`~server.simulation.Simulation` methods as
the JSON API (``sim.submit(lambda s: ...)``), so each button has an endpoint:

==========================  ==============================================
GUI                         JSON API
==========================  ==============================================
Pause / Resume, Reset       ``POST /api/pause``, ``/api/resume``, ``/api/reset``
Speed                       ``POST /api/simulation {"realtime_factor": x}``
Mode, gains                 ``POST /api/controller {"mode": …, "gains": {…}}``
Force sliders, presets      ``POST /api/forces``, ``DELETE /api/forces``
Shift-drag                  ``POST /api/forces`` (source ``drag``)
==========================  ==============================================

Layout: a status block on top, then tabs — *Controls* (one folder per concern,
each built by one ``build_*`` method; :meth:`ControlPanel.add_folder` adds more,
e.g. scenario and contact-switch buttons), *Overlays*, *Plots*, *Lessons*. The
folder "Scenario & contacts" is reserved for the scenario picker and the contact
switch buttons (:attr:`ControlPanel.scenario_folder`); until they exist it holds
:attr:`ControlPanel.scenario_placeholder`.

GUI state is shared by all viewers (one simulation, one panel); only the camera is
per viewer. Callbacks act only on user events (``event.client`` set), so the panel
can mirror changes made through the API without echoing them back.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from server import external_forces
from server.balance_controller import MODES
from server.errors import BalanceLabError
from server.lessons import all_lessons, exercise_for
from server.overlays import Frame, hex_colour, margin_colour
from server.simulation import Simulation
from server.snapshot import StateSnapshot

log = logging.getLogger(__name__)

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
GAINS = (
    ("com_stiffness_xy", "CoM stiffness [N/m]", 0.0, 5000.0, 50.0),
    ("com_damping_xy", "CoM damping [N·s/m]", 0.0, 2000.0, 10.0),
    ("hand_stiffness", "Hand stiffness [N/m]", 0.0, 2000.0, 10.0),
)
"""(gain name, label, min, max, step) of the gain sliders."""
STATUS_COLOURS = {"standing": "#1a7f37", "fallen": "#cf222e", "paused": "#9a6700"}


def gui_force_source(body: str) -> str:
    """Source tag of the force the sliders put on ``body`` (one per body)."""
    return f"gui:{body}"


class ControlPanel:
    """All GUI controls; reads the current simulation through ``get_sim``."""

    def __init__(
        self,
        server: viser.ViserServer,
        get_sim: Callable[[], Simulation],
        build_overlays: Callable[[], None],
        build_plots: Callable[[viser.GuiFolderHandle], None],
        drag_settings: Any,
    ) -> None:
        self.server = server
        self._get_sim = get_sim
        self._drag = drag_settings
        gui = server.gui
        gui.configure_theme(
            control_width="large", show_share_button=False, brand_color=(31, 111, 235)
        )
        self.build_status()
        self.tabs = gui.add_tab_group()
        self.tab_controls = self.tabs.add_tab("Controls", viser.Icon.ADJUSTMENTS)
        self.tab_overlays = self.tabs.add_tab("Overlays", viser.Icon.LAYERS_INTERSECT)
        self.tab_plots = self.tabs.add_tab("Plots", viser.Icon.CHART_LINE)
        self.tab_lessons = self.tabs.add_tab("Lessons", viser.Icon.SCHOOL)
        with self.tab_controls:
            self.build_simulation_folder()
            self.build_controller_folder()
            self.build_forces_folder()
            self.build_scenario_folder()
        with self.tab_overlays:
            build_overlays()
        with self.tab_plots:
            plots_folder = gui.add_folder("Last 10 s")
            with plots_folder:
                build_plots(plots_folder)
        with self.tab_lessons:
            self.build_lessons_folder()

    @property
    def sim(self) -> Simulation:
        return self._get_sim()

    # -- helpers --

    def add_folder(
        self, label: str, build: Callable[[], None], tab: str = "Controls"
    ) -> viser.GuiFolderHandle:
        """A new folder at the end of a tab, filled by ``build()`` (extension point)."""
        container = {
            "Controls": self.tab_controls,
            "Overlays": self.tab_overlays,
            "Plots": self.tab_plots,
            "Lessons": self.tab_lessons,
        }[tab]
        with container:
            folder = self.server.gui.add_folder(label)
            with folder:
                build()
        return folder

    def _run(
        self, event: viser.GuiEvent, what: str, command: Callable[[Simulation], Any]
    ) -> bool:
        """Submit ``command``; tell the clicking viewer if it was refused."""
        try:
            self.sim.submit(command)
            return True
        except BalanceLabError as exc:
            self._notify(event, f"{what} refused", str(exc))
        except Exception as exc:  # a GUI click must not kill the callback thread
            log.exception("GUI action %s failed", what)
            self._notify(event, f"{what} failed", repr(exc))
        return False

    @staticmethod
    def _notify(event: viser.GuiEvent, title: str, body: str) -> None:
        if event.client is not None:
            event.client.add_notification(
                title, body, color="red", auto_close_seconds=6.0
            )

    # -- folders --

    def build_status(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Status"):
            self.status_html = gui.add_html("<i>starting…</i>")
            gui.add_markdown(
                "**Shift + drag** a link to push it · plain drag orbits the camera"
            )

    def build_simulation_folder(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Simulation"):
            row = gui.add_button_group("Run", ("Pause", "Resume", "Reset"))
            self.speed = gui.add_slider(
                "Speed (real-time factor)",
                min=0.0,
                max=4.0,
                step=0.05,
                initial_value=float(self.sim.target_rtf),
                hint="Simulated seconds per wall second; 0 = as fast as possible.",
            )

        @row.on_click
        def _(event: viser.GuiEvent) -> None:
            choice = event.target.value
            if choice == "Pause":
                self._run(event, "Pause", lambda s: s.set_paused(True))
            elif choice == "Resume":
                self._run(event, "Resume", lambda s: s.set_paused(False))
            elif choice == "Reset":
                self._run(event, "Reset", lambda s: s.reset())

        @self.speed.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            value = float(event.target.value)
            self._run(event, "Speed", lambda s: s.set_realtime_factor(value))

    def build_controller_folder(self) -> None:
        gui = self.server.gui
        ctrl = self.sim.balance_controller
        with gui.add_folder("Controller"):
            self.mode = gui.add_dropdown(
                "Mode",
                MODES,
                initial_value=ctrl.mode,
                hint="giwc: the paper's GIWC potential (eq. 15); com_compliance: a "
                "spring to a fixed CoM (ref. [5]).",
            )
            self.gain_sliders: dict[str, viser.GuiSliderHandle] = {}
            for name, label, lo, hi, step in GAINS:
                self.gain_sliders[name] = gui.add_slider(
                    label, lo, hi, step, float(getattr(ctrl.gains, name))
                )

        @self.mode.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            mode = str(event.target.value)
            self._run(event, "Mode", lambda s: s.balance_controller.set_mode(mode))

        for name, slider in self.gain_sliders.items():

            def on_gain(event: viser.GuiEvent, name: str = name) -> None:
                if event.client is None:
                    return
                change = {name: float(event.target.value)}
                self._run(
                    event, "Gain", lambda s: s.balance_controller.set_gains(change)
                )

            slider.on_update(on_gain)

    def build_forces_folder(self) -> None:
        gui = self.server.gui
        aliases = tuple(external_forces.BODY_ALIASES)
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
            actions = gui.add_button_group(
                "Force", ("Apply", "Clear body", "Clear all")
            )
            gui.add_markdown("**Presets**")
            box = gui.add_button("25 kg box in the hands", icon=viser.Icon.BOX)
            table = gui.add_button("80 N table push", icon=viser.Icon.TABLE)
            push = gui.add_button("Push from behind", icon=viser.Icon.HAND_STOP)
            self.drag_stiffness = gui.add_slider(
                "Shift-drag spring [N/m]",
                50.0,
                3000.0,
                50.0,
                float(self._drag.stiffness),
            )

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

        @actions.on_click
        def _(event: viser.GuiEvent) -> None:
            choice = event.target.value
            if choice == "Apply":
                self.apply_slider_force(event)
            elif choice == "Clear body":
                source = gui_force_source(self.force_body.value)
                self._run(event, "Clear", lambda s: s.clear_forces(source=source))
                for slider in self.force_sliders:
                    slider.value = 0.0
            else:
                self._run(event, "Clear all", lambda s: s.clear_forces())
                for slider in self.force_sliders:
                    slider.value = 0.0

        @box.on_click
        def _(event: viser.GuiEvent) -> None:
            half = np.array([0.0, 0.0, BOX_FORCE / 2])
            self._run(event, "Box preset", _hands_preset(half))

        @table.on_click
        def _(event: viser.GuiEvent) -> None:
            half = np.array([TABLE_FORCE / 2, 0.0, 0.0])
            self._run(event, "Table preset", _hands_preset(half))

        @push.on_click
        def _(event: viser.GuiEvent) -> None:
            self._run(
                event,
                "Push",
                lambda s: s.add_force(
                    "torso",
                    [PUSH_FORCE, 0.0, 0.0],
                    duration=PUSH_DURATION,
                    source="preset:push",
                    replace_same_source=True,
                ),
            )

        @self.drag_stiffness.on_update
        def _(event: viser.GuiEvent) -> None:
            self._drag.stiffness = float(event.target.value)

    def apply_slider_force(self, event: viser.GuiEvent) -> None:
        """The sliders' force on the chosen body (replacing its previous one)."""
        body = str(self.force_body.value)
        force = [float(s.value) for s in self.force_sliders]
        duration = float(self.force_duration.value) or None
        source = gui_force_source(body)
        if not any(force):
            self._run(event, "Clear", lambda s: s.clear_forces(source=source))
            return
        self._run(
            event,
            "Force",
            lambda s: s.add_force(
                body,
                force,
                duration=duration,
                source=source,
                replace_same_source=True,
            ),
        )

    def build_scenario_folder(self) -> None:
        gui = self.server.gui
        self.scenario_folder = gui.add_folder("Scenario & contacts")
        with self.scenario_folder:
            self.scenario_placeholder = gui.add_markdown(
                "The scenario picker and the contact-switch buttons arrive with the "
                "scenarios. Until then the lab runs the scenario it was started "
                "with (`--scenario`)."
            )

    def build_lessons_folder(self) -> None:
        gui = self.server.gui
        lessons = all_lessons()
        titles = tuple(lesson.title for lesson in lessons)
        current = exercise_for(self.sim.snapshot.scenario)
        with gui.add_folder("Lessons"):
            self.lesson_pick = gui.add_dropdown(
                "Topic",
                titles,
                initial_value=current.title if current else titles[0],
            )
            first = current or lessons[0]
            self.lesson_text = gui.add_markdown(first.text)

        @self.lesson_pick.on_update
        def _(event: viser.GuiEvent) -> None:
            for lesson in lessons:
                if lesson.title == event.target.value:
                    self.lesson_text.content = lesson.text

    # -- refresh (streaming thread) --

    def update_status(self, snap: StateSnapshot, frame: Frame | None) -> None:
        """Status block and widgets that mirror the simulation (4 Hz)."""
        ctrl = snap.controller
        reason = f" — {snap.fall_reason}" if snap.fall_reason else ""
        target = snap.target_realtime_factor
        target_text = "max" if target == 0 else f"{target:g}"
        margin = frame.margin if frame is not None else ctrl.get("margin")
        ratio = frame.margin_ratio if frame is not None else 0.0
        if margin is None or not math.isfinite(float(margin)):
            margin_text = "outside the GIWC"
        else:
            margin_text = f"{float(margin):.0f} N ({100 * ratio:.0f} % of best)"
        balancing = ", ".join(ctrl.get("balancing", [])) or "—"
        interacting = ", ".join(ctrl.get("interacting", [])) or "—"
        tick = ctrl.get("tick_us")
        forces = ", ".join(
            f"{f['body']} {np.linalg.norm(f['force']):.0f} N" for f in snap.forces
        )
        rows = [
            ("scenario", snap.scenario),
            ("sim time", f"{snap.time:.2f} s"),
            ("real-time factor", f"{snap.realtime_factor:.2f} (target {target_text})"),
            (
                "controller",
                f"{ctrl.get('mode', '?')} · QP {ctrl.get('qp_status', '?')}",
            ),
            ("tick", f"{tick:.0f} µs" if isinstance(tick, float) else "—"),
            ("balancing on", balancing),
            ("interacting", interacting),
            (
                "margin",
                f"<span style='color:{hex_colour(margin_colour(ratio))}'>●</span> "
                + margin_text,
            ),
            ("forces", forces or "none"),
        ]
        table = "".join(
            f"<tr><td style='padding-right:0.8em;color:#57606a;white-space:nowrap'>"
            f"{k}</td><td><code>{v}</code></td></tr>"
            for k, v in rows
        )
        colour = STATUS_COLOURS.get(snap.status, "#57606a")
        self.status_html.content = (
            f"<div style='font-size:0.85em'>"
            f"<b style='color:{colour};font-size:1.15em'>● {snap.status.upper()}</b>"
            f"{reason}<table>{table}</table></div>"
        )
        # mirror API-made changes (programmatic sets do not trigger our actions)
        mode = ctrl.get("mode")
        if mode in MODES and self.mode.value != mode:
            self.mode.value = mode
        if abs(self.speed.value - target) > 1e-9 and target <= 4.0:
            self.speed.value = target
        gains = self.sim.balance_controller.gains
        for name, slider in self.gain_sliders.items():
            value = float(getattr(gains, name))
            if abs(slider.value - value) > 1e-9 and slider.min <= value <= slider.max:
                slider.value = value

    def on_rebind(self, sim: Simulation) -> None:
        """A new simulation (scenario) is shown: offer its exercise."""
        lesson = exercise_for(sim.snapshot.scenario)
        if lesson is not None:
            self.lesson_pick.value = lesson.title
            self.lesson_text.content = lesson.text


def _hands_preset(half: np.ndarray) -> Callable[[Simulation], None]:
    """Both hands get ``half`` (3,) [N], replacing any earlier hand preset."""

    def command(s: Simulation) -> None:
        s.add_force("left_hand", half, source="preset:hands", replace_same_source=True)
        s.add_force("right_hand", half, source="preset:hands")

    return command
