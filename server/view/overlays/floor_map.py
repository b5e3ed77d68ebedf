"""The floor map: the floor drawings magnified on a board beside the robot.

Seen from the default camera the support polygon, the CoM region and the level
sets of H are flat and small; the map repeats them :data:`MAP_SCALE` times larger
on a white board, seen from above (x forward, y left), centred on the optimum CoM
position. The drawings themselves are :class:`~server.view.overlays.nodes.Twin` copies;
this module holds the board, its frame, title and axes, and places the copies.
"""

from __future__ import annotations

import numpy as np

from server.view.overlays.frame import Stance
from server.view.overlays.geometry import loop_segments
from server.view.overlays.nodes import (
    LABEL_SCALE,
    MAP_HALF_SIZE,
    MAP_SCALE,
    NodeRegistry,
    rounded,
)

MAP_OFFSET = np.array([0.55, -1.1, 0.0])
"""Floor-map centre, from the stance centre [m] (in front of the robot, right)."""


class FloorMap:
    """The board of the floor map (overlay key ``floor_map``)."""

    def __init__(self, reg: NodeRegistry) -> None:
        self.reg = reg
        scene = reg.scene
        side = 2 * MAP_HALF_SIZE * MAP_SCALE
        self.board = scene.add_box(
            "/overlays/map/board",
            dimensions=(side + 0.08, side + 0.08, 0.004),
            color=(255, 255, 255),
            cast_shadow=False,
            receive_shadow=False,
        )
        self.frame = reg.lines((110, 119, 129), 1.5)("/overlays/map/frame")
        self.title = scene.add_label(
            "/overlays/map/title",
            f"Floor map ×{MAP_SCALE:g} (top view)",
            anchor="bottom-center",
            font_screen_scale=LABEL_SCALE,
        )
        self.axes = scene.add_arrows(
            "/overlays/map/axes",
            np.zeros((2, 2, 3)),
            colors=np.array([[200, 40, 40], [40, 150, 40]]),
            shaft_radius=0.006,
            head_radius=0.016,
            head_length=0.04,
        )
        reg.add("floor_map", self.board, self.frame, self.title, self.axes)

    def set_stance(self, stance: Stance) -> np.ndarray:
        """Place the board beside ``stance`` and every twin's map copy; returns the
        (3,) floor point the map centres on (the optimum CoM position)."""
        centre = np.array([stance.centre[0], stance.centre[1], 0.0])
        focus = np.array([stance.map_centre[0], stance.map_centre[1], 0.0])
        map_centre = centre + MAP_OFFSET
        origin = map_centre - MAP_SCALE * focus
        for twin in self.reg.twins:
            twin.set_map_frame(origin, focus)
        self.board.position = rounded(map_centre + [0, 0, 0.002])
        half = MAP_HALF_SIZE * MAP_SCALE
        rim = half + 0.04
        corners = map_centre[:2] + rim * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
        self.frame.points = loop_segments(corners, 0.006).astype(np.float32)
        # the title on the far (back) edge: on the near edge it covered the drawings
        self.title.position = rounded(map_centre + [-half - 0.05, 0.0, 0.02])
        corner = map_centre + [-half + 0.05, -half + 0.05, 0.012]
        self.axes.points = np.array(
            [[corner, corner + [0.25, 0, 0]], [corner, corner + [0, 0.25, 0]]],
            dtype=np.float32,
        )
        return focus
