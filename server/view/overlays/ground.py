"""Floor overlays: CoM and its shadow, the ZMPs, the support polygon, the CoM
region, the level sets of H and the −k_b∇H arrow (each with its floor-map copy).

Overlay keys: ``com``, ``zmp``, ``support_polygon``, ``com_region``,
``feasible_region``, ``potential``. Markers move every frame; the CoM region, the
feasible region and the level sets are rebuilt (a few ms; the feasible region's
LPs 10–50 ms) only when the interaction wrench or the stance changed
(server/view/overlays/toggles.py throttles that).
"""

from __future__ import annotations

import numpy as np

from server.core.types import FloatArray
from server.stability.feasible_region import com_feasible_region
from server.stability.support_areas import static_com_polygon
from server.view.overlays.frame import Frame, Stance
from server.view.overlays.geometry import (
    COLOURS,
    FLOOR_Z,
    Rgb,
    arrow_segments,
    clip_polygon_to_box,
    level_colour,
    level_set_segments,
    loop_segments,
    margin_colour,
    polygon_fan,
)
from server.view.overlays.nodes import (
    ARROW_STYLE,
    EMPTY_SEGMENTS,
    MAP_HALF_SIZE,
    MAP_SCALE,
    ZMP_POST_HEIGHT,
    NodeRegistry,
    Twin,
    rounded,
    segments_or_empty,
)

LEVEL_RATIOS = (1.1, 1.3, 1.7, 2.5, 4.0)
"""Level sets drawn at H = ratio × min H."""


class GroundOverlays:
    """CoM, ZMP, support polygon, CoM region, level sets of H and −k_b∇H."""

    def __init__(self, reg: NodeRegistry) -> None:
        self.reg = reg
        scene = reg.scene
        c = COLOURS
        # CoM: sphere (scene only), ground projection (both), plumb line (scene)
        self.com_marker = scene.add_icosphere(
            "/overlays/com/marker", radius=0.045, color=c["good"], subdivisions=3
        )
        self.com_plumb = reg.lines((90, 90, 90), 2.0)("/overlays/com/plumb")
        reg.add("com", self.com_marker, self.com_plumb)
        self.com_shadow = reg.twin("com", "com/shadow", reg.disc(c["good"], 0.04), True)
        self.com_colour: Rgb = c["good"]
        # ZMPs: posts in the scene (a disc on the floor hides under the sole),
        # side by side; discs on the floor map (seen from above)
        self.zmp_cmd = reg.twin(
            "zmp",
            "zmp/commanded",
            reg.post(c["commanded"], 0.016, ZMP_POST_HEIGHT),
            True,
            make_map=reg.disc(c["commanded"], 0.03),
        )
        self.zmp_meas = reg.twin(
            "zmp",
            "zmp/measured",
            reg.post(c["measured"], 0.011, ZMP_POST_HEIGHT + 0.06),
            True,
            make_map=reg.disc(c["measured"], 0.02),
        )
        self.support = reg.twin(
            "support_polygon", "support_polygon", reg.lines(c["support"], 4.0)
        )
        self.region_fill = reg.twin(
            "com_region", "com_region/fill", reg.flat_mesh(c["region"], 0.4)
        )
        self.region_edge = reg.twin(
            "com_region", "com_region/edge", reg.lines(c["region_edge"], 2.5)
        )
        self.feasible_edge = reg.twin(
            "feasible_region", "feasible_region/edge", reg.lines(c["feasible"], 4.0)
        )
        # per-vertex colours from the start: viser's client does not recompile a
        # line material that switches from one colour to per-vertex colours (the
        # lines would turn white)
        level_colours = np.broadcast_to(np.array(c["good"], np.uint8), (1, 2, 3))
        self.levels = reg.twin(
            "potential",
            "potential/levels",
            lambda name: scene.add_line_segments(
                name,
                EMPTY_SEGMENTS,
                colors=level_colours.copy(),
                thickness=2.0,
                thickness_units="screen",
            ),
        )
        self.gradient = reg.twin(
            "potential",
            "potential/gradient",
            lambda name: scene.add_arrows(
                name, EMPTY_SEGMENTS, colors=c["gradient"], **ARROW_STYLE
            ),
            make_map=lambda name: scene.add_arrows(
                name,
                EMPTY_SEGMENTS,
                colors=c["gradient"],
                **{k: v / MAP_SCALE for k, v in ARROW_STYLE.items()},
            ),
        )

    # -- per frame --

    def set_support(self, stance: Stance, focus: FloatArray) -> None:
        """The support polygon of a new stance (scene and map, clipped)."""
        self.support.world.points = segments_or_empty(loop_segments(stance.support))
        support = clip_polygon_to_box(stance.support, focus[:2], MAP_HALF_SIZE)
        self.support.map.points = segments_or_empty(loop_segments(support))

    def update_com(self, frame: Frame) -> None:
        self.com_marker.position = rounded(frame.com)
        colour = margin_colour(frame.margin_ratio)
        if colour != self.com_colour:
            self.com_marker.color = colour
            self.com_shadow.set(color=colour)
            self.com_colour = colour
        ground = np.array([frame.com[0], frame.com[1], FLOOR_Z + 0.002])
        self.reg.content(self.com_shadow.map, self.com_shadow.place(ground))
        self.com_plumb.points = np.array([[frame.com, ground]], dtype=np.float32).round(
            3
        )

    def update_zmp(self, frame: Frame) -> None:
        self._place_disc(
            self.zmp_cmd, frame.zmp_commanded, FLOOR_Z + ZMP_POST_HEIGHT / 2
        )
        self._place_disc(
            self.zmp_meas, frame.zmp_measured, FLOOR_Z + (ZMP_POST_HEIGHT + 0.06) / 2
        )

    def _place_disc(self, disc: Twin, xy: FloatArray | None, z: float) -> None:
        self.reg.content(disc.world, xy is not None)
        on_map = xy is not None and disc.place(np.array([xy[0], xy[1], z]))
        self.reg.content(disc.map, on_map)

    def update_gradient(self, frame: Frame, newtons_per_metre: float) -> None:
        """The −k_b∇H arrow at the CoM's ground projection."""
        origin = np.array([frame.com[0], frame.com[1], 0.02])
        force = np.array([*frame.com_force_xy, 0.0])
        segs = arrow_segments(origin, force, newtons_per_metre)
        self.reg.content(self.gradient.world, len(segs) > 0)
        self.reg.content(self.gradient.map, len(segs) > 0)
        if len(segs):
            self.gradient.world.points = np.round(segs, 3).astype(np.float32)
            # on the map the arrow keeps its length in newtons per metre
            short = segs.copy()
            short[:, 1] = segs[:, 0] + (segs[:, 1] - segs[:, 0]) / MAP_SCALE
            self.gradient.map.points = np.round(short, 3).astype(np.float32)

    # -- rebuilds (costly) --

    def rebuild_feasible(self, stance: Stance, w_int: FloatArray) -> None:
        """The feasible region (LP projection, server/stability/feasible_region.py)
        of the controller's contacts under ``w_int`` (6,) at the origin: with the
        actuation-aware sets on, where the joints too can hold the CoM; off, the
        contact sets alone (the CoM region again). 10–50 ms: throttled."""
        pot = stance.potential
        region = com_feasible_region(
            stance.contacts, pot.mass, w_int, gravity=pot.gravity
        ).polygon
        on_map = clip_polygon_to_box(region, stance.map_centre, MAP_HALF_SIZE)
        for node, poly in (
            (self.feasible_edge.world, region),
            (self.feasible_edge.map, on_map),
        ):
            self.reg.content(node, len(poly) >= 3)
            if len(poly) >= 3:
                node.points = loop_segments(poly, FLOOR_Z + 0.001).astype(np.float32)

    def rebuild_region(self, stance: Stance, w_int: FloatArray) -> None:
        """CoM region and level sets of H under the interaction wrench ``w_int``
        (6,) [N, N·m] at the world origin."""
        reg = self.reg
        pot = stance.potential
        pot.update_interaction_wrench_at_origin(w_int)
        centre = stance.map_centre
        region = static_com_polygon(pot, box_half_size=3.0)
        on_map = clip_polygon_to_box(region, centre, MAP_HALF_SIZE)
        for node, poly in (
            (self.region_fill.world, region),
            (self.region_fill.map, on_map),
        ):
            reg.content(node, len(poly) >= 3)
            if len(poly) >= 3:
                vertices, faces = polygon_fan(poly, FLOOR_Z - 0.0005)
                node.vertices = vertices.astype(np.float32)
                node.faces = faces
        for node, poly in (
            (self.region_edge.world, region),
            (self.region_edge.map, on_map),
        ):
            reg.content(node, len(poly) >= 3)
            if len(poly) >= 3:
                node.points = loop_segments(poly, FLOOR_Z).astype(np.float32)
        optimum = pot.argmin(centre)
        has_levels = optimum.feasible and optimum.com_xy is not None
        reg.content(self.levels.world, has_levels)
        reg.content(self.levels.map, has_levels)
        if not has_levels:
            return
        levels = [r * optimum.potential for r in LEVEL_RATIOS]
        per_level = level_set_segments(pot, optimum.com_xy, levels)
        segs, colours = [], []
        for i, level_segs in enumerate(per_level):
            if len(level_segs):
                segs.append(level_segs)
                colour = np.array(level_colour(i, len(levels)), dtype=np.uint8)
                colours.append(np.broadcast_to(colour, level_segs.shape))
        if not segs:
            return
        all_segs = np.concatenate(segs)
        all_colours = np.concatenate(colours)
        inside = np.all(
            np.abs(all_segs[:, :, :2] - centre).max(axis=2) <= MAP_HALF_SIZE, axis=1
        )
        self.levels.world.points = all_segs.astype(np.float32)
        self.levels.world.colors = all_colours
        reg.content(self.levels.map, bool(inside.any()))
        if inside.any():
            self.levels.map.points = all_segs[inside].astype(np.float32)
            self.levels.map.colors = np.ascontiguousarray(all_colours[inside])
