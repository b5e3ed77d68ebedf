"""Force arrows: contact forces (commanded by the QP, measured by MuJoCo), the
forces the controller expects at the hands, external pushes with their magnitude
in N, and the friction pyramids at the balancing contacts.

Overlay keys: ``contact_forces``, ``external_forces``, ``friction``. Arrow lengths
are newtons per metre (two sliders: contact forces are hundreds of N, pushes tens).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from server.core.types import FloatArray
from server.stability.contact_model import Contact
from server.view.overlays.frame import Frame
from server.view.overlays.geometry import (
    COLOURS,
    arrow_segments,
    friction_pyramid_segments,
)
from server.view.overlays.nodes import (
    ARROW_STYLE,
    EMPTY_SEGMENTS,
    NodeRegistry,
    rounded,
    segments_or_empty,
)

MAX_LABELS = 6
"""External-force labels kept in the scene (one per force)."""


def _as_points(values: Sequence[FloatArray]) -> FloatArray:
    return np.asarray(values, dtype=float).reshape(-1, 3)


class ForceArrows:
    """Contact, hand and external force arrows, push labels, friction pyramids."""

    def __init__(self, reg: NodeRegistry) -> None:
        self.reg = reg
        scene = reg.scene
        c = COLOURS
        self.friction = reg.lines(c["friction"], 1.5)("/overlays/friction")
        reg.add("friction", self.friction)
        # measured drawn thick, commanded thin inside it
        self.measured = scene.add_arrows(
            "/overlays/contact_forces/measured",
            EMPTY_SEGMENTS,
            colors=c["measured"],
            shaft_radius=0.018,
            head_radius=0.038,
            head_length=0.06,
        )
        self.commanded = scene.add_arrows(
            "/overlays/contact_forces/commanded",
            EMPTY_SEGMENTS,
            colors=c["commanded"],
            shaft_radius=0.009,
            head_radius=0.022,
            head_length=0.07,
        )
        self.hands = scene.add_arrows(
            "/overlays/contact_forces/hands",
            EMPTY_SEGMENTS,
            colors=c["interaction"],
            **ARROW_STYLE,
        )
        reg.add("contact_forces", self.measured, self.commanded, self.hands)
        self.external = scene.add_arrows(
            "/overlays/external_forces/arrows",
            EMPTY_SEGMENTS,
            colors=c["external"],
            shaft_radius=0.014,
            head_radius=0.032,
            head_length=0.07,
        )
        self.labels = [
            scene.add_label(
                f"/overlays/external_forces/label_{i}",
                "",
                anchor="bottom-left",
                visible=False,
            )
            for i in range(MAX_LABELS)
        ]
        reg.add("external_forces", self.external, *self.labels)

    def set_friction(self, contacts: Sequence[Contact]) -> None:
        self.friction.points = segments_or_empty(
            np.concatenate([friction_pyramid_segments(c) for c in contacts])
        )

    def update_contacts(self, frame: Frame, newtons_per_metre: float) -> None:
        npm = newtons_per_metre
        reg = self.reg
        reg.set_arrows(
            self.commanded,
            arrow_segments(frame.commanded_points, frame.commanded_forces, npm),
        )
        reg.set_arrows(
            self.measured,
            arrow_segments(frame.measured_points, frame.measured_forces, npm),
        )
        reg.set_arrows(
            self.hands, arrow_segments(frame.hand_points, frame.hand_forces, npm)
        )

    def update_external(self, frame: Frame, newtons_per_metre: float) -> None:
        npm = newtons_per_metre
        shown = [(p, f, s) for p, f, s in frame.external if s != "drag"]
        # pushes are drawn ending at the point they push (tail outside the body)
        tails = _as_points([p - f / npm for p, f, _ in shown])
        forces = _as_points([f for _, f, _ in shown])
        self.reg.set_arrows(self.external, arrow_segments(tails, forces, npm))
        for i, label in enumerate(self.labels):
            if i < len(shown):
                p, f, _ = shown[i]
                label.text = f"{np.linalg.norm(f):.0f} N"
                label.position = rounded(p - f / npm)
            self.reg.content(label, i < len(shown))
