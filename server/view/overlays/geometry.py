"""Overlay geometry: pure functions (numpy in, numpy out) and the overlay colours.

Frame positions from body poses, wrenches moved to the world origin, the ZMP of a
set of wrenches, arrow and polygon segments, friction pyramids, level sets of H,
clipping to the floor map, the margin colour scale. Tested in tests/test_overlays.py;
the scene nodes that draw them are in server/view/overlays/toggles.py and its parts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from server.core.types import FloatArray
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact, move_moment_point
from server.stability.support_areas import potential_grid

Rgb = tuple[int, int, int]

# --- constants ---------------------------------------------------------------------

MIN_ZMP_NORMAL_FORCE = 10.0
"""Below this total vertical ground force [N] the ZMP is undefined (robot airborne)."""
LEVEL_HALF_SIZE = 0.35
"""Half size of the square the level sets are computed on [m]."""
LEVEL_RESOLUTION = 0.01
"""Grid step of the level-set computation [m]."""
FLOOR_Z = 0.003
"""Height at which floor drawings sit, above the grid [m]."""
MIN_ARROW_LENGTH = 0.01
"""Arrows shorter than this are not drawn [m]."""

COLOURS: dict[str, Rgb] = {
    "commanded": (31, 111, 235),
    "measured": (235, 90, 0),
    "interaction": (130, 80, 223),
    "gradient": (10, 126, 110),
    "support": (36, 41, 47),
    "region": (84, 174, 255),
    "region_edge": (5, 80, 174),
    "feasible": (191, 135, 0),
    "external": (207, 34, 46),
    "drag": (191, 57, 137),
    "friction": (110, 119, 129),
    "slice": (165, 180, 252),
    "slice_edge": (55, 48, 163),
    "slice_dot": (207, 34, 46),
    "good": (45, 164, 78),
    "warn": (212, 167, 44),
    "bad": (207, 34, 46),
}
"""Overlay colours (RGB 0–255), chosen to stay distinct on a projector."""


def hex_colour(rgb: Rgb) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


# --- geometry: pure functions -------------------------------------------------------


def quat_wxyz_to_matrix(quat_wxyz: npt.ArrayLike) -> FloatArray:
    """(3, 3) rotation of a unit quaternion w-x-y-z."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def point_in_world(
    body_position: npt.ArrayLike, body_quat_wxyz: npt.ArrayLike, local: npt.ArrayLike
) -> FloatArray:
    """(3,) world position [m] of a point given in a body frame."""
    rot = quat_wxyz_to_matrix(body_quat_wxyz)
    return np.asarray(body_position, dtype=float) + rot @ np.asarray(local, float)


def point_in_body(
    body_position: npt.ArrayLike, body_quat_wxyz: npt.ArrayLike, world: npt.ArrayLike
) -> FloatArray:
    """(3,) body-frame coordinates [m] of a world point (inverse of point_in_world)."""
    rot = quat_wxyz_to_matrix(body_quat_wxyz)
    return rot.T @ (np.asarray(world, float) - np.asarray(body_position, float))


def wrench_at_origin(point: npt.ArrayLike, wrench: npt.ArrayLike) -> FloatArray:
    """(6,) a wrench (f, τ_p) with moment at ``point`` moved to the world origin.

    τ_o = τ_p + p × f (world axes) [N, N·m].
    """
    return move_moment_point(wrench, point, np.zeros(3))


def arrow_segments(
    origins: npt.ArrayLike,
    forces: npt.ArrayLike,
    newtons_per_metre: float,
    min_length: float = MIN_ARROW_LENGTH,
) -> FloatArray:
    """(k, 2, 3) arrows starting at ``origins`` (n, 3) [m] along ``forces`` (n, 3) [N].

    Length = |f| / ``newtons_per_metre``; arrows shorter than ``min_length`` [m]
    are dropped.
    """
    o = np.asarray(origins, dtype=float).reshape(-1, 3)
    f = np.asarray(forces, dtype=float).reshape(-1, 3)
    if not newtons_per_metre > 0:
        raise ValueError(f"newtons_per_metre must be > 0, got {newtons_per_metre}")
    tips = o + f / newtons_per_metre
    keep = np.linalg.norm(tips - o, axis=1) >= min_length
    return np.stack([o[keep], tips[keep]], axis=1)


def loop_segments(polygon: npt.ArrayLike, z: float = FLOOR_Z) -> FloatArray:
    """(k, 2, 3) closed outline of a (k, 2) polygon at height z [m]."""
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    if len(poly) < 2:
        return np.zeros((0, 2, 3))
    pts = np.c_[poly, np.full(len(poly), z)]
    return np.stack([pts, np.roll(pts, -1, axis=0)], axis=1)


def polygon_fan(
    polygon: npt.ArrayLike, z: float = FLOOR_Z
) -> tuple[FloatArray, npt.NDArray[np.uint32]]:
    """Triangle fan of a convex (k, 2) polygon: vertices (k, 3), faces (k − 2, 3)."""
    poly = np.asarray(polygon, dtype=float).reshape(-1, 2)
    vertices = np.c_[poly, np.full(len(poly), z)]
    faces = np.array([[0, i, i + 1] for i in range(1, len(poly) - 1)], dtype=np.uint32)
    return vertices, faces.reshape(-1, 3)


def friction_pyramid_segments(contact: Contact, height: float = 0.2) -> FloatArray:
    """(8, 2, 3) the 4 edges and the rim of a contact's friction pyramid [m].

    Edges along normal ± μ tangents (|f_x|, |f_y| ≤ μ f_z, eq. 6), drawn from the
    contact point up to ``height`` along the normal.
    """
    mu = contact.friction
    rot = contact.rotation
    tips = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        direction = rot @ np.array([sx * mu, sy * mu, 1.0])
        tips.append(contact.position + height * direction)
    tips_arr = np.array(tips)
    edges = np.stack([np.repeat(contact.position[None], 4, axis=0), tips_arr], axis=1)
    rim = np.stack([tips_arr, np.roll(tips_arr, -1, axis=0)], axis=1)
    return np.concatenate([edges, rim])


def level_set_segments(
    potential: BalancePotential,
    centre_xy: npt.ArrayLike,
    levels: Sequence[float],
    half_size: float = LEVEL_HALF_SIZE,
    resolution: float = LEVEL_RESOLUTION,
    z: float = FLOOR_Z,
) -> list[FloatArray]:
    """Level sets H = level on a square grid: per level, (k, 2, 3) segments [m]."""
    import contourpy

    centre = np.asarray(centre_xy, dtype=float)
    n = int(round(2 * half_size / resolution)) + 1
    xs = np.linspace(centre[0] - half_size, centre[0] + half_size, n)
    ys = np.linspace(centre[1] - half_size, centre[1] + half_size, n)
    _, _, values = potential_grid(potential, xs, ys)
    finite = np.isfinite(values)
    if not finite.any():
        return [np.zeros((0, 2, 3)) for _ in levels]
    # outside the GIWC H is +inf: a large finite value keeps the contours closed
    big = 10.0 * max(levels) if len(levels) else 1.0
    values = np.where(finite, np.minimum(values, big), big)
    gen = contourpy.contour_generator(xs, ys, values, line_type="SeparateCode")
    out = []
    for level in levels:
        lines, _ = gen.lines(level)
        segs = [
            np.stack([line[:-1], line[1:]], axis=1) for line in lines if len(line) > 1
        ]
        if segs:
            flat = np.concatenate(segs)
            out.append(np.concatenate([flat, np.full((*flat.shape[:2], 1), z)], axis=2))
        else:
            out.append(np.zeros((0, 2, 3)))
    return out


def clip_polygon_to_box(
    polygon: npt.ArrayLike, centre: npt.ArrayLike, half_size: float
) -> FloatArray:
    """(k, 2) a convex polygon clipped to a square (Sutherland–Hodgman)."""
    poly = [np.asarray(p, dtype=float) for p in np.asarray(polygon).reshape(-1, 2)]
    c = np.asarray(centre, dtype=float)
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            bound = c[axis] + sign * half_size

            def inside(
                p: FloatArray,
                axis: int = axis,
                sign: float = sign,
                bound: float = bound,
            ) -> bool:
                return sign * (p[axis] - bound) <= 0.0

            out: list[FloatArray] = []
            for k, cur in enumerate(poly):
                prev = poly[k - 1]
                if inside(cur):
                    if not inside(prev):
                        out.append(_cut(prev, cur, axis, bound))
                    out.append(cur)
                elif inside(prev):
                    out.append(_cut(prev, cur, axis, bound))
            poly = out
            if not poly:
                return np.zeros((0, 2))
    return np.array(poly).reshape(-1, 2)


def _cut(a: FloatArray, b: FloatArray, axis: int, bound: float) -> FloatArray:
    t = (bound - a[axis]) / (b[axis] - a[axis])
    return a + t * (b - a)


def segments_in_box(
    segments: npt.ArrayLike, centre: npt.ArrayLike, half_size: float
) -> FloatArray:
    """(k, 2, 3) the segments whose both ends lie in the square (x, y) box."""
    segs = np.asarray(segments, dtype=float).reshape(-1, 2, 3)
    c = np.asarray(centre, dtype=float)[:2]
    keep = np.all(np.abs(segs[:, :, :2] - c).max(axis=2) <= half_size, axis=1)
    return segs[keep]


def blend(a: Rgb, b: Rgb, t: float) -> Rgb:
    t = min(1.0, max(0.0, t))
    return tuple(int(round(x + (y - x) * t)) for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


def margin_colour(ratio: float) -> Rgb:
    """Colour of a stability margin as a share of the stance's best margin.

    ≤ 0 (outside the GIWC): red; 0.5 and above: green; amber in between.
    """
    if not math.isfinite(ratio) or ratio <= 0.0:
        return COLOURS["bad"]
    if ratio < 0.25:
        return blend(COLOURS["bad"], COLOURS["warn"], ratio / 0.25)
    return blend(COLOURS["warn"], COLOURS["good"], (ratio - 0.25) / 0.25)


def level_colour(index: int, count: int) -> Rgb:
    """Inner level sets green, outer ones red."""
    t = index / max(count - 1, 1)
    if t < 0.5:
        return blend(COLOURS["good"], COLOURS["warn"], 2 * t)
    return blend(COLOURS["warn"], COLOURS["bad"], 2 * t - 1)


def slice_moment_at_com(
    w_int_at_origin: npt.ArrayLike, com: npt.ArrayLike
) -> FloatArray:
    """(3,) moment [N·m] the balancing contacts must supply about the CoM (eq. 12).

    The static balancing wrench is w_bal = (m g e_z, c × m g e_z) − w_int at the
    origin; gravity has no moment about the CoM, so τ_bal,c = −(τ_int,o − c × f_int).
    """
    return -move_moment_point(w_int_at_origin, np.zeros(3), com)[3:]


def mesh_feature_edges(
    vertices: FloatArray, faces: npt.NDArray[np.integer], angle: float = 1e-3
) -> FloatArray:
    """(k, 2, 3) edges between non-coplanar faces of a triangulated convex mesh."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    sharp = mesh.face_adjacency_angles > angle
    edges = mesh.face_adjacency_edges[sharp]
    return mesh.vertices[edges]
