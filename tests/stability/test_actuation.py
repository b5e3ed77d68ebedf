"""Actuation wrench sets (eq. A1–A2) and the feasible region, against oracles:
a two-link arm by hand, brute-force LPs over the joint torques, the exact GIWC's
static region, and equilibrium LPs at sample CoM positions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.core.errors import ContactError
from server.polyhedra.linear_programs import solve_lp
from server.stability.actuation import (
    LimbActuation,
    actuation_rows_local,
    normal_force_cap,
)
from server.stability.balance_potential import BalancePotential
from server.stability.contact_model import Contact
from server.stability.equilibrium_lp import static_equilibrium_lp
from server.stability.feasible_region import com_feasible_region
from server.stability.giwc import compute_giwc
from server.stability.support_areas import static_com_polygon

G = 9.81


def planar_arm(q1: float, q2: float, l1: float, l2: float) -> tuple:
    """A two-link arm in the x–z plane, joints about −y at the origin and the
    elbow: (end-effector x, z), elbow (x, z), and the 6 × 2 Jacobian by hand."""
    elbow = np.array([l1 * math.cos(q1), l1 * math.sin(q1)])
    tip = elbow + l2 * np.array([math.cos(q1 + q2), math.sin(q1 + q2)])
    # rotation about −y: a positive q raises the arm in the x–z plane
    jac = np.zeros((6, 2))
    jac[0] = [-tip[1], -(tip[1] - elbow[1])]
    jac[2] = [tip[0], tip[0] - elbow[0]]
    jac[4] = [-1.0, -1.0]
    return tip, elbow, jac


def hand_contact(position: np.ndarray, rows: tuple | None, **kw) -> Contact:
    """A point contact whose normal (into the robot) is +z: a hand pushing down
    on a table takes an upward force."""
    return Contact(
        "hand",
        position,
        np.eye(3),
        friction=kw.get("friction", 0.5),
        min_normal_force=kw.get("min_normal_force", 0.0),
        actuation_rows=rows,
    )


def test_two_link_arm_by_hand() -> None:
    """The largest upward force at the hand of a two-link arm is the smallest
    joint's τ_max / lever arm (horizontal distance to the joint), with the
    gravity torques taken off: eq. (A1) and the LP over the contact's rows agree."""
    tip, elbow, jac = planar_arm(0.3, -0.9, 0.30, 0.25)
    gravity = np.array([4.0, 1.5])  # what the limb's weight takes [N·m]
    limit = np.array([30.0, 9.0])
    limb = LimbActuation(jac, gravity, limit)
    # τ = g − Jᵀ w for an upward force F at the tip, by hand
    f = 40.0
    levers = np.array([tip[0], tip[0] - elbow[0]])
    np.testing.assert_allclose(
        limb.torques([0, 0, f, 0, 0, 0]), gravity - f * levers, atol=1e-12
    )
    # largest F with |g − F lever| ≤ τ_max, joint by joint (levers > 0 here)
    assert np.all(levers > 0)
    by_hand = float(np.min((limit + gravity) / levers))
    rows = actuation_rows_local(limb, np.eye(3))
    contact = hand_contact(np.array([tip[0], 0.0, tip[1]]), rows)
    a, b = contact.hrep_local
    cost = np.zeros(6)
    cost[2] = -1.0
    res = solve_lp(
        cost,
        A_ub=a,
        b_ub=b,
        A_eq=np.eye(6)[[0, 1, 3, 4, 5]],
        b_eq=np.zeros(5),
        bounds=[(None, None)] * 6,
    )
    assert res.status == 0
    assert res.x[2] == pytest.approx(by_hand, rel=1e-7)
    # the ray cap (friction rays, μ = 0.5) is below the straight-up force
    cap = contact.effective_max_normal_force
    assert cap is not None and 0.0 < cap < by_hand


def random_limb(rng: np.random.Generator, n: int = 7) -> LimbActuation:
    jac = rng.normal(size=(6, n)) * np.array([0.4, 0.4, 0.4, 1, 1, 1])[:, None]
    return LimbActuation(
        jac, rng.normal(scale=2.0, size=n), rng.uniform(10.0, 40.0, size=n)
    )


def rotation_from(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("seed", range(6))
def test_support_matches_a_brute_force_lp_over_joint_torques(seed: int) -> None:
    """The actuation-aware set's vertices (cdd on its rows) have the support
    function of the LP whose variables are the wrench and the joint torques:
    max d·w s.t. τ = g − Jᵀ blockdiag(R, R) w, |τ| ≤ τ_max, w in eq. (6)."""
    rng = np.random.default_rng(seed)
    limb = random_limb(rng)
    rot = rotation_from(rng)
    sole = (0.1, 0.06) if seed % 2 else (0.0, 0.0)
    contact = Contact(
        "c",
        rng.normal(size=3),
        rot,
        half_extents=sole,
        friction=0.6,
        min_normal_force=5.0,
        actuation_rows=actuation_rows_local(limb, rot),
    )
    vrep = contact.generators_local
    assert len(vrep.rays) == 0 and len(vrep.lines) == 0  # rank 6: a polytope
    cone_a, cone_b = Contact(
        "c",
        contact.position,
        rot,
        half_extents=sole,
        friction=0.6,
        min_normal_force=5.0,
    ).hrep_local
    n = limb.num_joints
    rot6 = np.kron(np.eye(2), rot)
    jt = limb.jacobian.T @ rot6  # τ = g − jt w
    a_eq = np.hstack([jt, np.eye(n)])  # jt w + τ = g
    a_ub = np.hstack([cone_a, np.zeros((len(cone_b), n))])
    bounds = [(None, None)] * 6 + [(-t, t) for t in limb.effort_limit]
    for d in rng.normal(size=(12, 6)):
        res = solve_lp(
            -np.r_[d, np.zeros(n)],
            A_ub=a_ub,
            b_ub=cone_b,
            A_eq=a_eq,
            b_eq=limb.gravity_torque,
            bounds=bounds,
        )
        assert res.status == 0
        support = float((vrep.points @ d).max())
        assert support == pytest.approx(-res.fun, rel=1e-6, abs=1e-6)


def test_normal_force_cap_is_tight_and_inside() -> None:
    """Every cone ray scaled to the cap stays in the set; 1 % further one leaves."""
    rng = np.random.default_rng(7)
    limb = random_limb(rng)
    contact = hand_contact(
        np.zeros(3), actuation_rows_local(limb, np.eye(3)), min_normal_force=2.0
    )
    cap = contact.effective_max_normal_force
    assert cap is not None and cap > 2.0
    apex = np.array([0, 0, 2.0, 0, 0, 0])
    rays = contact.cone_rays_local
    inside = [contact.contains_local(apex + (cap - 2.0) * r, 1e-9) for r in rays]
    beyond = [contact.contains_local(apex + 1.01 * (cap - 2.0) * r) for r in rays]
    assert all(inside) and not all(beyond)


def test_a_limb_too_weak_for_its_minimum_force_is_refused() -> None:
    limb = LimbActuation(np.eye(6), np.zeros(6), np.full(6, 1.0))
    contact = hand_contact(
        np.zeros(3), actuation_rows_local(limb, np.eye(3)), min_normal_force=5.0
    )
    with pytest.raises(ContactError, match="cannot hold the minimum normal force"):
        _ = contact.effective_max_normal_force
    with pytest.raises(ContactError, match="effort_limit"):
        LimbActuation(np.eye(6), np.zeros(6), np.zeros(6))
    with pytest.raises(ContactError, match="shape"):
        LimbActuation(np.eye(6), np.zeros(5), np.ones(6))
    with pytest.raises(ContactError, match="actuation_rows"):
        hand_contact(np.zeros(3), (np.zeros((3, 5)), np.zeros(3)))
    a, b = actuation_rows_local(limb, np.eye(3))
    assert normal_force_cap((a[:0], b[:0]), np.eye(6)[[2]], 0.0) == math.inf


def feet(offset: float = 0.1) -> list[Contact]:
    """Two soles side by side, the left one 13 cm ahead (no symmetry in x)."""
    return [
        Contact(name, [x, y, 0.0], np.eye(3), (0.1, 0.06), 0.7, 20.0)
        for name, x, y in (("left", 0.05, offset), ("right", -0.08, -offset))
    ]


@pytest.mark.parametrize(
    "interaction", [np.zeros(6), np.array([30.0, -10.0, 0.0, 25.0, -40.0, 2.0])]
)
def test_region_without_actuation_is_the_exact_giwc_region(
    interaction: np.ndarray,
) -> None:
    """LP projection vs the static region of the exact GIWC (two feet)."""
    mass = 60.0
    region = com_feasible_region(feet(), mass, interaction, gravity=G)
    pot = BalancePotential(compute_giwc(feet(), method="exact"), mass, gravity=G)
    pot.update_interaction_wrench_at_origin(interaction)
    exact = static_com_polygon(pot)
    x, y = exact[:, 0], exact[:, 1]
    exact_area = 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))
    assert region.converged
    assert region.area == pytest.approx(exact_area, rel=0.01)
    # the same polygon, not a mirror image: each exact vertex is an LP vertex
    gaps = np.linalg.norm(exact[:, None, :] - region.polygon[None], axis=2)
    assert gaps.min(axis=1).max() < 2e-3


def test_feasible_region_agrees_with_equilibrium_lps() -> None:
    """With weak ankles (actuation rows), the region shrinks, and sample CoM
    positions are inside it iff the equilibrium LP (with the same rows) is
    feasible — except within the tolerance of its edges."""
    mass = 60.0
    rng = np.random.default_rng(3)
    weak = []
    for c in feet():
        # an ankle of two joints about x and y at 8 cm above the sole centre
        jac = np.zeros((6, 6))
        jac[:, :] = np.eye(6)
        jac[0, 4] = 0.08  # v_x = +h ω_y at the sole for a joint h above it
        jac[1, 3] = -0.08
        limb = LimbActuation(jac, np.zeros(6), np.array([400, 400, 900, 25, 25, 30.0]))
        weak.append(
            Contact(
                c.name,
                c.position,
                c.rotation,
                c.half_extents,
                c.friction,
                c.min_normal_force,
                actuation_rows=actuation_rows_local(limb, np.eye(3)),
            )
        )
    plain = com_feasible_region(feet(), mass, gravity=G)
    region = com_feasible_region(weak, mass, gravity=G)
    assert region.converged and 0.0 < region.area < 0.95 * plain.area
    ring = region.polygon
    edges = np.roll(ring, -1, axis=0) - ring
    normals = np.c_[edges[:, 1], -edges[:, 0]] / np.linalg.norm(edges, axis=1)[:, None]
    disagreements = 0
    for xy in rng.uniform(-0.3, 0.3, size=(60, 2)):
        depth = float(np.min(np.sum((ring - xy) * normals, axis=1)))
        if abs(depth) < 2e-3:
            continue  # within the tolerance of an edge
        lp = static_equilibrium_lp(weak, mass, [xy[0], xy[1], 0.8], gravity=G)
        disagreements += lp.feasible != (depth > 0)
    assert disagreements == 0


def test_fast_giwc_caps_a_hand_at_its_arm_and_stays_inside_the_exact_set() -> None:
    """The fast GIWC of two feet and a hand whose arm is weak: every face lies
    inside the exact GIWC (support functions of the exact summands, the hand's
    by cdd on its actuation-aware rows), and it is smaller than without the arm."""
    rng = np.random.default_rng(11)
    wall = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # n = −x
    limb = random_limb(rng)
    hand = Contact(
        "hand",
        [0.45, -0.2, 1.0],
        wall,
        friction=0.5,
        min_normal_force=2.0,
        actuation_rows=actuation_rows_local(limb, wall),
    )
    cap = hand.effective_max_normal_force
    assert cap is not None and 2.0 < cap < 1e3
    weak = compute_giwc([*feet(), hand], method="fast")
    assert weak.face_gap().min() >= -1e-6
    strong = compute_giwc(
        [
            *feet(),
            Contact(
                "hand",
                hand.position,
                wall,
                friction=0.5,
                min_normal_force=2.0,
                max_normal_force=10 * cap,
            ),
        ],
        method="fast",
    )
    # same normalization (same contact positions): the weak set is inside the
    # strong one, and smaller in some direction (the hand's extra load)
    dirs = rng.normal(size=(400, 6))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    h_weak = weak.generators().support(dirs)
    h_strong = strong.generators().support(dirs)
    finite = np.isfinite(h_strong)
    assert np.all(h_weak[finite] <= h_strong[finite] + 1e-6)
    assert (h_strong[finite] - h_weak[finite]).max() > 0.5 * cap
