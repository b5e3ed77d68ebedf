"""Contact model: validation, the 16-row closed form, generators, frame transforms.

Oracles: an independent cdd conversion of corner-pyramid generators built here, and a
brute-force LP over per-corner friction-pyramid forces (scipy linprog).
"""

from __future__ import annotations

import math

import cdd
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from server.contact_model import (
    Contact,
    move_moment_point,
    wrench_contact_to_world,
    wrench_of_force_at_point,
    wrench_world_to_contact,
)
from server.errors import ContactError

TOL = {
    # unit-normal rows of two exact conversions of the same cone: both are products of
    # a few float operations on O(1) numbers, agreement to ~1e-14 expected
    "row_match": 1e-9,
    # a generator lies on a face when its slack is below this (O(100 N) wrenches,
    # closed-form rows exact to round-off)
    "tight": 1e-9,
    # LP step length vs the H-rep's, relative: HiGHS run at 1e-10 feasibility
    "step_relative": 1e-7,
    # relative push in/out of a face or along a ray to the boundary: 100× the LP's
    # resolution, far below any physical scale
    "push": 1e-6,
    # transforms composed of a handful of products of O(1) numbers
    "transform": 1e-12,
}
LP_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
}


def rect_contact(**kw: object) -> Contact:
    args: dict[str, object] = {
        "name": "foot",
        "position": [0.1, -0.2, 0.05],
        "rotation": np.eye(3),
        "half_extents": (0.105, 0.065),
        "friction": 0.7,
        "min_normal_force": 50.0,
    }
    args.update(kw)
    return Contact(**args)  # type: ignore[arg-type]


# --- validation ---------------------------------------------------------------------

BAD = [
    ({"friction": 0.0}, "friction must be > 0"),
    ({"friction": -0.3}, "friction must be > 0"),
    ({"friction": math.nan}, "friction must be finite"),
    ({"friction": "high"}, "friction must be a number"),
    ({"half_extents": (-0.1, 0.05)}, "half_extents must be >= 0"),
    ({"half_extents": (0.1,)}, "half_extents must have shape (2,)"),
    ({"half_extents": (0.1, math.inf)}, "half_extents must be finite"),
    ({"position": [0.0, math.nan, 0.0]}, "position must be finite"),
    ({"position": [0.0, 0.0]}, "position must have shape (3,)"),
    ({"rotation": np.diag([1.0, 1.0, -1.0])}, "det = +1"),
    ({"rotation": 1.01 * np.eye(3)}, "orthonormal"),
    ({"rotation": np.eye(2)}, "rotation must have shape (3, 3)"),
    ({"rotation": np.full((3, 3), math.nan)}, "rotation must be finite"),
    ({"min_normal_force": -1.0}, "min_normal_force must be >= 0"),
    ({"min_normal_force": math.inf}, "min_normal_force must be finite"),
    ({"max_normal_force": 40.0}, "max_normal_force must be None or > min_normal_force"),
    ({"max_normal_force": math.nan}, "max_normal_force must be finite"),
    ({"torsion": "none"}, "torsion must be 'exact' or 'paper'"),
    ({"name": ""}, "name must be a non-empty string"),
]


@pytest.mark.parametrize(("kwargs", "message"), BAD)
def test_invalid_parameters_raise_contact_error_naming_field(
    kwargs: dict[str, object], message: str
) -> None:
    with pytest.raises(ContactError) as err:
        rect_contact(**kwargs)
    assert message in str(err.value)


def test_contact_is_frozen_and_arrays_read_only() -> None:
    c = rect_contact()
    with pytest.raises(AttributeError):
        c.friction = 0.5  # type: ignore[misc]
    with pytest.raises(ValueError):
        c.position[0] = 1.0
    a, b = c.hrep_local
    assert c.hrep_local[0] is a  # cached: no recomputation per controller tick
    with pytest.raises(ValueError):
        a[0, 0] = 1.0


# --- closed form vs an independent route --------------------------------------------


def corner_pyramid_rays(mu: float, x: float, y: float) -> np.ndarray:
    """(16, 6) corner × pyramid-edge wrenches, written out independently."""
    out = []
    for px, py in [(x, y), (-x, y), (-x, -y), (x, -y)]:
        for fx, fy in [(mu, mu), (-mu, mu), (-mu, -mu), (mu, -mu)]:
            # τ = p × f with p = (px, py, 0), f = (fx, fy, 1)
            out.append([fx, fy, 1.0, py, -px, px * fy - py * fx])
    return np.array(out)


def cdd_cone_rows(rays: np.ndarray) -> np.ndarray:
    mat = cdd.matrix_from_array(
        np.c_[np.zeros(len(rays)), rays], rep_type=cdd.RepType.GENERATOR
    )
    arr = np.array(cdd.copy_inequalities(cdd.polyhedron_from_matrix(mat)).array)
    rows = -arr[:, 1:]  # cdd: 0 ≤ b + A' x
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def same_row_sets(r1: np.ndarray, r2: np.ndarray, tol: float) -> bool:
    dist = np.abs(r1[:, None, :] - r2[None, :, :]).max(axis=2)
    return (
        len(r1) == len(r2)
        and bool(np.all(dist.min(axis=1) < tol))
        and bool(np.all(dist.min(axis=0) < tol))
    )


@settings(max_examples=25, deadline=None)
@given(
    mu=st.floats(0.1, 1.5),
    x=st.floats(0.01, 0.3),
    y=st.floats(0.01, 0.3),
)
def test_16_row_closed_form_equals_cdd_of_corner_pyramids(
    mu: float, x: float, y: float
) -> None:
    c = Contact("c", [0, 0, 0], np.eye(3), (x, y), mu)
    rows = np.asarray(c.cone_hrep_local)
    assert rows.shape == (16, 6)
    rows = rows / np.linalg.norm(rows, axis=1, keepdims=True)
    assert same_row_sets(rows, cdd_cone_rows(corner_pyramid_rays(mu, x, y)), 1e-9)


def test_paper_torsion_rows_leave_yaw_free() -> None:
    c = rect_contact(torsion="paper")
    a, b = c.hrep_local
    assert a.shape == (9, 6)
    assert np.all(a[:, 5] == 0.0)
    big_yaw = np.array([0.0, 0.0, 300.0, 0.0, 0.0, 1e4])
    assert c.contains_local(big_yaw)
    assert not rect_contact().contains_local(big_yaw)


@pytest.mark.parametrize(
    "contact",
    [
        rect_contact(),
        rect_contact(max_normal_force=400.0),
        rect_contact(min_normal_force=0.0, max_normal_force=100.0),
        rect_contact(torsion="paper"),
        rect_contact(half_extents=(0.0, 0.0), min_normal_force=10.0),
    ],
    ids=["lower", "bounded", "zero-min", "paper", "point"],
)
def test_generators_lie_in_set_and_every_row_is_tight_on_a_facet(
    contact: Contact,
) -> None:
    a, b = contact.hrep_local
    gens = contact.generators_local
    assert np.all(gens.points @ a.T <= b + TOL["tight"])
    assert np.all(gens.rays @ a.T <= TOL["tight"])
    assert np.all(np.abs(gens.lines @ a.T) <= TOL["tight"])
    if contact.is_point:
        return  # a 3-D set: its τ rows are implicit equalities, not facets
    for i in range(len(b)):
        tight_pts = gens.points[np.abs(gens.points @ a[i] - b[i]) < TOL["tight"]]
        tight_rays = gens.rays[np.abs(gens.rays @ a[i]) < TOL["tight"]]
        directions = np.vstack([tight_pts[1:] - tight_pts[:1], tight_rays, gens.lines])
        assert len(tight_pts) >= 1
        assert np.linalg.matrix_rank(directions, tol=1e-9) == 5, f"row {i}"


# --- membership vs a brute-force LP over corner forces ------------------------------


def corner_lp(contact: Contact, centre: np.ndarray, direction: np.ndarray) -> float:
    """max t ≥ 0 with ``centre + t·direction`` a sum of corner forces (local wrench).

    Variables: one force per corner in its friction pyramid (plus a free yaw torque
    in "paper" mode), total normal force within the bounds, and t. +inf if
    unbounded, −1 if even the centre is infeasible.
    """
    corners = [np.zeros(3)] if contact.is_point else list(contact.corners_local)
    mu = contact.friction
    nf = 3 * len(corners)
    extra = 1 if contact.torsion == "paper" else 0
    nv = nf + extra + 1
    w = np.zeros((6, nv))
    ub_rows, ub_rhs = [], []
    for j, p in enumerate(corners):
        cols = slice(3 * j, 3 * j + 3)
        w[:3, cols] = np.eye(3)
        w[3:, cols] = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                row = np.zeros(nv)
                row[3 * j + axis] = sign
                row[3 * j + 2] = -mu
                ub_rows.append(row)
                ub_rhs.append(0.0)
    if extra:
        w[5, nf] = 1.0
    total_fz = np.zeros(nv)
    total_fz[2:nf:3] = 1.0
    ub_rows.append(-total_fz)
    ub_rhs.append(-contact.min_normal_force)
    if contact.max_normal_force is not None:
        ub_rows.append(total_fz)
        ub_rhs.append(contact.max_normal_force)
    w[:, -1] = -direction
    cost = np.zeros(nv)
    cost[-1] = -1.0
    res = linprog(
        cost,
        A_ub=np.array(ub_rows),
        b_ub=np.array(ub_rhs),
        A_eq=w,
        b_eq=centre,
        bounds=[(None, None)] * (nv - 1) + [(0.0, None)],
        method="highs",
        options=LP_OPTIONS,
    )
    if res.status == 3:
        return math.inf
    if res.status == 2:
        return -1.0
    assert res.status == 0, res.message
    return float(res.x[-1])


def hrep_step(contact: Contact, centre: np.ndarray, direction: np.ndarray) -> float:
    a, b = contact.hrep_local
    rate = a @ direction
    slack = b - a @ centre
    moving = rate > 1e-12
    return float(np.min(slack[moving] / rate[moving])) if np.any(moving) else math.inf


@pytest.mark.parametrize(
    "contact",
    [
        rect_contact(),
        rect_contact(max_normal_force=300.0, friction=0.4),
        rect_contact(torsion="paper", half_extents=(0.2, 0.03)),
        rect_contact(half_extents=(0.0, 0.0), min_normal_force=5.0),
    ],
    ids=["exact", "bounded", "paper", "point"],
)
def test_membership_matches_corner_force_lp(contact: Contact) -> None:
    rng = np.random.default_rng(7)
    f_mid = contact.min_normal_force + 60.0
    centre = np.array([0.0, 0.0, f_mid, 0.0, 0.0, 0.0])
    checked = 0
    for _ in range(100):
        u = rng.normal(size=6)
        if contact.is_point:
            u[3:] = 0.0  # the set is 3-D: stay in its affine hull
        u *= f_mid / np.linalg.norm(u)
        t_lp = corner_lp(contact, centre, u)
        t_h = hrep_step(contact, centre, u)
        assert t_lp > 0.0
        if math.isinf(t_lp):
            assert math.isinf(t_h)
            ts = rng.uniform(0.0, 10.0, size=10)
        else:
            assert abs(t_h - t_lp) <= TOL["step_relative"] * max(1.0, t_lp)
            ts = np.r_[
                rng.uniform(0.0, 2.0 * t_lp, size=8),
                t_lp * (1 - TOL["push"]),
                t_lp * (1 + TOL["push"]),
            ]
        for t in ts:
            inside_lp = t <= t_lp
            assert contact.contains_local(centre + t * u) == inside_lp
            checked += 1
    assert checked >= 1000


def test_points_pushed_off_faces_match_lp() -> None:
    contact = rect_contact(max_normal_force=500.0)
    a, b = contact.hrep_local
    gens = contact.generators_local
    for i in range(len(b)):
        tight = gens.points[np.abs(gens.points @ a[i] - b[i]) < TOL["tight"]]
        on_face = tight.mean(axis=0)
        normal = a[i] / np.linalg.norm(a[i])
        push = TOL["push"] * np.linalg.norm(on_face)
        for sign, expected in ((-1.0, True), (1.0, False)):
            w = on_face + sign * push * normal
            assert contact.contains_local(w) == expected
            lp = corner_lp(contact, w, np.zeros(6))
            assert (lp >= 0.0) == expected, f"face {i}, sign {sign}"


# --- frames -------------------------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: np.linalg.norm(q) > 0.1
    ),
    p=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    o=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
    w=st.lists(st.floats(-100, 100), min_size=6, max_size=6),
)
def test_wrench_transforms_match_cross_products(
    quat: list[float], p: list[float], o: list[float], w: list[float]
) -> None:
    rot = Rotation.from_quat(quat).as_matrix()
    p_, o_, w_ = np.array(p), np.array(o), np.array(w)
    f_w = rot @ w_[:3]
    expected = np.r_[f_w, rot @ w_[3:] + np.cross(p_ - o_, f_w)]
    got = wrench_contact_to_world(rot, p_, o_) @ w_
    assert np.allclose(got, expected, atol=TOL["transform"] * 1e3)
    back = wrench_world_to_contact(rot, p_, o_) @ got
    assert np.allclose(back, w_, atol=TOL["transform"] * 1e3)
    # the same wrench at the origin, then moved to o
    at_origin = wrench_contact_to_world(rot, p_) @ w_
    assert np.allclose(
        move_moment_point(at_origin, np.zeros(3), o_), got, atol=TOL["transform"] * 1e3
    )
    force_only = wrench_of_force_at_point(p_, f_w, reference_point=o_)
    assert np.allclose(force_only[3:], np.cross(p_ - o_, f_w), atol=1e-9)


def test_world_hreps_agree_with_local_membership() -> None:
    rot = Rotation.from_euler("xyz", [0.3, -0.2, 1.0]).as_matrix()
    c = rect_contact(rotation=rot, position=[0.4, 0.1, 0.8], max_normal_force=400.0)
    rng = np.random.default_rng(3)
    ref = np.array([0.1, 0.2, -0.3])
    a_ref, b_ref = c.hrep_world(ref)
    a_ax, b_ax = c.hrep_world_axes
    to_ref = c.wrench_to_world(ref)
    to_axes = wrench_contact_to_world(c.rotation, np.zeros(3))
    for _ in range(300):
        w = np.r_[rng.normal(0, 40, 2), rng.uniform(0, 450), rng.normal(0, 8, 3)]
        inside = c.contains_local(w)
        assert np.all(a_ref @ (to_ref @ w) <= b_ref + 1e-9) == inside
        assert np.all(a_ax @ (to_axes @ w) <= b_ax + 1e-9) == inside
    gens_world = c.generators_world(ref)
    assert np.all(gens_world.points @ a_ref.T <= b_ref + 1e-7)
