"""Support areas and GIWC slices against LP oracles over per-corner forces and
classical facts (flat ground, f_min = 0: static CoM region = support polygon)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from server.core.constants import STANDARD_GRAVITY
from server.stability.balance_potential import BalancePotential, InteractionWrench
from server.stability.contact_model import Contact
from server.stability.giwc import compute_giwc
from server.stability.support_areas import (
    force_slice_mesh,
    moment_slice_mesh,
    potential_grid,
    static_com_polygon,
    support_polygon,
    zmp_of_wrench,
    zmp_support_area,
)
from tests.stability.lp_oracle import LP_OPTIONS

TOL = {
    # polygon support values vs LP optimum [m]: vertices from qhull halfspace
    # intersection and HiGHS optima, both ~1e-12 on 0.1 m scales
    "support_m": 1e-7,
    # relative pull toward the inside / push outside of a polygon vertex or face:
    # well above both LPs' resolution (1e-10)
    "push": 1e-5,
    # slice mesh vertices lie on the GIWC boundary: slack in normalized units [N]
    "slice_slack": 1e-6,
}
MASS = 90.0
WEIGHT = MASS * STANDARD_GRAVITY


def feet(f_min: float = 50.0, yaw: float = 0.0) -> list[Contact]:
    rz = Rotation.from_euler("z", yaw).as_matrix()
    return [
        Contact("lf", [0.02, 0.1, 0], rz, (0.105, 0.065), 0.7, f_min),
        Contact("rf", [0, -0.1, 0], rz.T, (0.105, 0.065), 0.7, f_min),
    ]


def feet_and_hand() -> list[Contact]:
    wall = Rotation.from_euler("y", -math.pi / 2).as_matrix()
    hand = Contact("rh", [0.5, -0.3, 1.0], wall, (0.04, 0.04), 0.7, 10.0, 100.0)
    return [*feet(yaw=0.15), hand]


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def corner_force_model(
    contacts: list[Contact],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """W (6, n): corner forces → total wrench at the origin; A_ub f ≤ b_ub: pyramids
    and normal-force bounds."""
    cols, rows, rhs = [], [], []
    n = 12 * len(contacts)
    for i, c in enumerate(contacts):
        for j, q in enumerate(c.corners_local):
            p = c.position + c.rotation @ q
            cols.append(np.vstack([c.rotation, _skew(p) @ c.rotation]))
            k = 12 * i + 3 * j
            for axis in (0, 1):
                for sign in (1.0, -1.0):
                    row = np.zeros(n)
                    row[k + axis], row[k + 2] = sign, -c.friction
                    rows.append(row)
                    rhs.append(0.0)
        total = np.zeros(n)
        total[12 * i + 2 : 12 * i + 12 : 3] = 1.0
        rows.append(-total)
        rhs.append(-c.min_normal_force)
        if c.max_normal_force is not None:
            rows.append(total)
            rhs.append(c.max_normal_force)
    return np.hstack(cols), np.array(rows), np.array(rhs)


def com_support_lp(contacts: list[Contact], w_int: np.ndarray, u: np.ndarray) -> float:
    """max u·c over static-equilibrium CoM positions (LP over corner forces and c)."""
    w, a_ub, b_ub = corner_force_model(contacts)
    n = w.shape[1]
    # Σ W f = w_bal(c) = −w_int + (0, 0, mg, mg c_y, −mg c_x, 0)
    grav = np.zeros((6, 2))
    grav[3, 1], grav[4, 0] = WEIGHT, -WEIGHT
    res = linprog(
        np.r_[np.zeros(n), -u],
        A_ub=np.c_[a_ub, np.zeros((len(a_ub), 2))],
        b_ub=b_ub,
        A_eq=np.c_[w, -grav],
        b_eq=np.array([0, 0, WEIGHT, 0, 0, 0]) - w_int,
        bounds=(None, None),
        method="highs",
        options=LP_OPTIONS,
    )
    assert res.status == 0, res.message
    return float(-res.fun)


def zmp_feasible_lp(
    contacts: list[Contact],
    w_int: np.ndarray,
    com: np.ndarray,
    zmp: np.ndarray,
    h: float,
) -> bool:
    """∃ CoM acceleration and corner forces with the contact wrench's ZMP at ``zmp``?"""
    w, a_ub, b_ub = corner_force_model(contacts)
    n = w.shape[1]
    k_map = MASS * np.vstack([np.eye(3), _skew(com)])
    # Σ W f − K a = −w_int ; ZMP rows on the wrench W f: h f_x − τ_y − p_x f_z = 0 ...
    zmp_rows = np.array(
        [[h, 0, -zmp[0], 0, -1, 0], [0, h, -zmp[1], 1, 0, 0]], dtype=float
    )
    a_eq = np.vstack([np.c_[w, -k_map], np.c_[zmp_rows @ w, np.zeros((2, 3))]])
    b_eq = np.r_[-w_int, 0.0, 0.0]
    fz_row = np.r_[-w[2], np.zeros(3)]  # f_z ≥ 1e-3 m g (ZMP defined)
    res = linprog(
        np.zeros(n + 3),
        A_ub=np.vstack([np.c_[a_ub, np.zeros((len(a_ub), 3))], fz_row]),
        b_ub=np.r_[b_ub, -1e-3 * WEIGHT],
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=(None, None),
        method="highs",
        options=LP_OPTIONS,
    )
    assert res.status in (0, 2), res.message
    return res.status == 0


def signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_support(poly: np.ndarray, u: np.ndarray) -> float:
    return float((poly @ u).max())


DIRECTIONS = np.array(
    [
        [math.cos(a), math.sin(a)]
        for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)
    ]
)


def test_support_polygon_is_ccw_hull_of_ground_corners() -> None:
    cs = feet(yaw=0.2)
    poly = support_polygon(cs)
    assert signed_area(poly) > 0
    corners = np.vstack([c.corners_world[:, :2] for c in cs])
    hull = ConvexHull(corners)
    assert math.isclose(signed_area(poly), hull.volume, rel_tol=1e-12)
    # a wall contact is not on the ground; a contact tilted past max_tilt neither
    assert np.allclose(
        support_polygon(feet_and_hand()), support_polygon(feet(yaw=0.15))
    )
    tilted = Contact(
        "t", [1, 0, 0], Rotation.from_euler("x", 0.5).as_matrix(), (0.1, 0.05), 0.7
    )
    assert np.allclose(support_polygon([*cs, tilted]), poly)
    assert support_polygon([]).shape == (0, 2)


def test_static_com_polygon_equals_support_polygon_on_flat_ground_without_fmin() -> (
    None
):
    cs = feet(f_min=0.0, yaw=0.2)
    pot = BalancePotential(compute_giwc(cs, "exact"), MASS)
    com_poly = static_com_polygon(pot)
    ground = support_polygon(cs)
    for u in DIRECTIONS:
        assert (
            abs(polygon_support(com_poly, u) - polygon_support(ground, u))
            < TOL["support_m"]
        )


@pytest.mark.parametrize("method", ["exact", "fast"])
def test_static_com_polygon_support_matches_lp(method: str) -> None:
    cs = feet_and_hand()
    inter = [InteractionWrench((0.3, 0.0, 1.1), (-60.0, 20.0, -40.0), (0.0, 0.0, 3.0))]
    if method == "exact":
        cs = cs[:2]  # the exact 3-contact GIWC takes ~1 s: two feet suffice here
    pot = BalancePotential(compute_giwc(cs, method), MASS, inter)
    poly = static_com_polygon(pot)
    assert len(poly) >= 3 and signed_area(poly) > 0
    w_int = pot.interaction_wrench_at_origin
    for u in DIRECTIONS:
        lp = com_support_lp(cs, w_int, u)
        ours = polygon_support(poly, u)
        if method == "exact":
            assert abs(ours - lp) < TOL["support_m"]
        else:
            assert ours <= lp + TOL["support_m"]  # conservative


def test_static_com_polygon_is_empty_when_nothing_balances() -> None:
    slide = [InteractionWrench((0, 0, 1.0), (0.9 * WEIGHT, 0.0, 0.0))]
    pot = BalancePotential(compute_giwc(feet()), MASS, slide)
    assert static_com_polygon(pot).shape == (0, 2)


def test_zmp_area_on_flat_ground_is_the_support_polygon() -> None:
    cs = feet(yaw=0.2)
    pot = BalancePotential(compute_giwc(cs, "exact"), MASS)
    area = zmp_support_area(pot, [0.0, 0.0, 0.9])
    ground = support_polygon(cs)
    for u in DIRECTIONS:
        assert (
            abs(polygon_support(area, u) - polygon_support(ground, u))
            < TOL["support_m"]
        )


def test_zmp_area_vertices_are_achievable_and_static_zmp_inside() -> None:
    cs = feet(yaw=0.1)
    inter = [InteractionWrench((0.35, 0.05, 1.0), (-50.0, 10.0, -30.0))]
    pot = BalancePotential(compute_giwc(cs, "exact"), MASS, inter)
    com = np.array([0.03, 0.01, 0.9])
    h = 0.0
    area = zmp_support_area(pot, com, plane_height=h)
    assert len(area) >= 3 and signed_area(area) > 0
    w_int = pot.interaction_wrench_at_origin
    centroid = area.mean(axis=0)
    for v in area:
        inner = v + TOL["push"] * (centroid - v)
        outer = v - TOL["push"] * (centroid - v) * 10
        assert zmp_feasible_lp(cs, w_int, com, inner, h)
        assert not zmp_feasible_lp(cs, w_int, com, outer, h)
    static = zmp_of_wrench(pot.balancing_wrench(com[:2]), h)
    hull = ConvexHull(area)
    assert np.all(hull.equations[:, :2] @ static + hull.equations[:, 2] <= 1e-12)


def _slack_in_slice(giwc, wrench_at_ref_normalized: np.ndarray) -> np.ndarray:
    return giwc.b - wrench_at_ref_normalized @ giwc.A.T


def test_force_slice_mesh_is_the_giwc_slice() -> None:
    giwc = compute_giwc(feet_and_hand())
    tau = np.array([10.0, -20.0, 5.0])  # at the reference point
    box = 2000.0
    mesh = force_slice_mesh(giwc, tau, box_half_size=box)
    assert mesh is not None and mesh.is_watertight and mesh.volume > 0
    length = giwc.characteristic_length
    slack = _slack_in_slice(
        giwc, np.c_[mesh.vertices, np.tile(tau / length, (len(mesh.vertices), 1))]
    )
    assert slack.min() > -TOL["slice_slack"]
    hull = ConvexHull(mesh.vertices)
    rng = np.random.default_rng(4)
    for f in rng.uniform(-box, box, size=(500, 3)):
        in_mesh = np.all(hull.equations[:, :3] @ f + hull.equations[:, 3] <= 1e-9)
        in_giwc = bool(_slack_in_slice(giwc, np.r_[f, tau / length]).min() >= 0)
        assert in_mesh == in_giwc
    # the moment about another point: same set as the moment shifted to r
    point = np.array([0.3, -0.1, 0.5])
    mesh_p = force_slice_mesh(giwc, tau, moment_point=point, box_half_size=box)
    assert mesh_p is not None
    for f in mesh_p.vertices:
        tau_r = tau + np.cross(point - giwc.reference_point, f)
        assert (
            _slack_in_slice(giwc, np.r_[f, tau_r / length]).min() > -TOL["slice_slack"]
        )


def test_moment_slice_mesh_is_the_giwc_slice() -> None:
    giwc = compute_giwc(feet_and_hand())
    force = np.array([20.0, -10.0, 0.9 * WEIGHT])
    mesh = moment_slice_mesh(giwc, force)
    assert mesh is not None and mesh.is_watertight and mesh.volume > 0
    length = giwc.characteristic_length
    slack = _slack_in_slice(
        giwc, np.c_[np.tile(force, (len(mesh.vertices), 1)), mesh.vertices / length]
    )
    assert slack.min() > -TOL["slice_slack"]
    lo, hi = mesh.bounds
    hull = ConvexHull(mesh.vertices)
    rng = np.random.default_rng(6)
    for tau in rng.uniform(lo - 20, hi + 20, size=(500, 3)):
        in_mesh = np.all(hull.equations[:, :3] @ tau + hull.equations[:, 3] <= 1e-9)
        in_giwc = bool(_slack_in_slice(giwc, np.r_[force, tau / length]).min() >= 0)
        assert in_mesh == in_giwc
    assert moment_slice_mesh(giwc, np.array([0.0, 0.0, -100.0])) is None  # pulling


def test_potential_grid_matches_evaluate() -> None:
    pot = BalancePotential(
        compute_giwc(feet()), MASS, [InteractionWrench((0.3, 0, 1), (30.0, 0, 0))]
    )
    xs, ys = np.linspace(-0.3, 0.3, 13), np.linspace(-0.25, 0.25, 11)
    gx, gy, values = potential_grid(pot, xs, ys)
    assert values.shape == (11, 13)
    assert np.all(np.isinf(values) | (values > 0)) and not np.any(np.isnan(values))
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            expected = pot.evaluate([x, y]).value
            assert values[j, i] == expected or math.isclose(
                values[j, i], expected, rel_tol=1e-12
            )
    assert np.isinf(values).any() and np.isfinite(values).any()
