"""Teaching overlays in the 3-D view: geometry from the snapshot, and their scene nodes.

The first half is pure geometry (numpy in, numpy out; tested in
tests/test_overlays.py): frame positions from body poses, wrenches moved to the
world origin, the ZMP of a set of wrenches, arrow and polygon segments, friction
pyramids, level sets of H. The second half is :class:`Overlays`, which creates every
scene node once and then only updates points, poses and colours.

Where the numbers come from (all read-only, in the viser streaming thread):

* the newest :class:`~server.snapshot.StateSnapshot` (CoM, body poses, the QP's
  contact wrenches, the hands' interaction wrenches, the F/T foot wrenches, the
  external forces);
* the balancing controller's contacts and GIWC (immutable objects, replaced as a
  whole on a contact switch). The view keeps its **own**
  :class:`BalancePotential` on that GIWC and feeds it the interaction
  wrench from the snapshot, so nothing here touches the controller's working state.

Geometry that is costly (CoM region, level sets, GIWC slice: a few ms each) is
rebuilt only when its inputs change by more than a threshold, one piece per frame,
at most :data:`REBUILD_HZ` times a second per piece.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt
import viser

from server.balance_potential import BalancePotential
from server.contact_model import Contact, move_moment_point
from server.giwc import GRAVITY, Giwc
from server.snapshot import StateSnapshot
from server.support_areas import (
    force_slice_mesh,
    potential_grid,
    static_com_polygon,
    support_polygon,
    zmp_of_wrench,
)

log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
Rgb = tuple[int, int, int]

# --- constants ---------------------------------------------------------------------

MIN_ZMP_NORMAL_FORCE = 10.0
"""Below this total vertical ground force [N] the ZMP is undefined (robot airborne)."""
SLICE_NEWTONS_PER_METRE = 1500.0
"""Drawing scale of the GIWC force slice: 1 m = 1500 N."""
SLICE_CLIP = 1350.0
"""The force slice is clipped to |f_j| ≤ this [N] (the foot cone is unbounded)."""
SLICE_OFFSET = np.array([-0.1, 1.0, 0.0])
"""Where the slice's force origin sits, from the stance centre on the floor [m]."""
LEVEL_RATIOS = (1.1, 1.3, 1.7, 2.5, 4.0)
"""Level sets drawn at H = ratio × min H."""
LEVEL_HALF_SIZE = 0.35
"""Half size of the square the level sets are computed on [m]."""
LEVEL_RESOLUTION = 0.01
"""Grid step of the level-set computation [m]."""
FLOOR_Z = 0.003
"""Height at which floor drawings sit, above the grid [m]."""
REBUILD_HZ = 2.0
"""Largest rebuild rate of each costly geometry piece [Hz]."""
WRENCH_FORCE_TOLERANCE = 5.0
"""Interaction force change [N] that triggers a rebuild of region and level sets."""
WRENCH_MOMENT_TOLERANCE = 4.0
"""Interaction moment change [N·m] that triggers a rebuild."""
SLICE_COM_TOLERANCE = 0.015
"""CoM displacement [m] that triggers a rebuild of the GIWC slice."""
DEFAULT_NEWTONS_PER_METRE = 1000.0
"""Default contact-force arrow scale [N/m] (a foot carries ≈ 440 N)."""
DEFAULT_PUSH_NEWTONS_PER_METRE = 300.0
"""Default push arrow scale [N/m] (pushes are tens to hundreds of N)."""
MIN_ARROW_LENGTH = 0.01
"""Arrows shorter than this are not drawn [m]."""
MAP_SCALE = 2.5
"""Magnification of the floor map."""
MAP_HALF_SIZE = 0.24
"""Half size of the floor area the map shows [m] (the board is 1.2 m wide)."""
MAP_OFFSET = np.array([0.55, -1.1, 0.0])
"""Floor-map centre, from the stance centre [m] (in front of the robot, right)."""
MAP_MARKER_SCALE = 1.6
"""Markers on the map are this much larger than in the scene."""
DEFAULT_ROBOT_OPACITY = 0.5
"""The robot is drawn see-through by default: CoM and foot forces are inside it."""
MAX_LABELS = 6
"""External-force labels kept in the scene (one per force)."""

COLOURS: dict[str, Rgb] = {
    "commanded": (31, 111, 235),
    "measured": (251, 133, 0),
    "interaction": (130, 80, 223),
    "gradient": (10, 126, 110),
    "support": (36, 41, 47),
    "region": (84, 174, 255),
    "region_edge": (5, 80, 174),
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


def total_wrench_at_origin(
    wrenches: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
) -> FloatArray:
    """(6,) sum of ``(point, wrench at point)`` pairs, moment at the world origin."""
    total = np.zeros(6)
    for point, wrench in wrenches:
        total += wrench_at_origin(point, wrench)
    return total


def zmp(
    wrenches: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
    plane_height: float = 0.0,
    min_normal_force: float = MIN_ZMP_NORMAL_FORCE,
) -> FloatArray | None:
    """(2,) ZMP [m] on the plane z = h of ground wrenches on the robot, or None.

    With (f, τ) the total wrench at the world origin, the ZMP is the point of the
    plane where the moment has no horizontal part: p × f = τ in x and y gives
    p_x = (h f_x − τ_y) / f_z and p_y = (h f_y + τ_x) / f_z
    (:func:`server.support_areas.zmp_of_wrench`). None when f_z < ``min_normal_force``.
    """
    total = total_wrench_at_origin(wrenches)
    if not total[2] >= min_normal_force:
        return None
    return zmp_of_wrench(total, plane_height)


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
    w = np.asarray(w_int_at_origin, dtype=float)
    c = np.asarray(com, dtype=float)
    return -(w[3:] - np.cross(c, w[:3]))


def mesh_feature_edges(
    vertices: FloatArray, faces: npt.NDArray[np.integer], angle: float = 1e-3
) -> FloatArray:
    """(k, 2, 3) edges between non-coplanar faces of a triangulated convex mesh."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    sharp = mesh.face_adjacency_angles > angle
    edges = mesh.face_adjacency_edges[sharp]
    return mesh.vertices[edges]


# --- per-frame quantities ------------------------------------------------------------


@dataclass(frozen=True)
class SiteTable:
    """End-effector sites of a compiled model: name -> (body id, body-frame offset)."""

    sites: dict[str, tuple[int, FloatArray]]
    bodies: dict[str, int]
    """Body or alias name -> body id (for external forces)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel, aliases: dict[str, str]) -> SiteTable:
        sites = {
            model.site(i).name: (int(model.site_bodyid[i]), model.site_pos[i].copy())
            for i in range(model.nsite)
        }
        bodies = {model.body(i).name: i for i in range(model.nbody)}
        for alias, link in aliases.items():
            if link in bodies:
                bodies[alias] = bodies[link]
        return cls(sites, bodies)

    def site_position(self, snap: StateSnapshot, name: str) -> FloatArray | None:
        entry = self.sites.get(name)
        if entry is None or entry[0] >= len(snap.body_xpos):
            return None
        body, offset = entry
        return point_in_world(snap.body_xpos[body], snap.body_xquat[body], offset)


@dataclass
class Stance:
    """What depends only on the contact configuration (rebuilt on a switch)."""

    contacts: tuple[Contact, ...]
    giwc: Giwc
    potential: BalancePotential
    """The view's own potential on the controller's GIWC."""
    support: FloatArray
    """(k, 2) support polygon [m]."""
    centre: FloatArray
    """(3,) stance centre (GIWC reference point) [m]."""
    best_margin: float
    """min d_i at the optimum of H without interaction [N] (colour reference)."""
    map_centre: FloatArray
    """(2,) what the floor map centres on: the optimum CoM position without
    interaction (eq. 16), or the stance centre [m]."""

    @classmethod
    def from_contacts(
        cls, contacts: tuple[Contact, ...], giwc: Giwc, mass: float
    ) -> Stance:
        potential = BalancePotential(giwc, mass)
        optimum = potential.argmin()
        best = optimum.margin if optimum.feasible else 1.0
        centre = giwc.reference_point.copy()
        focus = optimum.com_xy if optimum.feasible else None
        return cls(
            contacts,
            giwc,
            potential,
            support_polygon(contacts),
            centre,
            max(best, 1e-9),
            centre[:2].copy() if focus is None else np.asarray(focus, float).copy(),
        )


@dataclass
class Frame:
    """Everything the overlays and plots draw at one instant (world, SI units)."""

    time: float
    com: FloatArray
    w_int_at_origin: FloatArray
    """(6,) interaction wrenches on the robot (controller's, commanded) at origin."""
    margin: float
    """min d_i [N] at the CoM (> 0 inside the GIWC)."""
    margin_ratio: float
    potential: float
    """H [1/N], inf outside."""
    com_force_xy: FloatArray
    """(2,) −k_b ∇H [N] (eq. 15 without damping)."""
    zmp_commanded: FloatArray | None
    zmp_measured: FloatArray | None
    commanded_points: FloatArray
    commanded_forces: FloatArray
    measured_points: FloatArray
    measured_forces: FloatArray
    hand_points: FloatArray
    hand_forces: FloatArray
    hand_force_by_name: dict[str, FloatArray]
    external: list[tuple[FloatArray, FloatArray, str]] = field(default_factory=list)
    """(world point, force, source) of each active external force."""


def _as_array(values: Sequence[Sequence[float]], width: int) -> FloatArray:
    return np.asarray(values, dtype=float).reshape(-1, width)


def derive_frame(
    snap: StateSnapshot, sites: SiteTable, stance: Stance | None, k_b: float
) -> Frame:
    """The overlay quantities of one snapshot (cheap: a few hundred µs)."""
    ctrl = snap.controller
    com = np.asarray(snap.com, dtype=float)
    # interaction wrenches (commanded F_int on the robot), at the hand frames
    hand_pts, hand_f, by_name, pairs = [], [], {}, []
    for name, wrench in (ctrl.get("interaction_wrenches") or {}).items():
        p = sites.site_position(snap, name)
        if p is None:
            continue
        w = np.asarray(wrench, dtype=float)
        hand_pts.append(p)
        hand_f.append(w[:3])
        by_name[name] = w[:3]
        pairs.append((p, w))
    w_int = total_wrench_at_origin(pairs)
    # commanded contact wrenches (QP), at the contact points
    cmd_pts, cmd_f, ground = [], [], []
    contact_by_name = {c.name: c for c in stance.contacts} if stance else {}
    for name, wrench in (ctrl.get("contact_wrenches") or {}).items():
        contact = contact_by_name.get(name)
        if contact is None:
            continue
        w = np.asarray(wrench, dtype=float)
        cmd_pts.append(contact.position)
        cmd_f.append(w[:3])
        if contact.normal[2] > math.cos(math.radians(15.0)):
            ground.append((contact.position, w))
    plane = float(np.mean([p[2] for p, _ in ground])) if ground else 0.0
    zmp_cmd = zmp(ground, plane) if ground else None
    # measured foot wrenches (F/T sensors), at the sole sites
    meas_pts, meas_f, meas_pairs = [], [], []
    for name, wrench in snap.foot_wrenches.items():
        p = sites.site_position(snap, name)
        if p is None:
            continue
        w = np.asarray(wrench, dtype=float)
        meas_pts.append(p)
        meas_f.append(w[:3])
        if w[2] > MIN_ZMP_NORMAL_FORCE:
            meas_pairs.append((p, w))
    zmp_meas = zmp(meas_pairs, plane) if meas_pairs else None
    # external forces at their application points
    external = []
    for force in snap.forces:
        body = sites.bodies.get(str(force.get("body")))
        if body is None or body >= len(snap.body_xpos):
            continue
        point = point_in_world(
            snap.body_xpos[body], snap.body_xquat[body], force.get("point", (0, 0, 0))
        )
        external.append(
            (point, np.asarray(force["force"], dtype=float), str(force.get("source")))
        )
    # potential at the CoM under the current interaction
    h, margin, ratio, grad_force = math.inf, -math.inf, 0.0, np.zeros(2)
    if stance is not None:
        stance.potential.update_interaction_wrench_at_origin(w_int)
        value, grad, feasible = stance.potential.evaluate(com[:2])
        margin = stance.potential.margin(com[:2])
        ratio = margin / stance.best_margin
        h = value
        if feasible:
            grad_force = -k_b * grad
    return Frame(
        time=snap.time,
        com=com,
        w_int_at_origin=w_int,
        margin=margin,
        margin_ratio=ratio,
        potential=h,
        com_force_xy=grad_force,
        zmp_commanded=zmp_cmd,
        zmp_measured=zmp_meas,
        commanded_points=_as_array(cmd_pts, 3),
        commanded_forces=_as_array(cmd_f, 3),
        measured_points=_as_array(meas_pts, 3),
        measured_forces=_as_array(meas_f, 3),
        hand_points=_as_array(hand_pts, 3),
        hand_forces=_as_array(hand_f, 3),
        hand_force_by_name=by_name,
        external=external,
    )


# --- scene nodes ---------------------------------------------------------------------


@dataclass
class OverlaySpec:
    """One toggleable overlay: its GUI label, legend and default visibility."""

    key: str
    label: str
    legend: str
    """HTML (colour swatches and short words)."""
    visible: bool = True


def _swatch(colour: Rgb, text: str, shape: str = "■") -> str:
    return (
        f"<span style='color:{hex_colour(colour)};font-size:1.1em'>{shape}</span>"
        f"&nbsp;{text}"
    )


SPECS: tuple[OverlaySpec, ...] = (
    OverlaySpec(
        "com",
        "CoM and margin",
        _swatch(COLOURS["good"], "CoM, colour = stability margin", "●")
        + " (green large → "
        + _swatch(COLOURS["bad"], "none", "●")
        + "); shadow = its ground projection",
    ),
    OverlaySpec(
        "zmp",
        "ZMP",
        _swatch(COLOURS["commanded"], "commanded (QP)", "⬤")
        + " &nbsp; "
        + _swatch(COLOURS["measured"], "measured (F/T)", "⬤"),
    ),
    OverlaySpec(
        "support_polygon",
        "Support polygon",
        _swatch(COLOURS["support"], "hull of the feet on the ground", "▭"),
    ),
    OverlaySpec(
        "com_region",
        "CoM region",
        _swatch(
            COLOURS["region"], "static-equilibrium CoM positions under the hand forces"
        ),
    ),
    OverlaySpec(
        "potential",
        "Level sets of H",
        _swatch(COLOURS["good"], "H = 1.1 H<sub>min</sub>", "◯")
        + " … "
        + _swatch(COLOURS["bad"], "4 H<sub>min</sub>", "◯")
        + "; "
        + _swatch(COLOURS["gradient"], "−k<sub>b</sub>∇H [N] at the CoM", "➜"),
    ),
    OverlaySpec(
        "giwc_slice",
        "GIWC force slice",
        _swatch(COLOURS["slice"], "contact forces that can balance the robot")
        + f" (1 m = {SLICE_NEWTONS_PER_METRE:.0f} N); "
        + _swatch(COLOURS["slice_dot"], "required force", "●"),
    ),
    OverlaySpec(
        "friction",
        "Friction pyramids",
        _swatch(
            COLOURS["friction"],
            "|f<sub>t</sub>| ≤ μ f<sub>n</sub> at each balancing contact",
            "△",
        ),
        visible=False,
    ),
    OverlaySpec(
        "contact_forces",
        "Contact forces",
        _swatch(COLOURS["commanded"], "commanded (QP)", "➜")
        + " &nbsp; "
        + _swatch(COLOURS["measured"], "measured (MuJoCo)", "➜")
        + " &nbsp; "
        + _swatch(COLOURS["interaction"], "expected at the hands", "➜"),
    ),
    OverlaySpec(
        "floor_map",
        f"Floor map ×{MAP_SCALE:g}",
        "the floor drawings magnified, seen from above (x forward, y left)",
    ),
    OverlaySpec(
        "external_forces",
        "External forces",
        _swatch(COLOURS["external"], "pushes and loads", "➜")
        + " &nbsp; "
        + _swatch(COLOURS["drag"], "your shift-drag", "➜"),
    ),
)
"""Overlays in GUI order."""


class _Throttle:
    """At most ``rate`` triggers per second, and only when marked dirty."""

    def __init__(self, rate: float) -> None:
        self.period = 1.0 / rate
        self.last = -math.inf
        self.dirty = True

    def due(self, now: float) -> bool:
        return self.dirty and now - self.last >= self.period

    def done(self, now: float) -> None:
        self.last = now
        self.dirty = False


ARROW_STYLE = {"shaft_radius": 0.011, "head_radius": 0.026, "head_length": 0.055}
EMPTY_SEGMENTS = np.zeros((1, 2, 3))


class _Twin:
    """A floor drawing in the scene and its magnified copy on the floor map.

    ``geometry`` twins hold world points (node at the origin); the map copy is
    the same points under a node placed and scaled so that a floor point p is
    drawn at map_centre + MAP_SCALE (p − stance_centre). ``marker`` twins are
    nodes placed at one point; the map copy is moved there and enlarged.
    """

    def __init__(
        self,
        make: Callable[[str], viser.SceneNodeHandle],
        name: str,
        marker: bool = False,
        make_map: Callable[[str], viser.SceneNodeHandle] | None = None,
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
        self.world.position = _rounded(point)
        on_map = self.map_origin + MAP_SCALE * np.array([point[0], point[1], 0.0])
        on_map[2] = 0.012
        self.map.position = _rounded(on_map)
        centre = self.map_origin[:2] + MAP_SCALE * self.stance_centre
        return bool(np.abs(on_map[:2] - centre).max() <= MAP_SCALE * MAP_HALF_SIZE)

    def set_map_frame(self, origin: FloatArray, stance_centre: FloatArray) -> None:
        self.map_origin = origin
        self.stance_centre = np.asarray(stance_centre, dtype=float)[:2]
        if not self.marker:
            self.map.position = _rounded(origin)


class Overlays:
    """All overlay scene nodes, created once; :meth:`update` moves them each frame."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.newtons_per_metre = DEFAULT_NEWTONS_PER_METRE
        """Scale of the contact-force arrows [N/m]."""
        self.push_newtons_per_metre = DEFAULT_PUSH_NEWTONS_PER_METRE
        """Scale of the push, drag and −k_b∇H arrows [N/m] (tens of N, not hundreds)."""
        self.visible = {spec.key: spec.visible for spec in SPECS}
        self.checkboxes: dict[str, viser.GuiCheckboxHandle] = {}
        self.on_robot_opacity: Callable[[float], None] | None = None
        """Called with the robot-opacity slider's value (set by the scene view)."""
        self.nodes: dict[str, list[viser.SceneNodeHandle]] = {}
        """Overlay key -> its scene nodes (map copies included)."""
        self._map_nodes: set[str] = set()
        self._has_content: dict[str, bool] = {}
        """Scene-node name -> whether it has something to show (else hidden)."""
        self.stance: Stance | None = None
        self._stance_key: object = None
        self._region_throttle = _Throttle(REBUILD_HZ)
        self._slice_throttle = _Throttle(REBUILD_HZ)
        self._region_wrench = np.full(6, np.inf)
        self._slice_inputs = (np.full(3, np.inf), np.full(3, np.inf))
        self._com_colour: Rgb = COLOURS["good"]
        self.rebuilds = 0
        self._create_nodes()

    # -- construction --

    def _add(self, key: str, *handles: viser.SceneNodeHandle) -> None:
        self.nodes.setdefault(key, []).extend(handles)

    def _twin(
        self,
        key: str,
        name: str,
        make: Callable[[str], viser.SceneNodeHandle],
        marker: bool = False,
        make_map: Callable[[str], viser.SceneNodeHandle] | None = None,
    ) -> _Twin:
        twin = _Twin(make, name, marker, make_map)
        self._add(key, *twin.handles())
        self._map_nodes.add(twin.map.name)
        self._twins.append(twin)
        return twin

    def _create_nodes(self) -> None:
        scene = self.server.scene
        c = COLOURS
        self._twins: list[_Twin] = []

        def lines(colour: Rgb, width: float) -> Callable[[str], viser.SceneNodeHandle]:
            return lambda name: scene.add_line_segments(
                name,
                EMPTY_SEGMENTS,
                colors=colour,
                thickness=width,
                thickness_units="screen",
            )

        def disc(colour: Rgb, radius: float) -> Callable[[str], viser.SceneNodeHandle]:
            return lambda name: scene.add_cylinder(
                name, radius=radius, height=0.006, color=colour, cast_shadow=False
            )

        def flat_mesh(
            colour: Rgb, opacity: float
        ) -> Callable[[str], viser.SceneNodeHandle]:
            return lambda name: scene.add_mesh_simple(
                name,
                vertices=np.zeros((3, 3), dtype=np.float32),
                faces=np.array([[0, 1, 2]], dtype=np.uint32),
                color=colour,
                opacity=opacity,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
            )

        # CoM: sphere (scene only), ground projection (both), plumb line (scene)
        self._com_marker = scene.add_icosphere(
            "/overlays/com/marker", radius=0.045, color=c["good"], subdivisions=3
        )
        self._com_plumb = lines((90, 90, 90), 2.0)("/overlays/com/plumb")
        self._add("com", self._com_marker, self._com_plumb)
        self._com_shadow = self._twin("com", "com/shadow", disc(c["good"], 0.04), True)

        self._zmp_cmd = self._twin(
            "zmp", "zmp/commanded", disc(c["commanded"], 0.03), True
        )
        self._zmp_meas = self._twin(
            "zmp", "zmp/measured", disc(c["measured"], 0.02), True
        )
        self._support = self._twin(
            "support_polygon", "support_polygon", lines(c["support"], 4.0)
        )
        self._region_fill = self._twin(
            "com_region", "com_region/fill", flat_mesh(c["region"], 0.4)
        )
        self._region_edge = self._twin(
            "com_region", "com_region/edge", lines(c["region_edge"], 2.5)
        )
        # per-vertex colours from the start: viser's client does not recompile a
        # line material that switches from one colour to per-vertex colours (the
        # lines would turn white)
        level_colours = np.broadcast_to(np.array(c["good"], np.uint8), (1, 2, 3))
        self._levels = self._twin(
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
        self._gradient = self._twin(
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
        self._friction = lines(c["friction"], 1.5)("/overlays/friction")
        self._add("friction", self._friction)

        # the floor map's board, frame and title
        side = 2 * MAP_HALF_SIZE * MAP_SCALE
        self._map_board = scene.add_box(
            "/overlays/map/board",
            dimensions=(side + 0.08, side + 0.08, 0.004),
            color=(255, 255, 255),
            cast_shadow=False,
            receive_shadow=False,
        )
        self._map_frame = lines((110, 119, 129), 1.5)("/overlays/map/frame")
        self._map_title = scene.add_label(
            "/overlays/map/title",
            f"Floor map, {MAP_SCALE:g} times magnified (top view)",
            anchor="bottom-center",
            font_screen_scale=0.9,
        )
        self._map_axes = scene.add_arrows(
            "/overlays/map/axes",
            np.zeros((2, 2, 3)),
            colors=np.array([[200, 40, 40], [40, 150, 40]]),
            shaft_radius=0.006,
            head_radius=0.016,
            head_length=0.04,
        )
        self._add(
            "floor_map",
            self._map_board,
            self._map_frame,
            self._map_title,
            self._map_axes,
        )

        # GIWC force slice
        self._slice_mesh = scene.add_mesh_simple(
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
        self._slice_edges = lines(c["slice_edge"], 1.5)("/overlays/giwc_slice/edges")
        self._slice_dot = scene.add_icosphere(
            "/overlays/giwc_slice/dot", radius=0.03, color=c["slice_dot"]
        )
        self._slice_axes = scene.add_arrows(
            "/overlays/giwc_slice/axes",
            np.zeros((3, 2, 3)),
            colors=np.array([[200, 40, 40], [40, 150, 40], [40, 70, 200]]),
            shaft_radius=0.006,
            head_radius=0.016,
            head_length=0.04,
        )
        self._slice_axis_labels = [
            scene.add_label(
                f"/overlays/giwc_slice/axis_{axis}",
                f"f{axis}",
                anchor="center-left",
                font_screen_scale=0.8,
            )
            for axis in "xyz"
        ]
        self._slice_label = scene.add_label(
            "/overlays/giwc_slice/label",
            f"GIWC force slice\n1 m = {SLICE_NEWTONS_PER_METRE:.0f} N",
            anchor="bottom-center",
            font_screen_scale=0.9,
        )
        self._add(
            "giwc_slice",
            self._slice_mesh,
            self._slice_edges,
            self._slice_dot,
            self._slice_axes,
            self._slice_label,
            *self._slice_axis_labels,
        )

        # force arrows: measured drawn thick, commanded thin inside it
        self._meas_arrows = scene.add_arrows(
            "/overlays/contact_forces/measured",
            EMPTY_SEGMENTS,
            colors=c["measured"],
            shaft_radius=0.018,
            head_radius=0.038,
            head_length=0.06,
        )
        self._cmd_arrows = scene.add_arrows(
            "/overlays/contact_forces/commanded",
            EMPTY_SEGMENTS,
            colors=c["commanded"],
            shaft_radius=0.009,
            head_radius=0.022,
            head_length=0.07,
        )
        self._hand_arrows = scene.add_arrows(
            "/overlays/contact_forces/hands",
            EMPTY_SEGMENTS,
            colors=c["interaction"],
            **ARROW_STYLE,
        )
        self._add(
            "contact_forces", self._meas_arrows, self._cmd_arrows, self._hand_arrows
        )
        self._ext_arrows = scene.add_arrows(
            "/overlays/external_forces/arrows",
            EMPTY_SEGMENTS,
            colors=c["external"],
            shaft_radius=0.014,
            head_radius=0.032,
            head_length=0.07,
        )
        self._ext_labels = [
            scene.add_label(
                f"/overlays/external_forces/label_{i}",
                "",
                anchor="bottom-left",
                visible=False,
            )
            for i in range(MAX_LABELS)
        ]
        self._add("external_forces", self._ext_arrows, *self._ext_labels)
        for handles in self.nodes.values():
            for h in handles:
                h.visible = False

    def build_gui(self) -> None:
        """Robot opacity, checkboxes with legends, arrow scale (current container)."""
        gui = self.server.gui
        opacity = gui.add_slider(
            "Robot opacity",
            min=0.1,
            max=1.0,
            step=0.05,
            initial_value=DEFAULT_ROBOT_OPACITY,
            hint="See-through robot: the CoM and the contact forces are inside it.",
        )

        @opacity.on_update
        def _(event: viser.GuiEvent) -> None:
            if self.on_robot_opacity is not None:
                self.on_robot_opacity(float(event.target.value))

        for spec in SPECS:
            box = gui.add_checkbox(spec.label, initial_value=spec.visible)
            gui.add_html(
                "<div style='font-size:0.8em;line-height:1.35;margin:-0.3em 0 0.35em "
                f"1.9em;color:#3d444d'>{spec.legend}</div>"
            )
            self.checkboxes[spec.key] = box

            def on_toggle(event: viser.GuiEvent, key: str = spec.key) -> None:
                self.set_visible(key, bool(event.target.value))

            box.on_update(on_toggle)
        contact_scale = gui.add_slider(
            "Contact arrows [N/m]",
            min=100.0,
            max=4000.0,
            step=50.0,
            initial_value=self.newtons_per_metre,
            hint="Contact and hand forces: an arrow 1 m long is this many newtons.",
        )
        push_scale = gui.add_slider(
            "Push arrows [N/m]",
            min=50.0,
            max=2000.0,
            step=25.0,
            initial_value=self.push_newtons_per_metre,
            hint="Pushes, loads, shift-drag and −k_b∇H: newtons per metre of arrow.",
        )

        @contact_scale.on_update
        def _(event: viser.GuiEvent) -> None:
            self.newtons_per_metre = float(event.target.value)

        @push_scale.on_update
        def _(event: viser.GuiEvent) -> None:
            self.push_newtons_per_metre = float(event.target.value)

    def set_visible(self, key: str, visible: bool) -> None:
        """Show or hide one overlay (its nodes follow on the next frame)."""
        if key not in self.visible:
            raise KeyError(f"Unknown overlay '{key}'; valid: {', '.join(self.visible)}")
        self.visible[key] = visible
        if visible:  # geometry may be stale: rebuild soon
            self._region_throttle.dirty = True
            self._slice_throttle.dirty = True

    def node_visible(self, key: str) -> bool:
        """Whether any scene node of the overlay is currently shown (tests)."""
        return any(bool(h.visible) for h in self.nodes[key])

    # -- stance --

    def set_stance(
        self, contacts: tuple[Contact, ...], giwc: Giwc | None, mass: float
    ) -> None:
        """Adopt the controller's contacts and GIWC (no-op when unchanged)."""
        key = (id(giwc), tuple(c.name for c in contacts))
        if key == self._stance_key:
            return
        self._stance_key = key
        if giwc is None or not contacts:
            self.stance = None
            return
        stance = Stance.from_contacts(contacts, giwc, mass)
        self.stance = stance
        self._region_throttle.dirty = True
        self._slice_throttle.dirty = True
        self._region_wrench = np.full(6, np.inf)
        # the map: the board sits beside the stance; its drawings are centred on
        # the optimum CoM position (the node frame of the map copies)
        centre = np.array([stance.centre[0], stance.centre[1], 0.0])
        focus = np.array([stance.map_centre[0], stance.map_centre[1], 0.0])
        map_centre = centre + MAP_OFFSET
        origin = map_centre - MAP_SCALE * focus
        for twin in self._twins:
            twin.set_map_frame(origin, focus)
        self._map_board.position = _rounded(map_centre + [0, 0, 0.002])
        half = MAP_HALF_SIZE * MAP_SCALE
        rim = half + 0.04
        corners = map_centre[:2] + rim * np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]])
        self._map_frame.points = loop_segments(corners, 0.006).astype(np.float32)
        self._map_title.position = _rounded(map_centre + [half + 0.05, 0.0, 0.02])
        corner = map_centre + [-half + 0.05, -half + 0.05, 0.012]
        self._map_axes.points = np.array(
            [[corner, corner + [0.25, 0, 0]], [corner, corner + [0, 0.25, 0]]],
            dtype=np.float32,
        )
        self._support.world.points = _segments_or_empty(loop_segments(stance.support))
        support = clip_polygon_to_box(stance.support, focus[:2], MAP_HALF_SIZE)
        self._support.map.points = _segments_or_empty(loop_segments(support))
        self._friction.points = _segments_or_empty(
            np.concatenate([friction_pyramid_segments(c) for c in contacts])
        )

    # -- per frame --

    def update(self, frame: Frame) -> None:
        """Move markers and arrows to ``frame``; rebuild one stale geometry piece."""
        v = self.visible
        if v["com"]:
            self._update_com(frame)
        if v["zmp"]:
            self._place_disc(self._zmp_cmd, frame.zmp_commanded, FLOOR_Z + 0.004)
            self._place_disc(self._zmp_meas, frame.zmp_measured, FLOOR_Z + 0.008)
        npm = self.newtons_per_metre
        if v["potential"]:
            origin = np.array([frame.com[0], frame.com[1], 0.02])
            force = np.array([*frame.com_force_xy, 0.0])
            segs = arrow_segments(origin, force, self.push_newtons_per_metre)
            self._content(self._gradient.world, len(segs) > 0)
            self._content(self._gradient.map, len(segs) > 0)
            if len(segs):
                self._gradient.world.points = np.round(segs, 3).astype(np.float32)
                # on the map the arrow keeps its length in newtons per metre
                short = segs.copy()
                short[:, 1] = segs[:, 0] + (segs[:, 1] - segs[:, 0]) / MAP_SCALE
                self._gradient.map.points = np.round(short, 3).astype(np.float32)
        if v["contact_forces"]:
            self._set_arrows(
                self._cmd_arrows,
                arrow_segments(frame.commanded_points, frame.commanded_forces, npm),
            )
            self._set_arrows(
                self._meas_arrows,
                arrow_segments(frame.measured_points, frame.measured_forces, npm),
            )
            self._set_arrows(
                self._hand_arrows,
                arrow_segments(frame.hand_points, frame.hand_forces, npm),
            )
        if v["external_forces"]:
            self._update_external(frame)
        self._rebuild_one(frame)
        self._apply_visibility()

    def _apply_visibility(self) -> None:
        """A node is shown iff its overlay is on and it has content; map copies
        also need the floor map on."""
        map_on = self.visible["floor_map"] and self.stance is not None
        for key, handles in self.nodes.items():
            on = self.visible[key] and (self.stance is not None or key == "com")
            for h in handles:
                shown = on and self._has_content.get(h.name, True)
                if h.name in self._map_nodes:
                    shown = shown and map_on
                h.visible = shown

    def _content(self, handle: viser.SceneNodeHandle, present: bool) -> None:
        self._has_content[handle.name] = present

    def _update_com(self, frame: Frame) -> None:
        self._com_marker.position = _rounded(frame.com)
        colour = margin_colour(frame.margin_ratio)
        if colour != self._com_colour:
            self._com_marker.color = colour
            self._com_shadow.set(color=colour)
            self._com_colour = colour
        ground = np.array([frame.com[0], frame.com[1], FLOOR_Z + 0.002])
        self._content(self._com_shadow.map, self._com_shadow.place(ground))
        self._com_plumb.points = np.array(
            [[frame.com, ground]], dtype=np.float32
        ).round(3)

    def _place_disc(self, disc: _Twin, xy: FloatArray | None, z: float) -> None:
        self._content(disc.world, xy is not None)
        on_map = xy is not None and disc.place(np.array([xy[0], xy[1], z]))
        self._content(disc.map, on_map)

    def _set_arrows(self, handle: viser.ArrowsHandle, segments: FloatArray) -> None:
        """Show ``segments`` (k, 2, 3); an empty set hides the handle."""
        self._content(handle, len(segments) > 0)
        if len(segments):
            handle.points = np.round(segments, 3).astype(np.float32)

    def _update_external(self, frame: Frame) -> None:
        npm = self.push_newtons_per_metre
        shown = [(p, f, s) for p, f, s in frame.external if s != "drag"]
        # pushes are drawn ending at the point they push (tail outside the body)
        tails = _as_array([p - f / npm for p, f, _ in shown], 3)
        forces = _as_array([f for _, f, _ in shown], 3)
        self._set_arrows(self._ext_arrows, arrow_segments(tails, forces, npm))
        for i, label in enumerate(self._ext_labels):
            if i < len(shown):
                p, f, _ = shown[i]
                label.text = f"{np.linalg.norm(f):.0f} N"
                label.position = _rounded(p - f / npm)
            self._content(label, i < len(shown))

    # -- geometry rebuilds (costly; one per frame, throttled) --

    def _rebuild_one(self, frame: Frame) -> None:
        stance = self.stance
        if stance is None:
            return
        now = time.monotonic()
        w = frame.w_int_at_origin
        dw = np.abs(w - self._region_wrench)
        if (
            dw[:3].max() > WRENCH_FORCE_TOLERANCE
            or dw[3:].max() > WRENCH_MOMENT_TOLERANCE
        ):
            self._region_throttle.dirty = True
        moment = slice_moment_at_com(w, frame.com)
        last_moment, last_com = self._slice_inputs
        if (
            np.abs(moment - last_moment).max() > WRENCH_MOMENT_TOLERANCE
            or np.linalg.norm(frame.com - last_com) > SLICE_COM_TOLERANCE
        ):
            self._slice_throttle.dirty = True
        wants_region = self.visible["com_region"] or self.visible["potential"]
        if wants_region and self._region_throttle.due(now):
            self._rebuild_region(stance, w)
            self._region_wrench = w.copy()
            self._region_throttle.done(now)
            self.rebuilds += 1
        elif self.visible["giwc_slice"] and self._slice_throttle.due(now):
            self._rebuild_slice(stance, frame, moment)
            self._slice_inputs = (moment, frame.com.copy())
            self._slice_throttle.done(now)
            self.rebuilds += 1

    def _rebuild_region(self, stance: Stance, w_int: FloatArray) -> None:
        pot = stance.potential
        pot.update_interaction_wrench_at_origin(w_int)
        centre = stance.map_centre
        region = static_com_polygon(pot, box_half_size=3.0)
        for twin, poly in (
            (self._region_fill.world, region),
            (self._region_fill.map, clip_polygon_to_box(region, centre, MAP_HALF_SIZE)),
        ):
            self._content(twin, len(poly) >= 3)
            if len(poly) >= 3:
                vertices, faces = polygon_fan(poly, FLOOR_Z - 0.0005)
                twin.vertices = vertices.astype(np.float32)
                twin.faces = faces
        for twin, poly in (
            (self._region_edge.world, region),
            (self._region_edge.map, clip_polygon_to_box(region, centre, MAP_HALF_SIZE)),
        ):
            self._content(twin, len(poly) >= 3)
            if len(poly) >= 3:
                twin.points = loop_segments(poly, FLOOR_Z).astype(np.float32)
        optimum = pot.argmin(centre)
        has_levels = optimum.feasible and optimum.com_xy is not None
        self._content(self._levels.world, has_levels)
        self._content(self._levels.map, has_levels)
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
        self._levels.world.points = all_segs.astype(np.float32)
        self._levels.world.colors = all_colours
        self._content(self._levels.map, bool(inside.any()))
        if inside.any():
            self._levels.map.points = all_segs[inside].astype(np.float32)
            self._levels.map.colors = np.ascontiguousarray(all_colours[inside])

    def _rebuild_slice(self, stance: Stance, frame: Frame, moment: FloatArray) -> None:
        mesh = force_slice_mesh(stance.giwc, moment, frame.com, SLICE_CLIP)
        anchor = np.array([stance.centre[0], stance.centre[1], 0.0]) + SLICE_OFFSET
        scale = 1.0 / SLICE_NEWTONS_PER_METRE
        self._content(self._slice_mesh, mesh is not None)
        self._content(self._slice_edges, mesh is not None)
        if mesh is None:
            return
        vertices = anchor + np.asarray(mesh.vertices) * scale
        faces = np.asarray(mesh.faces, dtype=np.uint32)
        self._slice_mesh.vertices = vertices.astype(np.float32)
        self._slice_mesh.faces = faces
        self._slice_edges.points = mesh_feature_edges(vertices, faces).astype(
            np.float32
        )
        weight = stance.potential.mass * GRAVITY
        required = np.array([0.0, 0.0, weight]) - frame.w_int_at_origin[:3]
        self._slice_dot.position = _rounded(anchor + required * scale)
        axis = 300.0 * scale
        tips = anchor + axis * np.eye(3)
        self._slice_axes.points = np.stack(
            [np.repeat(anchor[None], 3, axis=0), tips], axis=1
        ).astype(np.float32)
        for label, tip in zip(self._slice_axis_labels, tips, strict=True):
            label.position = _rounded(tip + 0.01)
        self._slice_label.position = _rounded(
            anchor + np.array([0.0, 0.0, SLICE_CLIP * scale + 0.05])
        )


def _rounded(v: npt.ArrayLike, decimals: int = 3) -> FloatArray:
    """Positions rounded to 1 mm: viser does not resend equal values, so markers
    of a robot at rest cost nothing."""
    return np.round(np.asarray(v, dtype=float), decimals)


def _segments_or_empty(segments: FloatArray) -> FloatArray:
    return (segments if len(segments) else EMPTY_SEGMENTS).astype(np.float32)
