"""The control panel of the 3-D view: status, simulation, controller, forces, lessons.

Every action is the same command (server/sim/commands.py) as the JSON API's, run
through the simulation's handle, so each button has an endpoint:

==========================  ==============================================
GUI                         JSON API
==========================  ==============================================
Pause ⇄ Resume, Reset      ``POST /api/pause``, ``/api/resume``, ``/api/reset``
Speed                       ``POST /api/simulation {"realtime_factor": x}``
Mode, gains                 ``POST /api/controller {"mode": …, "gains": {…}}``
Force sliders, presets      ``POST /api/forces``, ``DELETE /api/forces``
                            (server/view/panel/forces.py)
Shift-drag                  ``POST /api/forces`` (source ``drag``)
Scenario, contact switches  ``POST /api/scenario``, ``/api/contacts/switch``
                            (server/view/panel/scenarios.py)
==========================  ==============================================

Layout: a status block on top, then tabs — *Controls* (one folder per concern;
:meth:`ControlPanel.add_folder` adds more), *Overlays*, *Plots*, *Lessons*.

With a lecture token (``--token``) the state-changing controls are gated per
viewer (server/view/panel/access.py): every action goes through
:meth:`ControlPanel.run`, which refuses viewers that have not typed the token.

GUI state is shared by all viewers (one simulation, one panel); only the camera is
per viewer. Callbacks act only on user events (``event.client`` set), so the panel
can mirror changes made through the API without echoing them back.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import viser

from server.control.config import MODES
from server.core.errors import BalanceLabError
from server.scenarios.lessons import all_lessons, exercise_for
from server.sim.commands import (
    Command,
    ConfigureController,
    LoadScenario,
    Reset,
    SetPaused,
    SetRealtimeFactor,
)
from server.sim.handle import SimulationHandle
from server.sim.values import StateSnapshot
from server.view.panel.access import AccessGate
from server.view.panel.forces import ForceControls
from server.view.panel.scenarios import ScenarioControls

log = logging.getLogger(__name__)

GAINS = (
    ("com_stiffness_xy", "CoM stiffness [N/m]", 0.0, 5000.0, 50.0),
    ("com_damping_xy", "CoM damping [N·s/m]", 0.0, 2000.0, 10.0),
    ("hand_stiffness", "Hand stiffness [N/m]", 0.0, 2000.0, 10.0),
)
"""(gain name, label, min, max, step) of the gain sliders."""
SPEED_MAX = 4.0
"""The speed slider's range is [0, this] unless the API set a higher speed."""


class ControlPanel:
    """All GUI controls; reads the current simulation through ``get_sim``."""

    def __init__(
        self,
        server: viser.ViserServer,
        get_sim: Callable[[], SimulationHandle],
        build_overlays: Callable[[], None],
        build_plots: Callable[[viser.GuiFolderHandle], None],
        drag_settings: Any,
        get_token: Callable[[], str | None] = lambda: None,
    ) -> None:
        self.server = server
        self._get_sim = get_sim
        self.drag_settings = drag_settings
        """The shift-drag spring (its stiffness slider lives in the forces folder)."""
        self.gate = AccessGate(server, get_token)
        self.forces = ForceControls(self)
        self.scenarios = ScenarioControls(self)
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
            self.scenarios.build()
            self.forces.build()
        with self.tab_overlays:
            build_overlays()
        with self.tab_plots:
            plots_folder = gui.add_folder("Last 10 s")
            with plots_folder:
                build_plots(plots_folder)
        with self.tab_lessons:
            self.build_lessons_folder()

    @property
    def sim(self) -> SimulationHandle:
        return self._get_sim()

    def load_scenario(self, name: str) -> None:
        """Load scenario ``name`` (the view follows the new scene by itself)."""
        self.sim.run(LoadScenario(name), timeout=60.0)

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

    def run(self, event: viser.GuiEvent, what: str, command: Command[Any]) -> bool:
        """Run ``command``; tell the clicking viewer if it was refused."""
        if not self.gate.allowed(event.client_id):
            self.notify(event, f"{what}: locked", "Type the lecture token first.")
            return False
        try:
            self.sim.run(command)
            return True
        except BalanceLabError as exc:
            self.notify(event, f"{what} refused", str(exc))
        except Exception as exc:  # a GUI click must not kill the callback thread
            log.exception("GUI action %s failed", what)
            self.notify(event, f"{what} failed", repr(exc))
        return False

    @staticmethod
    def notify(event: viser.GuiEvent, title: str, body: str) -> None:
        if event.client is not None:
            event.client.add_notification(
                title, body, color="red", auto_close_seconds=6.0
            )

    # -- folders --

    def build_status(self) -> None:
        """The first folder: how to push, and (lecture mode) each viewer's token
        field. The status itself has a panel of its own (server/view/scene_view.py)."""
        gui = self.server.gui
        with gui.add_folder("Status") as folder:
            gui.add_markdown(
                "**Shift + drag** a link to push it · plain drag orbits the camera"
            )
        self.gate.container = folder

    def build_simulation_folder(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Simulation"):
            # separate buttons, not a button group: viser cannot disable groups
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            reset = gui.add_button("Reset", icon=viser.Icon.REFRESH)
            self.speed = gui.add_slider(
                "Speed (real-time factor)",
                min=0.0,
                max=SPEED_MAX,
                step=0.05,
                initial_value=float(self.sim.snapshot.target_realtime_factor),
                hint="Simulated seconds per wall second; 0 = as fast as possible.",
            )
        self.gate.gate(self.pause_button, reset, self.speed)

        @self.pause_button.on_click
        def _(event: viser.GuiEvent) -> None:
            if self.sim.snapshot.status == "paused":
                self.run(event, "Resume", SetPaused(False))
                self.pause_button.label = "Pause"
            else:
                self.run(event, "Pause", SetPaused(True))
                self.pause_button.label = "Resume"

        @reset.on_click
        def _(event: viser.GuiEvent) -> None:
            self.run(event, "Reset", Reset())

        @self.speed.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            value = float(event.target.value)
            self.run(event, "Speed", SetRealtimeFactor(value))

    def build_controller_folder(self) -> None:
        gui = self.server.gui
        ctrl = self.sim.controller_view()
        with gui.add_folder("Controller"):
            self.mode = gui.add_dropdown(
                "Mode",
                MODES,
                initial_value=ctrl.mode,
                hint="giwc: the paper's GIWC potential (eq. 15); com_compliance: a "
                "spring to a fixed CoM (ref. [5]).",
            )
            self.actuation = gui.add_checkbox(
                "Actuation-aware sets",
                initial_value=ctrl.actuation_aware,
                hint="Beyond the paper: each balancing contact's set also holds "
                "its limb's joint limits at this posture — the QP never asks an "
                "arm for more than it has, and a supporting hand's load cap comes "
                "from its arm instead of a fixed 60 N. See the overlay "
                "'Feasible region (joints)'.",
            )
            self.auto_contacts = gui.add_checkbox(
                "Automatic contact choice",
                initial_value=ctrl.auto_contacts,
                hint="Beyond the paper: the controller starts a contact switch by "
                "itself towards supported end-effectors (both feet kept down) whose "
                "optimal H stays 25 % below the active configuration's for 1 s. "
                "Contacts ▸ shows why it switched.",
            )
            self.gain_sliders: dict[str, viser.GuiSliderHandle] = {}
            for name, label, lo, hi, step in GAINS:
                self.gain_sliders[name] = gui.add_slider(
                    label, lo, hi, step, float(getattr(ctrl.gains, name))
                )
        self.gate.gate(
            self.mode, self.actuation, self.auto_contacts, *self.gain_sliders.values()
        )

        for box, label, option in (
            (self.actuation, "Actuation", "actuation_aware"),
            (self.auto_contacts, "Automatic", "auto_contacts"),
        ):

            def on_option(
                event: viser.GuiEvent, label: str = label, option: str = option
            ) -> None:
                if event.client is None:
                    return
                change = {option: bool(event.target.value)}
                self.run(event, label, ConfigureController(**change))

            box.on_update(on_option)

        @self.mode.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is None:
                return
            mode = str(event.target.value)
            self.run(event, "Mode", ConfigureController(mode=mode))

        for name, slider in self.gain_sliders.items():

            def on_gain(event: viser.GuiEvent, name: str = name) -> None:
                if event.client is None:
                    return
                change = ((name, float(event.target.value)),)
                self.run(event, "Gain", ConfigureController(gains=change))

            slider.on_update(on_gain)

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

        self.gate.gate(self.lesson_pick)

        @self.lesson_pick.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None and not self.gate.allowed(event.client_id):
                return
            for lesson in lessons:
                if lesson.title == event.target.value:
                    self.lesson_text.content = lesson.text

    # -- refresh (streaming thread) --

    def update_status(self, snap: StateSnapshot) -> None:
        """The widgets that mirror the simulation (4 Hz)."""
        self._mirror_widgets(snap)

    def _mirror_widgets(self, snap: StateSnapshot) -> None:
        """Mirror API-made changes (programmatic sets do not trigger our actions)."""
        label = "Resume" if snap.status == "paused" else "Pause"
        if self.pause_button.label != label:
            self.pause_button.label = label
            self.pause_button.icon = (
                viser.Icon.PLAYER_PLAY if label == "Resume" else viser.Icon.PLAYER_PAUSE
            )
        mode = snap.controller.mode
        if mode in MODES and self.mode.value != mode:
            self.mode.value = mode
        target = snap.target_realtime_factor
        top = max(SPEED_MAX, target)  # the API may go up to 100 x: show it
        if self.speed.max != top:
            self.speed.max = top
        if abs(self.speed.value - target) > 1e-9:
            self.speed.value = target
        self.forces.mirror(snap)
        view = self.sim.controller_view()
        if self.actuation.value != view.actuation_aware:
            self.actuation.value = view.actuation_aware
        if self.auto_contacts.value != view.auto_contacts:
            self.auto_contacts.value = view.auto_contacts
        gains = view.gains
        for name, slider in self.gain_sliders.items():
            value = float(getattr(gains, name))
            if abs(slider.value - value) > 1e-9 and slider.min <= value <= slider.max:
                slider.value = value

    def on_connect(self, client: viser.ClientHandle) -> None:
        """A new viewer: its own token field when the controls are gated."""
        self.gate.add_token_field(client)

    def on_rebind(self) -> None:
        """A new scene (scenario) is shown: offer its exercise."""
        self.scenarios.on_rebind()
        lesson = exercise_for(self.sim.snapshot.scenario)
        if lesson is not None:
            self.lesson_pick.value = lesson.title
            self.lesson_text.content = lesson.text
