"""The texts of the status block: margin, what is about to give way, the switch."""

from __future__ import annotations

import html
import math

import numpy as np

from server.control.diagnostics import SwitchDiagnostics
from server.sim.values import Alert, BalanceHealth, StateSnapshot
from server.view.overlays.geometry import hex_colour, margin_colour
from server.view.panel.scenario_text import short_name


def margin_text(margin: float | None, ratio: float) -> str:
    """The GIWC margin in words with the newtons to spare, or that the balancing
    force is outside what the contacts can give (never a large negative number:
    far outside, after a fall, it means nothing)."""
    if (
        margin is None
        or not math.isfinite(float(margin))
        or not math.isfinite(ratio)
        or ratio < FALL_MARGIN_SHARE
        or margin <= 0
    ):
        return "outside: the contacts cannot hold this"
    return f"{margin_words(ratio, float(margin))} ({float(margin):.0f} N to spare)"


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


# -- the status block in student words (server/view/scene_view.py shows it in its
# -- own panel, which does not scroll with the controls) --

MARGIN_WORDS = (
    (0.5, "safe"),
    (0.2, "fair"),
    (0.0, "close to tipping"),
)
"""(share of the stance's best margin, word) from the top: the margin bar's words."""
MARGIN_BAR_CELLS = 10
"""Cells of the margin bar."""
FALL_MARGIN_SHARE = -1.0
"""A margin below this share of the best (far outside the stance's wrench cone)
is shown as "outside", never as a number of newtons: after a fall the QP's
forces, and so the margin, mean nothing."""


def combined_margin(
    margin: float | None, ratio: float, health: BalanceHealth
) -> tuple[float | None, float]:
    """The smaller of the controller's margin [N] and the measured one, and its
    share of the best: forces the controller does not know (a saturated arm, a
    push) show in the measured margin; a danger alert caps the share at 0."""
    if health.margin_measured is not None and margin is not None:
        if math.isfinite(float(margin)) and margin > 0:
            ratio *= min(1.0, max(health.margin_measured, 0.0) / float(margin))
        margin = min(float(margin), health.margin_measured)
    if any(a.severity == "danger" for a in health.alerts):
        ratio = min(ratio, 0.0)
    return margin, ratio


def margin_words(ratio: float, spare: float = 0.0) -> str:
    """The margin as a word a student reads (share of the best margin), with
    ``spare`` the newtons to spare: a share of 0 with newtons to spare is a danger
    alert's cap (a joint at its limit: the forces are not what the controller
    counts on), not "none: it can tip over (36 N to spare)"."""
    for threshold, word in MARGIN_WORDS:
        if math.isfinite(ratio) and ratio > threshold:
            return word
    if spare >= 1.0:
        return "at risk: see “About to give way”"
    return "none: it can tip over"


def margin_bar_html(margin: float | None, ratio: float, fallen: bool) -> str:
    """The stability margin as a coloured bar with words (and the newtons small).

    The margin is how much the balancing force could still change before the feet
    (and hands) can no longer provide it; the bar is its share of the best margin
    of this stance.
    """
    if fallen:
        return "<b style='color:#cf222e'>fallen</b> — press Reset to stand up again"
    share = ratio if math.isfinite(ratio) else -math.inf
    if margin is None or not math.isfinite(float(margin)) or share < FALL_MARGIN_SHARE:
        return "<b style='color:#cf222e'>outside</b> — the feet cannot hold this"
    filled = max(0, min(MARGIN_BAR_CELLS, round(share * MARGIN_BAR_CELLS)))
    colour = hex_colour(margin_colour(share))
    bar = (
        f"<span style='color:{colour}'>{'█' * filled}</span>"
        f"<span style='color:#d0d7de'>{'█' * (MARGIN_BAR_CELLS - filled)}</span>"
    )
    spare = max(float(margin), 0.0)
    return (
        f"{bar} <b style='color:{colour}'>{margin_words(share, spare)}</b> "
        f"<small style='color:#57606a'>({spare:.0f} N to spare)</small>"
    )


def speed_text(measured: float, target: float) -> str:
    """The simulation's speed against the wall clock, in words."""
    if target == 0:
        return f"{measured:.2f} × real time (as fast as it can)"
    return f"{measured:.2f} × real time (asked: {target:g} ×)"


QP_WORDS = {
    "ok": "feet forces found",
    "relaxed": "cannot meet every demand: asks for less",
}
"""The wrench QP's status in words."""


def status_rows(
    snap: StateSnapshot,
    margin: float | None,
    ratio: float,
    scenario_label: str,
) -> list[tuple[str, str]]:
    """The status table's (label, HTML value) rows, in student words (no timing
    figures: the controller's time per step is in GET /api/state and the
    benchmarks)."""
    ctrl = snap.controller
    margin, ratio = combined_margin(margin, ratio, snap.health)
    forces = ", ".join(
        f"{short_name(f.body)} {np.linalg.norm(f.force):.0f} N" for f in snap.forces
    )
    qp = ctrl.qp_status or "?"
    return [
        ("scenario", html.escape(scenario_label)),
        ("sim time", f"{snap.time:.2f} s"),
        (
            "speed",
            speed_text(snap.realtime_factor, snap.target_realtime_factor),
        ),
        ("balance law", f"{ctrl.mode} · {QP_WORDS.get(qp, qp)}"),
        ("standing on", names_text(ctrl.balancing)),
        ("hands / free foot", names_text(ctrl.interacting)),
        ("contact switch", switch_text(ctrl.switch)),
        ("stability margin", margin_bar_html(margin, ratio, snap.status == "fallen")),
        ("pushes", forces or "none"),
    ]


def names_text(names: tuple[str, ...] | None) -> str:
    return ", ".join(short_name(n) for n in names or ()) or "—"


STATUS_COLOURS = {
    "standing": "#1a7f37",
    "fallen": "#cf222e",
    "fault": "#bc4c00",
    "paused": "#9a6700",
}


def status_html(
    snap: StateSnapshot, rows: list[tuple[str, str]], note: str = ""
) -> str:
    """The status block: the status word, its reason, ``note``, the rows and what
    is about to give way. Large enough to read on a projector."""
    reason = f" — {html.escape(snap.fall_reason)}" if snap.fall_reason else ""
    if snap.status == "fault" and snap.controller_fault:
        reason = f" — {html.escape(str(snap.controller_fault)[:120])}"
    table = "".join(
        f"<tr><td style='padding-right:0.7em;color:#57606a;white-space:nowrap;"
        f"vertical-align:top'>{k}</td><td>{v}</td></tr>"
        for k, v in rows
    )
    colour = STATUS_COLOURS.get(snap.status, "#57606a")
    return (
        f"<div style='font-size:15px;line-height:1.35'>"
        f"<b style='color:{colour};font-size:1.25em'>● {snap.status.upper()}</b>"
        f"{reason}{note}<table style='border-spacing:0'>{table}</table>"
        f"{alerts_html(snap.health.alerts, snap.status == 'fallen')}</div>"
    )
