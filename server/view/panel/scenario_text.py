"""The texts of the "Scenario & contacts" folder (pure: no GUI, no simulation).

Button and dropdown labels, the description under the scenario picker and the
contact summary HTML, used by server/view/panel/scenarios.py (and
:func:`short_name` by the status block of server/view/panel/control_panel.py).
"""

from __future__ import annotations

import html
from collections.abc import Sequence

from server.scenarios.loading import Scenario
from server.sim.values import Candidate, ContactState

REAL_ROBOT = "talos"


def short_name(end_effector: str) -> str:
    """How the panel writes an end-effector: ``left_foot`` -> "left foot"."""
    return end_effector.replace("_", " ")


def configuration_label(
    configuration: Sequence[str], touchdown: Sequence[str] = ()
) -> str:
    """Button text of a configuration, e.g. "Switch to left foot + right hand", or
    "Put right foot down: left foot + right foot" when it first puts an
    end-effector back where it left its support."""
    names = " + ".join(short_name(n) for n in configuration)
    if touchdown:
        return f"Put {' and '.join(short_name(n) for n in touchdown)} down: {names}"
    return "Switch to " + names


def potential_text(value: float | None) -> str:
    """H [1/N] as the list shows it."""
    if value is None or value != value or value == float("inf"):
        return "H = ∞"
    return f"H = {value:.3g}"


def scenario_label(name: str, spec: Scenario | None) -> str:
    """Dropdown text: the name, flagged when the robot is not the stock TALOS."""
    if spec is not None and spec.variant != REAL_ROBOT:
        return f"{name} (NOT the real robot)"
    return name


def scenario_text(spec: Scenario | None, error: str | None = None) -> str:
    """Markdown under the picker: the description and, for variants, a warning."""
    if spec is None:
        return f"⚠ cannot be loaded: {error}"
    text = spec.description
    if spec.variant != REAL_ROBOT:
        text = (
            f"⚠ **NOT the real robot**: model variant `{spec.variant}` (arm and "
            "torso torque limits raised beyond stock TALOS).\n\n" + text
        )
    return text


def contacts_html(state: ContactState, entries: list[Candidate]) -> str:
    """The contact summary: active stance, touching end-effectors, each offered
    configuration with its best H (its optimum under the current forces) and its
    reachability (the reasons the disabled buttons have)."""

    def names(items: Sequence[str]) -> str:
        return ", ".join(short_name(n) for n in items) or "—"

    rows = [
        ("balancing on", names(state.active)),
        ("in contact", names(state.in_contact)),
    ]
    switch = state.switch
    if switch:
        rows.append(
            (
                "switch",
                f"{switch.phase} · α = {switch.alpha:.2f} → {names(switch.target)}",
            )
        )
    if state.touchdown:
        rows.append(("putting down", names(state.touchdown)))
    if state.auto:
        why = state.auto_reason or "no switch yet"
        rows.append(("automatic choice", f"on · last: {html.escape(why)}"))
    table = "".join(
        f"<tr><td style='padding-right:0.8em;color:#57606a'>{k}</td><td>{v}</td></tr>"
        for k, v in rows
    )

    def best(e: Candidate) -> str:
        down = f", puts {names(e.touchdown)} down first" if e.touchdown else ""
        text = potential_text(e.optimal_potential)
        return f" <span style='color:#57606a'>(best {text}{down})</span>"

    reasons = {e.reason for e in entries}
    shared = len(entries) > 1 and len(reasons) == 1 and None not in reasons
    ok = "<span style='color:#1a7f37'>✔</span>"
    no = "<span style='color:#cf222e'>✘</span>"
    items = "".join(
        f"<li>{ok if e.reachable else no} {names(e.configuration)}{best(e)}"
        + ("" if e.reachable or shared else f": <i>{e.reason}</i>")
        + "</li>"
        for e in entries
    )
    if shared:
        # one shared reason (a switch in progress): one line, not one per entry
        items += f"<li>{no} all: <i>{reasons.pop()}</i></li>"
    if not entries:
        items = "<li><i>no other configuration balances on the supports now</i></li>"
    return (
        "<div style='font-size:0.85em'>"
        f"<table>{table}</table>"
        "<div style='margin-top:0.3em'><b>Contact switch (Algorithm 1)</b></div>"
        f"<ul style='margin:0.2em 0 0 1.2em;padding:0'>{items}</ul></div>"
    )
