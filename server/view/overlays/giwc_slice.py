"""The GIWC force slice: the 3-D set of total contact forces that can balance the
robot at the current moment, drawn near the robot at a stated scale.

The slice of the GIWC (eq. 8) at the moment the CoM and the interaction wrench
require (:func:`~server.view.overlays.geometry.slice_moment_at_com`), clipped to
|f_j| ≤ :data:`SLICE_CLIP`, drawn :data:`SLICE_OFFSET` from the stance centre at
1 m = :data:`SLICE_NEWTONS_PER_METRE` N, with the force balance currently needs
(weight minus the interaction force) as a red dot: inside the polytope, the robot
can balance. Overlay key ``giwc_slice``; rebuilt (a few ms) only when the moment
or the CoM moved.
"""

from __future__ import annotations

import numpy as np

from server.core.types import FloatArray
from server.stability.support_areas import force_slice_mesh
from server.view.overlays.frame import Frame, Stance
from server.view.overlays.geometry import COLOURS, mesh_feature_edges
from server.view.overlays.nodes import (
    LABEL_SCALE,
    SMALL_LABEL_SCALE,
    NodeRegistry,
    rounded,
)

SLICE_NEWTONS_PER_METRE = 1500.0
"""Drawing scale of the GIWC force slice: 1 m = 1500 N."""
SLICE_CLIP = 1350.0
"""The force slice is clipped to |f_j| ≤ this [N] (the foot cone is unbounded)."""
SLICE_OFFSET = np.array([-0.1, 1.0, 0.0])
"""Where the slice's force origin sits, from the stance centre on the floor [m]."""


class GiwcSliceOverlay:
    """The slice polytope, its edges, axes, labels and the required-force dot."""

    def __init__(self, reg: NodeRegistry) -> None:
        self.reg = reg
        scene = reg.scene
        c = COLOURS
        self.mesh = scene.add_mesh_simple(
            "/overlays/giwc_slice/mesh",
            vertices=np.zeros((3, 3), dtype=np.float32),
            faces=np.array([[0, 1, 2]], dtype=np.uint32),
            color=c["slice"],
            opacity=0.45,
            side="double",
            flat_shading=True,
            cast_shadow=False,
            receive_shadow=False,
        )
        self.edges = reg.lines(c["slice_edge"], 1.5)("/overlays/giwc_slice/edges")
        self.dot = scene.add_icosphere(
            "/overlays/giwc_slice/dot", radius=0.03, color=c["slice_dot"]
        )
        self.axes = scene.add_arrows(
            "/overlays/giwc_slice/axes",
            np.zeros((3, 2, 3)),
            colors=np.array([[200, 40, 40], [40, 150, 40], [40, 70, 200]]),
            shaft_radius=0.006,
            head_radius=0.016,
            head_length=0.04,
        )
        self.axis_labels = [
            scene.add_label(
                f"/overlays/giwc_slice/axis_{axis}",
                f"f{axis}",
                anchor="center-left",
                font_screen_scale=SMALL_LABEL_SCALE,
            )
            for axis in "xyz"
        ]
        self.label = scene.add_label(
            "/overlays/giwc_slice/label",
            f"GIWC force slice\n1 m = {SLICE_NEWTONS_PER_METRE:.0f} N",
            anchor="top-center",
            font_screen_scale=LABEL_SCALE,
        )
        reg.add(
            "giwc_slice",
            self.mesh,
            self.edges,
            self.dot,
            self.axes,
            self.label,
            *self.axis_labels,
        )

    def rebuild(self, stance: Stance, frame: Frame, moment: FloatArray) -> None:
        """The slice at ``moment`` (3,) [N·m] about the CoM of ``frame``."""
        mesh = force_slice_mesh(stance.giwc, moment, frame.com, SLICE_CLIP)
        anchor = np.array([stance.centre[0], stance.centre[1], 0.0]) + SLICE_OFFSET
        scale = 1.0 / SLICE_NEWTONS_PER_METRE
        self.reg.content(self.mesh, mesh is not None)
        self.reg.content(self.edges, mesh is not None)
        if mesh is None:
            return
        vertices = anchor + np.asarray(mesh.vertices) * scale
        faces = np.asarray(mesh.faces, dtype=np.uint32)
        self.mesh.vertices = vertices.astype(np.float32)
        self.mesh.faces = faces
        self.edges.points = mesh_feature_edges(vertices, faces).astype(np.float32)
        weight = stance.potential.weight
        required = np.array([0.0, 0.0, weight]) - frame.w_int_at_origin[:3]
        self.dot.position = rounded(anchor + required * scale)
        axis = 300.0 * scale
        tips = anchor + axis * np.eye(3)
        self.axes.points = np.stack(
            [np.repeat(anchor[None], 3, axis=0), tips], axis=1
        ).astype(np.float32)
        for label, tip in zip(self.axis_labels, tips, strict=True):
            label.position = rounded(tip + 0.01)
        # on the floor in front of the slice, below its fx axis letter: above the
        # slice it met the push labels at the hands' height ("122 N" over it)
        self.label.position = rounded(anchor + np.array([0.45, 0.1, 0.0]))
