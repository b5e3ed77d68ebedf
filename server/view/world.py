"""The static world of the 3-D view: +z up, plain lights, the floor and its grid.

Built once by :class:`~server.view.scene_view.SceneView`; nothing here moves.
"""

from __future__ import annotations

import viser

SKY_LIGHT = 2.0
"""Hemisphere light intensity (with viser's default directional lights)."""


def build_world(scene: viser.SceneApi) -> None:
    """The static world: +z up, plain lights (no environment map), floor and grid."""
    scene.set_up_direction("+z")
    # Image-based lighting (viser's default environment map) makes a frame ~10x
    # slower in software WebGL and on weak GPUs; plain lights look as clear.
    scene.configure_environment_map(None)
    scene.add_light_hemisphere(
        "/lights/sky",
        sky_color=(255, 255, 255),
        ground_color=(150, 150, 160),
        intensity=SKY_LIGHT,
    )
    scene.add_box(
        "/floor/plane",
        dimensions=(8.0, 8.0, 0.01),
        color=(236, 239, 243),
        position=(0, 0, -0.0051),
        cast_shadow=False,  # a floor shadowing itself turns grey in patches
    )
    scene.add_grid(
        "/floor/grid",
        width=8.0,
        height=8.0,
        cell_size=0.25,
        section_size=1.0,
        position=(0, 0, 0.0),
    )
