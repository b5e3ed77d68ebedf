"""Overlay scene nodes: a registry of every node by overlay, and floor-map twins.

Every overlay node is created once (viser's rule: never in the hot loop) through a
:class:`NodeRegistry`, which remembers which overlay (GUI toggle) a node belongs
to, which nodes are the floor map's copies and which have nothing to show right
now; :class:`~server.view.overlays.toggles.Overlays` derives each node's visibility
from that.
A floor drawing and its magnified copy on the floor map are a :class:`Twin`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt
import viser

from server.core.types import FloatArray
from server.view.overlays.geometry import Rgb

MAP_SCALE = 2.5
"""Magnification of the floor map."""
MAP_HALF_SIZE = 0.24
"""Half size of the floor area the map shows [m] (the board is 1.2 m wide)."""
MAP_MARKER_SCALE = 1.6
"""Markers on the map are this much larger than in the scene."""
ARROW_STYLE = {"shaft_radius": 0.011, "head_radius": 0.026, "head_length": 0.055}
"""Arrow proportions [m] of the hand-force, push and gradient arrows."""
EMPTY_SEGMENTS = np.zeros((1, 2, 3))
LABEL_SCALE = 1.5
"""Screen size of the 3-D labels (viser: 12 CSS px at 1): 18 px, readable on a
projector at 1024×768."""
SMALL_LABEL_SCALE = 1.35
"""The axis letters of the GIWC slice: 16 px."""
ZMP_POST_HEIGHT = 0.3
"""Height of the ZMP posts [m]: they rise above the soles (the ankles are at
≈ 0.1 m), so a ZMP under a foot stays visible."""

Factory = Callable[[str], viser.SceneNodeHandle]
"""Creates one scene node under the given name."""


def rounded(v: npt.ArrayLike, decimals: int = 3) -> FloatArray:
    """Positions rounded to 1 mm: viser does not resend equal values, so markers
    of a robot at rest cost nothing."""
    return np.round(np.asarray(v, dtype=float), decimals)


def segments_or_empty(segments: FloatArray) -> npt.NDArray[np.float32]:
    return (segments if len(segments) else EMPTY_SEGMENTS).astype(np.float32)


class Twin:
    """A floor drawing in the scene and its magnified copy on the floor map.

    ``geometry`` twins hold world points (node at the origin); the map copy is
    the same points under a node placed and scaled so that a floor point p is
    drawn at map_centre + MAP_SCALE (p − stance_centre). ``marker`` twins are
    nodes placed at one point; the map copy is moved there and enlarged.
    """

    def __init__(
        self,
        make: Factory,
        name: str,
        marker: bool = False,
        make_map: Factory | None = None,
    ) -> None:
        self.world = make(f"/overlays/{name}")
        self.map = (make_map or make)(f"/overlays/map/{name}")
        self.marker = marker
        self.map.scale = MAP_MARKER_SCALE if marker else MAP_SCALE
        self.map_origin = np.zeros(3)
        """map_centre − MAP_SCALE stance_centre (world)."""
        self.stance_centre = np.zeros(2)

    def handles(self) -> tuple[viser.SceneNodeHandle, viser.SceneNodeHandle]:
        return self.world, self.map

    def set(self, **props: object) -> None:
        for handle in (self.world, self.map):
            for key, value in props.items():
                setattr(handle, key, value)

    def place(self, point: FloatArray) -> bool:
        """Marker twins: put the marker at ``point`` (world); False when the point
        is off the map (the map copy should then be hidden)."""
        self.world.position = rounded(point)
        on_map = self.map_origin + MAP_SCALE * np.array([point[0], point[1], 0.0])
        on_map[2] = 0.012
        self.map.position = rounded(on_map)
        centre = self.map_origin[:2] + MAP_SCALE * self.stance_centre
        return bool(np.abs(on_map[:2] - centre).max() <= MAP_SCALE * MAP_HALF_SIZE)

    def set_map_frame(self, origin: FloatArray, stance_centre: FloatArray) -> None:
        self.map_origin = origin
        self.stance_centre = np.asarray(stance_centre, dtype=float)[:2]
        if not self.marker:
            self.map.position = rounded(origin)


class NodeRegistry:
    """The overlay nodes by overlay key, with their map copies and content flags."""

    def __init__(self, scene: viser.SceneApi) -> None:
        self.scene = scene
        self.nodes: dict[str, list[viser.SceneNodeHandle]] = {}
        """Overlay key -> its scene nodes (map copies included)."""
        self.map_nodes: set[str] = set()
        """Names of the floor map's copies (shown only with the map on)."""
        self.has_content: dict[str, bool] = {}
        """Scene-node name -> whether it has something to show (else hidden)."""
        self.twins: list[Twin] = []

    def add(self, key: str, *handles: viser.SceneNodeHandle) -> None:
        self.nodes.setdefault(key, []).extend(handles)

    def twin(
        self,
        key: str,
        name: str,
        make: Factory,
        marker: bool = False,
        make_map: Factory | None = None,
    ) -> Twin:
        twin = Twin(make, name, marker, make_map)
        self.add(key, *twin.handles())
        self.map_nodes.add(twin.map.name)
        self.twins.append(twin)
        return twin

    def content(self, handle: viser.SceneNodeHandle, present: bool) -> None:
        self.has_content[handle.name] = present

    def set_arrows(self, handle: viser.ArrowsHandle, segments: FloatArray) -> None:
        """Show ``segments`` (k, 2, 3); an empty set hides the handle."""
        self.content(handle, len(segments) > 0)
        if len(segments):
            handle.points = np.round(segments, 3).astype(np.float32)

    # -- node factories --

    def lines(self, colour: Rgb, width: float) -> Factory:
        """Line segments of one colour, ``width`` pixels wide."""
        return lambda name: self.scene.add_line_segments(
            name,
            EMPTY_SEGMENTS,
            colors=colour,
            thickness=width,
            thickness_units="screen",
        )

    def disc(self, colour: Rgb, radius: float) -> Factory:
        """A flat disc on the floor (markers: CoM shadow, ZMPs)."""
        return lambda name: self.scene.add_cylinder(
            name, radius=radius, height=0.006, color=colour, cast_shadow=False
        )

    def post(self, colour: Rgb, radius: float, height: float) -> Factory:
        """A thin vertical post (markers that must stick out of a foot: ZMPs);
        placed at half its height."""
        return lambda name: self.scene.add_cylinder(
            name, radius=radius, height=height, color=colour, cast_shadow=False
        )

    def flat_mesh(self, colour: Rgb, opacity: float) -> Factory:
        """A see-through mesh, two-sided (floor areas)."""
        return lambda name: self.scene.add_mesh_simple(
            name,
            vertices=np.zeros((3, 3), dtype=np.float32),
            faces=np.array([[0, 1, 2]], dtype=np.uint32),
            color=colour,
            opacity=opacity,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
