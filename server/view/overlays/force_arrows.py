"""Force arrows: contact forces (commanded by the QP, measured by MuJoCo), the
forces the controller expects at the hands, external pushes with their magnitude
in N, and the friction pyramids at the balancing contacts.

Overlay keys: ``contact_forces``, ``external_forces``, ``friction``. An arrow's
length is its force over a scale, "1 m of arrow = so many N" (two sliders: contact
forces are hundreds of N, pushes tens), at most :data:`MAX_ARROW_LENGTH`.

Commanded and measured contact forces are drawn side by side
(:data:`SIDE_OFFSET` apart, across the force), the commanded thin and the measured
thick: drawn on top of each other the blue and the orange mixed into one gold
arrow. A push that has ended stays drawn for :data:`PUSH_AFTERGLOW` seconds, fading
out, so that a 0.1 s push (three frames) can be seen; the push itself is not made
longer.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from server.core.types import FloatArray
from server.stability.contact_model import Contact
from server.view.overlays.frame import Frame
from server.view.overlays.geometry import (
    COLOURS,
    arrow_segments,
    blend,
    friction_pyramid_segments,
)
from server.view.overlays.nodes import (
    ARROW_STYLE,
    EMPTY_SEGMENTS,
    LABEL_SCALE,
    NodeRegistry,
    rounded,
    segments_or_empty,
)

PUSH_STYLE = {"shaft_radius": 0.014, "head_radius": 0.032, "head_length": 0.07}
"""Arrows of the pushes (live and ended): thicker than ARROW_STYLE."""
MAX_LABELS = 6
"""External-force labels kept in the scene (one per force)."""
MAX_ARROW_LENGTH = 1.5
"""Arrows are drawn at most this long [m] (after a fall the forces mean nothing;
the controller's overlays are hidden then, and no arrow points into the sky)."""
SIDE_OFFSET = 0.035
"""Commanded and measured contact-force arrows are drawn this far [m] to either
side of their point, across the force."""
PUSH_AFTERGLOW = 2.0
"""An ended push stays drawn this long [s of wall time], fading out."""
FADE_STEPS = 6
"""Colour steps of the fading (viser resends a colour only when it changes)."""
FADE_LIMIT = 0.5
"""How far an ended push's arrow fades towards white (viser's arrows have no
opacity; paler than this it vanishes against the light floor)."""


def side_offsets(forces: FloatArray, distance: float) -> FloatArray:
    """(n, 3) offsets of ``distance`` [m] across each force: along the world y
    axis made perpendicular to the force (x for a force along y), so the
    commanded and measured arrows of one contact stand side by side."""
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    out = np.zeros_like(f)
    for k, force in enumerate(f):
        norm = np.linalg.norm(force)
        u = force / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
        axis = np.array([0.0, 1.0, 0.0]) if abs(u[1]) < 0.9 else np.array([1.0, 0, 0])
        side = axis - (axis @ u) * u
        out[k] = distance * side / np.linalg.norm(side)
    return out


def capped(segments: FloatArray, max_length: float = MAX_ARROW_LENGTH) -> FloatArray:
    """Arrows (k, 2, 3) shortened to at most ``max_length`` [m], same direction."""
    if not len(segments):
        return segments
    out = segments.copy()
    d = out[:, 1] - out[:, 0]
    length = np.linalg.norm(d, axis=1)
    scale = np.minimum(1.0, max_length / np.maximum(length, 1e-12))
    out[:, 1] = out[:, 0] + d * scale[:, None]
    return out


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
        # side by side: measured thick, commanded thin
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
            **PUSH_STYLE,
        )
        self.fading = scene.add_arrows(  # an ended push, drawn as the live ones
            "/overlays/external_forces/ended",
            EMPTY_SEGMENTS,
            colors=c["external"],
            **PUSH_STYLE,
        )
        self._fade_colour = c["external"]
        self.labels = [
            scene.add_label(
                f"/overlays/external_forces/label_{i}",
                "",
                anchor="bottom-left",
                visible=False,
                font_screen_scale=LABEL_SCALE,
            )
            for i in range(MAX_LABELS)
        ]
        reg.add("external_forces", self.external, self.fading, *self.labels)
        self._recent: dict[tuple[str, int], tuple[FloatArray, FloatArray, float]] = {}
        """(source, its k-th force) of each push shown -> its last point, force and
        the wall time it was last seen."""

    def set_friction(self, contacts: Sequence[Contact]) -> None:
        self.friction.points = segments_or_empty(
            np.concatenate([friction_pyramid_segments(c) for c in contacts])
        )

    def update_contacts(self, frame: Frame, newtons_per_metre: float) -> None:
        npm = newtons_per_metre
        reg = self.reg
        cmd_f, meas_f = frame.commanded_forces, frame.measured_forces
        reg.set_arrows(
            self.commanded,
            capped(
                arrow_segments(
                    frame.commanded_points - side_offsets(cmd_f, SIDE_OFFSET),
                    cmd_f,
                    npm,
                )
            ),
        )
        reg.set_arrows(
            self.measured,
            capped(
                arrow_segments(
                    frame.measured_points + side_offsets(meas_f, SIDE_OFFSET),
                    meas_f,
                    npm,
                )
            ),
        )
        reg.set_arrows(
            self.hands,
            capped(arrow_segments(frame.hand_points, frame.hand_forces, npm)),
        )

    def update_external(
        self, frame: Frame, newtons_per_metre: float, now: float | None = None
    ) -> None:
        """The pushes acting now, and those that ended less than
        :data:`PUSH_AFTERGLOW` ago (fading; ``now``: wall time [s])."""
        npm = newtons_per_metre
        now = time.monotonic() if now is None else now
        acting = [(p, f, s) for p, f, s in frame.external if s != "drag"]
        seen: set[tuple[str, int]] = set()
        for p, f, source in acting:
            key = (source, sum(k[0] == source for k in seen))
            seen.add(key)
            self._recent[key] = (p, f, now)
        ended = []
        for key, (p, f, last) in list(self._recent.items()):
            if key in seen:
                continue
            if now - last > PUSH_AFTERGLOW:
                del self._recent[key]
            else:
                ended.append((p, f, now - last))
        self.reg.set_arrows(self.external, self._push_arrows(acting, npm))
        self.reg.set_arrows(self.fading, self._push_arrows(ended, npm))
        if ended:
            age = max(a for _, _, a in ended) / PUSH_AFTERGLOW
            step = min(FADE_STEPS, int(age * FADE_STEPS) + 1) / FADE_STEPS
            colour = blend(COLOURS["external"], (255, 255, 255), FADE_LIMIT * step)
            if colour != self._fade_colour:
                self.fading.colors = np.array(colour, dtype=np.uint8)
                self._fade_colour = colour
        texts = [(p, f, f"{np.linalg.norm(f):.0f} N") for p, f, _ in acting]
        texts += [(p, f, f"{np.linalg.norm(f):.0f} N (ended)") for p, f, _ in ended]
        for i, label in enumerate(self.labels):
            if i < len(texts):
                p, f, text = texts[i]
                label.text = text
                label.position = rounded(self._tail(p, f, npm))
            self.reg.content(label, i < len(texts))

    @staticmethod
    def _tail(point: FloatArray, force: FloatArray, npm: float) -> FloatArray:
        """Where a push's arrow starts: it ends at the point it pushes (tail
        outside the body), at most :data:`MAX_ARROW_LENGTH` away."""
        d = force / npm
        length = float(np.linalg.norm(d))
        if length > MAX_ARROW_LENGTH:
            d = d * (MAX_ARROW_LENGTH / length)
        return point - d

    def _push_arrows(
        self, pushes: Sequence[tuple[FloatArray, FloatArray, object]], npm: float
    ) -> FloatArray:
        tails = _as_points([self._tail(p, f, npm) for p, f, _ in pushes])
        forces = _as_points([f for _, f, _ in pushes])
        return capped(arrow_segments(tails, forces, npm))
