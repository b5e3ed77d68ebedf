"""The texts of the status block: margin, what is about to give way, the switch."""

from __future__ import annotations

import html
import math

from server.control.diagnostics import SwitchDiagnostics
from server.sim.values import Alert, BalanceHealth
from server.view.panel.scenario_text import short_name


def margin_text(margin: float | None, ratio: float) -> str:
    """The GIWC margin [N] and its share of the best, or that the CoM is outside."""
    if margin is None or not math.isfinite(float(margin)):
        return "outside the GIWC"
    return f"{float(margin):.0f} N ({100 * ratio:.0f} % of best)"


def measured_text(health: BalanceHealth) -> str:
    """What the sensors say beside the controller's own margin."""
    if health.margin_measured is None or health.margin_commanded is None:
        return ""
    return (
        f"<br><small>commanded {health.margin_commanded:.0f} N · measured "
        f"{health.margin_measured:.0f} N</small>"
    )


ALERT_COLOURS = {"danger": "#cf222e", "warning": "#9a6700"}
MAX_ALERTS = 4
"""Alerts shown at once (the most severe first); GET /api/state has them all."""


def alerts_html(alerts: tuple[Alert, ...], fallen: bool = False) -> str:
    """What is about to give way (what gave way, after a fall), in words
    (server/sim/balance_health.py)."""
    if not alerts:
        return ""
    ordered = sorted(alerts, key=lambda a: (a.severity != "danger", a.since))
    items = "".join(
        f"<li style='color:{ALERT_COLOURS.get(a.severity, '#57606a')}'>"
        f"{html.escape(a.message)}</li>"
        for a in ordered[:MAX_ALERTS]
    )
    title = "What gave way" if fallen else "About to give way"
    more = len(alerts) - MAX_ALERTS
    tail = f"<li>… and {more} more</li>" if more > 0 else ""
    return (
        f"<div style='margin-top:0.3em'><b>{title}</b></div>"
        f"<ul style='margin:0.1em 0 0 1.2em;padding:0'>{items}{tail}</ul>"
    )


def switch_text(switch: SwitchDiagnostics | None) -> str:
    """The contact switch's phase, α and goal configuration, or a dash."""
    if not switch:
        return "—"
    goal = " + ".join(short_name(n) for n in switch.target)
    return f"{switch.phase} · α = {switch.alpha:.2f} → {goal}"
