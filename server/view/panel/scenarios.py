"""The "Scenario & contacts" folder: scenario picker and contact-switch buttons.

=====================================  ===========================================
GUI                                    JSON API
=====================================  ===========================================
Scenario dropdown + Load               ``POST /api/scenario {"name": …}``
Contact-switch buttons                 ``POST /api/contacts/switch``
Reasons, phase, α                      ``GET /api/contacts``
"Right hand onto the wall"             ``POST /api/end_effectors/move``
=====================================  ===========================================

Loading runs the same command as ``POST /api/scenario``; the 3-D view follows the
new scene by itself. The switch buttons follow
:meth:`Simulation.contact_state`, polled by a small thread (:data:`POLL_HZ`,
never the streaming thread: a new stance's GIWC can take the simulation thread
a few tenths of a second): one button per configuration the simulation offers
besides the active one (the way back of the last switch, then the best by optimal
H, server/sim/contacts.py), enabled when it is reachable now, otherwise disabled
with the reason written next to it; each shows its best H.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import numpy as np
import viser

from server.core.errors import BalanceLabError
from server.scenarios.loading import (
    MoveAction,
    Scenario,
    load_scenario,
    scenario_names,
)
from server.sim.commands import (
    GetContactState,
    LoadScenario,
    MoveEndEffector,
    SwitchContacts,
)
from server.sim.values import Candidate, ContactState
from server.view.panel.context import PanelContext
from server.view.panel.scenario_text import (
    configuration_label,
    contacts_html,
    potential_text,
    scenario_label,
    scenario_text,
    short_name,
)

log = logging.getLogger(__name__)

POLL_HZ = 1.0
"""How often the switch buttons follow the contact state [Hz]: each poll costs
the simulation thread ≈ 15 ms (the candidates' optimal CoMs), so 1.5 % of it."""
MOVE_DURATION = 2.0
"""Time the "hand onto the wall" move takes [s] (as in contact_switching.toml)."""


def hand_target(spec: Scenario | None) -> tuple[str, np.ndarray, str] | None:
    """The scenario's first absolute ``move`` of a hand and what it reaches:
    (end-effector, target (3,) [m], button text), or None."""
    if spec is None:
        return None
    for event in spec.events:
        move = event.action
        if not isinstance(move, MoveAction) or move.target is None:
            continue
        name = move.end_effector
        target = np.asarray(move.target, dtype=float)
        what = "its scenario target"
        fixed = [o for o in spec.objects if o.fixed]
        if fixed:
            nearest = min(fixed, key=lambda o: _box_distance(o, target))
            if _box_distance(nearest, target) < 0.05:
                what = f"the {nearest.name}"
        hand = short_name(name)
        return name, target, f"{hand[0].upper()}{hand[1:]} onto {what}"
    return None


def _box_distance(obj: Any, point: np.ndarray) -> float:
    half = np.asarray(obj.size, dtype=float) / 2
    d = np.abs(point - np.asarray(obj.position, dtype=float)) - half
    return float(np.linalg.norm(np.maximum(d, 0.0)))


class ScenarioControls:
    """Picker, Load, the hand-to-target button and the contact-switch buttons."""

    def __init__(self, panel: PanelContext) -> None:
        self.panel = panel
        self.specs: dict[str, Scenario | None] = {}
        self.errors: dict[str, str] = {}
        for name in scenario_names():
            try:
                self.specs[name] = load_scenario(name)
            except BalanceLabError as exc:
                self.specs[name] = None
                self.errors[name] = str(exc)
        self.labels = {scenario_label(n, s): n for n, s in self.specs.items()}
        self.switch_buttons: dict[tuple[str, ...], viser.GuiButtonHandle] = {}
        self.last_contacts: dict[str, Any] | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.awake = threading.Event()
        """Cleared while the lab is suspended (idle): the poll waits."""
        self.awake.set()
        self._thread: threading.Thread | None = None
        self._move: tuple[str, np.ndarray] | None = None
        self._move_text = ""

    def label_of(self, name: str) -> str:
        return scenario_label(name, self.specs.get(name))

    # -- construction --

    def build(self) -> None:
        gui = self.panel.server.gui
        current = self.panel.sim.snapshot.scenario
        with gui.add_folder("Scenario & contacts") as folder:
            self.folder = folder
            options = tuple(self.labels) or (current,)
            self.picker = gui.add_dropdown(
                "Scenario",
                options,
                initial_value=self.label_of(current)
                if self.label_of(current) in self.labels
                else options[0],
                hint="Files of scenarios/; loading resets the simulation.",
            )
            self.description = gui.add_markdown(
                self._text_of(self.labels.get(self.picker.value, current))
            )
            self.load_button = gui.add_button(
                "Load scenario", icon=viser.Icon.PLAYER_PLAY
            )
            self.move_button = gui.add_button(
                "Hand onto the target", icon=viser.Icon.HAND_FINGER, visible=False
            )
            self.contacts_html = gui.add_html("<i>contacts…</i>")
        self.panel.gate.gate(self.picker, self.load_button, self.move_button)
        self._show_move_target()

        @self.picker.on_update
        def _(event: viser.GuiEvent) -> None:
            if event.client is not None and not self.panel.gate.allowed(
                event.client_id
            ):
                return
            name = self.labels.get(str(event.target.value))
            if name is not None:
                self.description.content = self._text_of(name)

        @self.load_button.on_click
        def _(event: viser.GuiEvent) -> None:
            name = self.labels.get(str(self.picker.value))
            if name is None or not self.panel.gate.allowed(event.client_id):
                return
            self.load(event, name)

        @self.move_button.on_click
        def _(event: viser.GuiEvent) -> None:
            if self._move is None:
                return
            name, target = self._move
            self.panel.run(
                event,
                "Move",
                MoveEndEffector(name, tuple(target), MOVE_DURATION),
            )

    def _text_of(self, name: str) -> str:
        return scenario_text(self.specs.get(name), self.errors.get(name))

    def load(self, event: viser.GuiEvent, name: str) -> None:
        """Load ``name`` through the lab (blocks this callback, not the stream)."""
        gate = self.panel.gate
        gate.set_enabled(self.load_button, False)
        try:
            if event.client is not None:
                event.client.add_notification(
                    f"Loading {name}…",
                    "The simulation restarts with the new scene.",
                    auto_close_seconds=4.0,
                )
            self.panel.sim.run(LoadScenario(name), timeout=60.0)
        except BalanceLabError as exc:
            self.panel.notify(event, "Load refused", str(exc))
        except Exception as exc:  # a click must not kill the callback thread
            log.exception("Loading scenario %s from the GUI failed", name)
            self.panel.notify(event, "Load failed", repr(exc))
        finally:
            gate.set_enabled(self.load_button, True)

    def on_rebind(self) -> None:
        """Another scenario is shown (loaded here or through the API)."""
        name = self.panel.sim.snapshot.scenario
        label = self.label_of(name)
        if label in self.labels and self.picker.value != label:
            self.picker.value = label
        self.description.content = self._text_of(name)
        self._show_move_target()
        with self._lock:
            for button in self.switch_buttons.values():
                self.panel.gate.forget_handle(button)
                button.remove()
            self.switch_buttons = {}

    def _show_move_target(self) -> None:
        target = hand_target(self.panel.sim.scene_description.scenario)
        if target is None:
            self._move = None
            self.move_button.visible = False
            return
        name, point, text = target
        self._move = (name, point)
        self._move_text = text
        self.move_button.label = text
        self.move_button.visible = True

    # -- the contact-switch buttons (poll thread) --

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name="gui-contacts", daemon=True
        )
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self.awake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.wait(1.0 / POLL_HZ):
            self.awake.wait()  # an idle lab: no contact-state commands
            if not self.panel.server.get_clients():
                continue  # nobody sees the buttons: the first viewer waits ≤ 1 poll
            try:
                self.panel.gate.refresh()
            except Exception:
                log.exception("Refreshing the lecture-token gate failed")
            sim = self.panel.sim
            if not sim.running:  # contact_state must run in the simulation thread
                continue
            try:
                state = sim.run(GetContactState(), timeout=3.0)
                self.show_contacts(state)
            except (BalanceLabError, TimeoutError) as exc:  # e.g. a scenario loading
                log.debug("contact state unavailable: %r", exc)
            except Exception:  # never let the poller die
                log.exception("Updating the contact-switch buttons failed")

    def _untouched(
        self, state: ContactState, entries: list[Candidate]
    ) -> list[Candidate]:
        """The configuration of the feet and the scenario's hand while the hand is
        off its target: one disabled entry, so the class sees what becomes possible
        once it touches (the simulation offers only end-effectors on a support)."""
        if self._move is None or self._move[0] in state.in_contact:
            return []
        hand = self._move[0]
        feet = [
            name
            for name, kind in self.panel.sim.scene_description.end_effectors
            if kind == "foot"
        ]
        configuration = (*feet, hand)
        if any(set(e.configuration) == set(configuration) for e in entries):
            return []
        reason = f'not in contact: {short_name(hand)} (press "{self._move_text}")'
        return [Candidate(configuration, False, reason)]

    def show_contacts(self, state: ContactState) -> None:
        """Buttons and reasons for ``state`` (what GET /api/contacts reports)."""
        gui = self.panel.server.gui
        gate = self.panel.gate
        # the simulation's order: the way back of the last switch, then by best H
        entries = [
            e for e in state.configurations if set(e.configuration) != set(state.active)
        ]
        entries += self._untouched(state, entries)
        wanted = {e.configuration: e for e in entries}
        with self._lock:
            self.last_contacts = state
            for key in [k for k in self.switch_buttons if k not in wanted]:
                button = self.switch_buttons.pop(key)
                gate.forget_handle(button)
                button.remove()
            for key, entry in wanted.items():
                button = self.switch_buttons.get(key)
                if button is None:
                    with self.folder:
                        button = gui.add_button(
                            configuration_label(key, entry.touchdown),
                            icon=viser.Icon.ARROWS_EXCHANGE,
                            disabled=True,
                        )
                    button.on_click(
                        lambda event, key=key: self.panel.run(
                            event, "Switch", SwitchContacts(key)
                        )
                    )
                    self.switch_buttons[key] = button
                    gate.gate(button)
                label = configuration_label(key, entry.touchdown)
                if button.label != label:
                    button.label = label
                hint = (
                    f"best {potential_text(entry.optimal_potential)} (its optimum "
                    "under the current forces); "
                    + (entry.reason or "reachable now: starts Algorithm 1")
                )
                if button.hint != hint:
                    button.hint = hint
                gate.set_enabled(button, entry.reachable)
        self.contacts_html.content = contacts_html(state, entries)
