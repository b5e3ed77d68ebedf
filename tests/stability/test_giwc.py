"""GIWC and balance potential: oracles are a brute-force LP over per-contact corner
forces, an independent qhull hull of the naive Minkowski sum, finite differences,
symmetry and the lever-arm rule F·h/(m g), and invariance properties.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from server.core.constants import STANDARD_GRAVITY
from server.core.errors import ContactError, GeometryError
from server.polyhedra.hrep_conversion import hrep_from_vrep
from server.polyhedra.wrench_polyhedra import VRep
from server.stability.balance_potential import BalancePotential, InteractionWrench
from server.stability.contact_model import Contact
from server.stability.equilibrium_lp import static_equilibrium_lp
from server.stability.giwc import FAST_MARGIN, Giwc, compute_giwc
from tests.stability.lp_oracle import LP_OPTIONS, ray_length

TOL = {
    # LP boundary step vs the H-rep's, relative: HiGHS at 1e-10 feasibility on
    # O(1000 N) wrenches resolves ~1e-9; facet offsets are exact to ~1e-12
    "step_relative": 1e-7,
    # relative push in/out of a face or along a ray: 100× the LP's resolution
    "push": 1e-6,
    # unit normals of the same facet from two conversions (library vs test's qhull)
    "normal": 1e-6,
    # facet offsets from two conversions, relative to the largest offset
    "offset_relative": 1e-6,
    # central finite differences of H (smooth, step 1e-5 m): truncation ~1e-10 rel.
    "fd_relative": 1e-5,
    # argmin position: Newton converges to ~1e-12 m; symmetry and the lever-arm rule
    # are exact, the issue allows 1 mm
    "argmin_m": 1e-3,
    # invariance under translation / unit change / yaw, relative to L: the same
    # computation in moved coordinates. H agrees to ~1e-9 even on near-degenerate
    # stances (sliver faces decided by round-off), and a flat optimum moves by
    # ~sqrt(1e-9)·L ≈ 3e-5 L; 1e-4 L is 17 µm for TALOS, far below the 1 mm rule
    "invariance_relative": 1e-4,
    # H itself under the same moves: sliver faces of near-degenerate stances come
    # and go with round-off and shift H by up to ~1e-4 relative (weights absorb the
    # rest); generic stances agree to ~1e-12
    "potential_relative": 1e-3,
}
MASS = 90.0
FOOT = (0.105, 0.065)


def rot_z(a: float) -> np.ndarray:
    return Rotation.from_euler("z", a).as_matrix()


def wall_rotation() -> np.ndarray:
    """Contact frame on a wall at +x facing the robot: normal (z) = −x_world."""
    return Rotation.from_euler("y", -math.pi / 2).as_matrix()


def foot(name: str, pos: list[float], rot: np.ndarray | None = None, **kw) -> Contact:
    args = {"half_extents": FOOT, "friction": 0.7, "min_normal_force": 50.0}
    args.update(kw)
    return Contact(name, pos, np.eye(3) if rot is None else rot, **args)


def two_feet_aligned() -> list[Contact]:
    return [foot("lf", [0, 0.1, 0]), foot("rf", [0, -0.1, 0])]


def two_feet_rotated() -> list[Contact]:
    return [
        foot("lf", [0.03, 0.11, 0], rot_z(0.2)),
        foot("rf", [0, -0.1, 0], rot_z(-0.25)),
    ]


def wall_hand(y: float = -0.3) -> Contact:
    return Contact(
        "rh",
        [0.5, y, 1.0],
        wall_rotation(),
        (0.04, 0.04),
        0.7,
        min_normal_force=10.0,
        max_normal_force=100.0,
    )


def feet_and_wall_hand() -> list[Contact]:
    return [*two_feet_rotated(), wall_hand()]


def four_contacts() -> list[Contact]:
    table = Contact("lh", [0.4, 0.35, 0.8], np.eye(3), (0.05, 0.04), 0.6, 10.0, 150.0)
    return [*two_feet_rotated(), wall_hand(), table]


def tilted_feet() -> list[Contact]:
    slope = Rotation.from_euler("xz", [0.2, 0.1]).as_matrix()
    return [foot("lf", [0.0, 0.12, 0.05], slope), foot("rf", [0.05, -0.1, 0])]


CONFIGS: dict[str, Callable[[], list[Contact]]] = {
    "two_feet_aligned": two_feet_aligned,
    "two_feet_rotated": two_feet_rotated,
    "feet_and_wall_hand": feet_and_wall_hand,
    "four_contacts": four_contacts,
    "tilted_feet": tilted_feet,
}

_cache: dict[tuple[str, str], Giwc] = {}


def giwc_of(name: str, method: str) -> Giwc:
    if (name, method) not in _cache:
        _cache[(name, method)] = compute_giwc(CONFIGS[name](), method)  # type: ignore[arg-type]
    return _cache[(name, method)]


# --- the LP oracle ------------------------------------------------------------------


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def corner_force_lp(
    contacts: list[Contact], centre: np.ndarray, direction: np.ndarray
) -> float:
    """max t ≥ 0 s.t. ``centre + t·direction`` (wrenches at the world origin) is the
    total wrench of per-corner friction-pyramid forces within the normal-force bounds.

    +inf if unbounded, −1 if the centre itself is infeasible.
    """
    ub_rows, ub_rhs = [], []
    nvars = sum(3 * (1 if c.is_point else 4) + (c.torsion == "paper") for c in contacts)
    col = 0
    w = np.zeros((6, nvars + 1))
    for c in contacts:
        corners = [np.zeros(3)] if c.is_point else list(c.corners_local)
        first = col
        for q in corners:
            world_point = c.position + c.rotation @ q
            w[:3, col : col + 3] = c.rotation
            w[3:, col : col + 3] = _skew(world_point) @ c.rotation
            for axis in (0, 1):
                for sign in (1.0, -1.0):
                    row = np.zeros(nvars + 1)
                    row[col + axis] = sign
                    row[col + 2] = -c.friction
                    ub_rows.append(row)
                    ub_rhs.append(0.0)
            col += 3
        total = np.zeros(nvars + 1)
        total[first + 2 : col : 3] = 1.0
        ub_rows.append(-total)
        ub_rhs.append(-c.min_normal_force)
        if c.max_normal_force is not None:
            ub_rows.append(total)
            ub_rhs.append(c.max_normal_force)
        if c.torsion == "paper":
            w[3:, col] = c.rotation[:, 2]  # free yaw torque about the normal
            col += 1
    return ray_length(w, ub_rows, ub_rhs, centre, direction)


def hrep_step(giwc: Giwc, centre: np.ndarray, direction: np.ndarray) -> float:
    h = giwc.hrep_at_origin()
    rate = h.A @ direction
    slack = h.b - h.A @ centre
    moving = rate > 1e-12 * np.linalg.norm(h.A, axis=1) * np.linalg.norm(direction)
    return float(np.min(slack[moving] / rate[moving])) if np.any(moving) else math.inf


def interior_wrench(contacts: list[Contact]) -> np.ndarray:
    """A wrench strictly inside every contact's set, summed at the world origin."""
    total = np.zeros(6)
    for c in contacts:
        f = c.min_normal_force + (
            50.0
            if c.max_normal_force is None
            else 0.5 * (c.max_normal_force - c.min_normal_force)
        )
        total += c.wrench_to_world() @ np.array([0, 0, f, 0, 0, 0])
    return total


# --- H-representation: two routes, irredundancy -------------------------------------


def naive_sum_generators(
    giwc: Giwc, contacts: list[Contact]
) -> tuple[np.ndarray, np.ndarray]:
    """All sums of per-contact vertices and the union of rays, in normalized space,
    built from the contact attributes alone (corners × pyramid edges)."""
    n_mat = giwc.normalization
    pts, rays = np.zeros((1, 6)), []
    for c in contacts:
        local = []
        for q in c.corners_local:
            for ex, ey in [(1, 1), (-1, 1), (-1, -1), (1, -1)]:
                f = np.array([ex * c.friction, ey * c.friction, 1.0])
                local.append(np.r_[f, np.cross(q, f)])
        ad = np.zeros((6, 6))
        ad[:3, :3] = c.rotation
        ad[3:, 3:] = c.rotation
        ad[3:, :3] = _skew(c.position) @ c.rotation
        g = np.array(local) @ (n_mat @ ad).T
        if c.max_normal_force is None:
            verts = c.min_normal_force * g
            rays.append(g / np.linalg.norm(g, axis=1, keepdims=True))
        else:
            verts = np.vstack([c.min_normal_force * g, c.max_normal_force * g])
        pts = (pts[:, None, :] + verts[None, :, :]).reshape(-1, 6)
    return pts, np.vstack(rays) if rays else np.zeros((0, 6))


def qhull_hrep(points: np.ndarray, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Facets of conv(points) + cone(rays) by qhull, coplanar simplices merged.

    Homogenize, cut the cone with a hyperplane c·g = 1 (c from an LP), hull the cut.
    """
    scale = np.abs(points).max()
    gens = np.vstack(
        [np.c_[np.ones(len(points)), points / scale], np.c_[np.zeros(len(rays)), rays]]
    )
    gens /= np.linalg.norm(gens, axis=1, keepdims=True)
    d = gens.shape[1]
    res = linprog(
        np.r_[np.zeros(d), -1.0],
        A_ub=np.c_[-gens, np.ones(len(gens))],
        b_ub=np.zeros(len(gens)),
        bounds=[(-1, 1)] * d + [(None, 1)],
        method="highs",
    )
    c = res.x[:d] / np.linalg.norm(res.x[:d])
    cut = gens / (gens @ c)[:, None]
    basis = np.linalg.svd(np.eye(d) - np.outer(c, c))[0][:, : d - 1]
    hull = ConvexHull(cut @ basis)
    hom = hull.equations[:, :-1] @ basis.T + hull.equations[:, -1:] * c[None, :]
    a, b = hom[:, 1:], -hom[:, 0] * scale
    norms = np.linalg.norm(a, axis=1)
    keep = norms > 1e-9
    a, b = a[keep] / norms[keep, None], b[keep] / norms[keep]
    # merge the coplanar simplices qhull triangulated
    key = np.round(np.c_[a, b / scale] * 1e6).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return a[first], b[first]


def assert_same_facets(a1, b1, a2, b2) -> None:
    scale = max(np.abs(b1).max(), 1.0)
    assert len(a1) == len(a2), (len(a1), len(a2))
    dist = np.linalg.norm(a1[:, None, :] - a2[None, :, :], axis=2)
    match = dist.argmin(axis=1)
    assert np.all(dist.min(axis=1) < TOL["normal"])
    assert len(set(match.tolist())) == len(a1)
    assert np.all(np.abs(b1 - b2[match]) < TOL["offset_relative"] * scale)


@pytest.mark.parametrize("name", ["two_feet_aligned", "two_feet_rotated"])
def test_exact_giwc_equals_qhull_hull_of_naive_minkowski_sum(name: str) -> None:
    giwc = giwc_of(name, "exact")
    pts, rays = naive_sum_generators(giwc, CONFIGS[name]())
    a_q, b_q = qhull_hrep(pts, rays)
    assert_same_facets(giwc.A, giwc.b, a_q, b_q)


@pytest.mark.parametrize(
    "name", ["two_feet_rotated", "feet_and_wall_hand", "four_contacts"]
)
def test_fast_giwc_equals_independent_qhull_and_cdd_routes(name: str) -> None:
    giwc = giwc_of(name, "fast")
    gens = giwc.vrep
    assert gens is not None
    a_q, b_q = qhull_hrep(
        gens.points, gens.rays / np.linalg.norm(gens.rays, axis=1, keepdims=True)
    )
    offsets = giwc.b + FAST_MARGIN  # the fast GIWC keeps a round-off margin inside
    assert_same_facets(giwc.A, offsets, a_q, b_q)
    # cdd agrees on these well-conditioned stances (not on near-degenerate ones,
    # see test_near_degenerate_stances_convert_exactly)
    dd = hrep_from_vrep(gens, method="cdd")
    assert_same_facets(giwc.A, offsets, dd.A, dd.b)


def vrep_lp_step(v: VRep, centre: np.ndarray, direction: np.ndarray) -> float:
    """max t with centre + t·direction in conv(points) + cone(rays) (LP on weights)."""
    n_p, n_r = len(v.points), len(v.rays)
    a_eq = np.vstack(
        [
            np.c_[v.points.T, v.rays.T, -direction[:, None]],
            np.r_[np.ones(n_p), np.zeros(n_r), 0.0],
        ]
    )
    res = linprog(
        np.r_[np.zeros(n_p + n_r), -1.0],
        A_eq=a_eq,
        b_eq=np.r_[centre, 1.0],
        bounds=(0.0, None),
        method="highs",
        options=LP_OPTIONS,
    )
    return math.inf if res.status == 3 else float(res.x[-1])


@pytest.mark.parametrize(
    ("yaw", "relative"), [(0.3, 1e-4), (-0.2, 1e-6), (0.1, 0.0078), (0.0, 1e-8)]
)
def test_near_degenerate_stances_convert_exactly(yaw: float, relative: float) -> None:
    """Feet yawed by ``relative`` to each other: cdd alone lost facets on such
    stances (unbounded H-reps); the fast GIWC must match its generators up to its
    safety margin, from inside."""
    cs = [
        foot("lf", [0.02, 0.11, 0], rot_z(yaw + relative)),
        foot("rf", [0.0, -0.1, 0], rot_z(yaw)),
    ]
    giwc = compute_giwc(cs)
    v = giwc.vrep
    rng = np.random.default_rng(8)
    centre = v.points.mean(axis=0) + v.rays.mean(axis=0) * 100.0
    for _ in range(40):
        u = rng.normal(size=6) * 300.0
        t_v = vrep_lp_step(v, centre, u)
        rate = giwc.A @ u
        moving = rate > 1e-12
        slack = giwc.b - giwc.A @ centre
        t_h = float(np.min(slack[moving] / rate[moving])) if moving.any() else math.inf
        if math.isinf(t_v):
            assert math.isinf(t_h)
        else:  # inside (conservative), and only by the 0.01 N margin
            assert t_h <= t_v
            on_boundary = centre + t_v * u
            assert (giwc.b - giwc.A @ on_boundary).min() >= -FAST_MARGIN - 1e-6


@pytest.mark.parametrize("name", ["two_feet_rotated", "feet_and_wall_hand"])
@pytest.mark.parametrize("method", ["fast", "exact"])
def test_rows_are_unit_distinct_and_irredundant(name: str, method: str) -> None:
    if method == "exact" and name == "feet_and_wall_hand":
        pytest.skip("2000+ faces: the LP check below would take minutes")
    giwc = giwc_of(name, method)
    a, b = giwc.A, giwc.b
    assert np.allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-12)
    dots = a @ a.T - np.eye(len(a))
    assert dots.max() < 1.0 - 1e-12, "duplicate faces"
    rng = np.random.default_rng(0)
    for i in rng.choice(len(a), size=min(40, len(a)), replace=False):
        others = np.delete(np.arange(len(a)), i)
        res = linprog(
            -a[i],
            A_ub=a[others],
            b_ub=b[others] + 1e-3,
            bounds=(None, None),
            method="highs",
        )
        # dropping face i must let the polyhedron grow past it
        assert res.status == 3 or -res.fun > b[i] + 1e-4, f"face {i} is redundant"


# --- membership vs the LP -----------------------------------------------------------


def check_membership_along_rays(
    giwc: Giwc, contacts: list[Contact], exact: bool
) -> int:
    rng = np.random.default_rng(11)
    centre = interior_wrench(contacts)
    n_inv = np.linalg.inv(giwc.normalization)
    checked = 0
    for _ in range(100):
        u = n_inv @ (rng.normal(size=6) * 300.0)
        t_lp = corner_force_lp(contacts, centre, u)
        assert t_lp > 0.0, "centre not strictly inside"
        t_h = hrep_step(giwc, centre, u)
        if exact:
            if math.isinf(t_lp):
                assert math.isinf(t_h)
            else:
                assert abs(t_h - t_lp) <= TOL["step_relative"] * max(1.0, t_lp)
        else:
            assert t_h <= t_lp * (1 + TOL["step_relative"]) + 1e-9, "fast not inside"
        t_ref = t_lp if math.isfinite(t_lp) else (t_h if math.isfinite(t_h) else 5.0)
        ts = np.r_[
            rng.uniform(0.0, 2.0 * t_ref, size=8),
            t_ref * (1 - TOL["push"]),
            t_ref * (1 + TOL["push"]),
        ]
        for t in ts:
            feasible = t <= t_lp
            inside = bool(giwc.contains(centre + t * u))
            if exact:
                assert inside == feasible, (t, t_lp, t_h)
            elif inside:
                assert feasible
            checked += 1
    return checked


@pytest.mark.parametrize("name", ["two_feet_rotated", "feet_and_wall_hand"])
def test_exact_membership_matches_lp(name: str) -> None:
    assert (
        check_membership_along_rays(giwc_of(name, "exact"), CONFIGS[name](), True)
        >= 1000
    )


@pytest.mark.parametrize("name", list(CONFIGS))
def test_fast_giwc_is_inside_the_lp_feasible_set(name: str) -> None:
    giwc = giwc_of(name, "fast")
    assert check_membership_along_rays(giwc, CONFIGS[name](), False) >= 1000
    gap = giwc.face_gap()  # support of the exact set minus the fast offsets
    assert gap.min() > -1e-9 * np.abs(giwc.b).max()


def test_points_on_exact_faces_pushed_in_and_out_match_lp() -> None:
    name = "two_feet_rotated"
    giwc, contacts = giwc_of(name, "exact"), CONFIGS[name]()
    rng = np.random.default_rng(5)
    n_inv = np.linalg.inv(giwc.normalization)
    for i in rng.choice(giwc.num_faces, size=40, replace=False):
        a = giwc.A[i]
        on_face = np.zeros(6)
        for v in giwc.summands:  # a point of the face = Σ of the summands' faces
            vals = v.points @ a
            on_face += v.points[vals >= vals.max() - 1e-9].mean(axis=0)
            if len(v.rays):
                tight = v.rays[np.abs(v.rays @ a) < 1e-9]
                on_face += 10.0 * tight.sum(axis=0)
        assert abs(a @ on_face - giwc.b[i]) < 1e-9 * np.abs(giwc.b).max()
        push = TOL["push"] * np.linalg.norm(on_face)
        for sign, expected in ((-1.0, True), (1.0, False)):
            w = n_inv @ (on_face + sign * push * a)
            assert bool(giwc.contains(w)) == expected
            assert (corner_force_lp(contacts, w, np.zeros(6)) >= 0.0) == expected


def test_static_equilibrium_lp_agrees_with_oracle() -> None:
    contacts = feet_and_wall_hand()
    rng = np.random.default_rng(2)
    for _ in range(30):
        com = np.r_[rng.uniform(-0.3, 0.4, 2), 0.9]
        push = np.r_[rng.normal(0, 80, 3), np.zeros(3)]
        w_int = np.r_[push[:3], np.cross([0.3, 0.0, 1.1], push[:3])]
        weight = MASS * STANDARD_GRAVITY
        needed = np.array([0, 0, weight, weight * com[1], -weight * com[0], 0]) - w_int
        oracle = corner_force_lp(contacts, needed, np.zeros(6)) >= 0.0
        assert static_equilibrium_lp(contacts, MASS, com, w_int).feasible == oracle


# --- potential: derivatives, argmin, signs ------------------------------------------


@pytest.mark.parametrize(
    "name", ["two_feet_rotated", "feet_and_wall_hand", "tilted_feet"]
)
def test_gradient_and_hessian_match_central_differences(name: str) -> None:
    push = [InteractionWrench((0.3, 0.1, 1.0), (-40.0, 15.0, -30.0), (1.0, 0.0, 2.0))]
    pot = BalancePotential(giwc_of(name, "fast"), MASS, push)
    opt = pot.argmin()
    assert opt.feasible and opt.converged
    rng = np.random.default_rng(1)
    step = 1e-5
    for _ in range(5):
        c = opt.com_xy + rng.normal(0, 0.01, 2)
        value, grad, feasible = pot.evaluate(c)
        assert feasible
        hess = pot.hessian(c)
        e = np.eye(2) * step
        fd_grad = np.array(
            [
                (pot.evaluate(c + e[k]).value - pot.evaluate(c - e[k]).value)
                / (2 * step)
                for k in range(2)
            ]
        )
        fd_hess = np.array(
            [
                (pot.evaluate(c + e[k]).gradient - pot.evaluate(c - e[k]).gradient)
                / (2 * step)
                for k in range(2)
            ]
        )
        assert np.allclose(
            grad,
            fd_grad,
            rtol=TOL["fd_relative"],
            atol=TOL["fd_relative"] * np.abs(fd_grad).max(),
        )
        assert np.allclose(
            hess,
            fd_hess,
            rtol=TOL["fd_relative"],
            atol=TOL["fd_relative"] * np.abs(fd_hess).max(),
        )
        assert np.all(np.linalg.eigvalsh(hess) > 0)  # convex inside


def test_gradient_points_uphill_of_face_distances() -> None:
    """Sign check of eq. (14) in this convention: moving the CoM toward the toes
    (+x) consumes the toe-side margin, so H grows: ∂H/∂x > 0 ahead of the optimum."""
    pot = BalancePotential(giwc_of("two_feet_aligned", "exact"), MASS)
    _, grad, _ = pot.evaluate([0.05, 0.0])
    assert grad[0] > 0 and abs(grad[1]) < 1e-9 * abs(grad[0])


@pytest.mark.parametrize("method", ["fast", "exact"])
@pytest.mark.parametrize("name", ["two_feet_aligned", "two_feet_rotated"])
def test_argmin_of_symmetric_stance(method: str, name: str) -> None:
    pot = BalancePotential(giwc_of(name, method), MASS)
    opt = pot.argmin()
    assert opt.feasible and opt.converged
    if name == "two_feet_aligned":  # symmetric about both vertical planes
        assert np.allclose(opt.com_xy, 0.0, atol=TOL["argmin_m"] * 1e-3)
    else:  # mirror-free in x, but the y of the optimum is still interior
        assert opt.margin > 0


@pytest.mark.parametrize("method", ["fast", "exact"])
@pytest.mark.parametrize(
    ("force", "height"), [(100.0, 1.0), (-150.0, 0.8), (250.0, 1.2)]
)
def test_horizontal_push_moves_argmin_by_lever_arm(
    method: str, force: float, height: float
) -> None:
    """A force F along +x on the robot at height h tilts it forward by a moment F·h;
    gravity balances it when the CoM moves back: x* = −F h / (m g). (Pushing a table
    forward, the robot feels F < 0 and leans into it, as in the paper's exp. 2.)"""
    pot = BalancePotential(
        giwc_of("two_feet_aligned", method),
        MASS,
        [InteractionWrench((0.4, 0.0, height), (force, 0.0, 0.0))],
    )
    opt = pot.argmin()
    assert opt.feasible and opt.converged
    expected = -force * height / (MASS * STANDARD_GRAVITY)
    assert abs(opt.com_xy[0] - expected) < TOL["argmin_m"]
    assert abs(opt.com_xy[1]) < TOL["argmin_m"]


def test_balancing_wrench_closes_eq_9() -> None:
    inter = [InteractionWrench((0.3, -0.2, 1.1), (20.0, -5.0, -60.0), (0.5, 1.0, -2.0))]
    pot = BalancePotential(giwc_of("feet_and_wall_hand", "fast"), MASS, inter)
    c = np.array([0.05, -0.02])
    w_bal = pot.balancing_wrench(c)
    com = np.r_[c, 0.9]
    f_g = np.array([0, 0, -MASS * STANDARD_GRAVITY])
    w_grav = np.r_[f_g, np.cross(com, f_g)]
    p, f, t = (np.array(v) for v in (inter[0].point, inter[0].force, inter[0].torque))
    w_int = np.r_[f, t + np.cross(p, f)]
    assert np.allclose(w_bal + w_int + w_grav, 0.0, atol=1e-9)
    assert np.allclose(
        pot.face_distances(c),
        giwc_of("feet_and_wall_hand", "fast").face_distances(w_bal),
    )


def test_outside_is_infinite_never_nan() -> None:
    pot = BalancePotential(giwc_of("two_feet_aligned", "fast"), MASS)
    for c in ([0.5, 0.0], [0.0, -2.0], [1e6, 1e6]):
        value, grad, feasible = pot.evaluate(c)
        assert value == math.inf and not feasible
        assert (
            np.all(np.isfinite(grad)) and grad @ (np.array(c) - 0.0) > 0
        )  # leads back
        assert np.all(np.isfinite(pot.hessian(c)))
        assert pot.margin(c) <= 0
    # beyond friction: no CoM position balances the push
    slide = BalancePotential(
        giwc_of("two_feet_aligned", "fast"),
        MASS,
        [((0, 0, 1.0), (0.9 * MASS * STANDARD_GRAVITY, 0, 0), (0, 0, 0))],
    )
    opt = slide.argmin()
    assert not opt.feasible and opt.com_xy is None and opt.potential == math.inf


def test_update_interaction_equals_rebuild() -> None:
    giwc = giwc_of("feet_and_wall_hand", "fast")
    inter = [
        InteractionWrench((0.3, 0.2, 1.0), (-30.0, 0.0, -50.0)),
        ((0.3, -0.2, 1.0), np.array([-30.0, 0.0, -50.0]), np.zeros(3)),
    ]
    pot = BalancePotential(giwc, MASS)
    pot.update_interaction(inter)
    fresh = BalancePotential(giwc, MASS, inter)
    assert np.allclose(pot.offsets, fresh.offsets, rtol=1e-13, atol=1e-9)
    pot.update_interaction_wrench_at_origin(np.zeros(6))
    assert np.allclose(pot.offsets, BalancePotential(giwc, MASS).offsets)


def test_compute_giwc_rejects_bad_input() -> None:
    with pytest.raises(ContactError, match="at least one"):
        compute_giwc([])
    with pytest.raises(ContactError, match="distinct"):
        compute_giwc([foot("a", [0, 0, 0]), foot("a", [0, 0.2, 0])])
    with pytest.raises(GeometryError, match="method"):
        compute_giwc(two_feet_aligned(), method="slow")  # type: ignore[arg-type]
    point = Contact("p", [0, 0, 0], np.eye(3), (0.0, 0.0), 0.5)
    with pytest.raises(GeometryError, match="characteristic_length"):
        compute_giwc([point])


# --- invariance properties on random stances ----------------------------------------


@st.composite
def stances(draw: st.DrawFn) -> tuple[list[Contact], list[InteractionWrench]]:
    kind = draw(st.sampled_from(["two_feet", "feet_hand", "four", "tilted"]))
    width = draw(st.floats(0.08, 0.2))
    yaw_l, yaw_r = draw(st.floats(-0.4, 0.4)), draw(st.floats(-0.4, 0.4))
    ahead = draw(st.floats(-0.15, 0.15))
    mu = draw(st.floats(0.4, 1.0))
    cs = [
        foot("lf", [ahead, width, 0.0], rot_z(yaw_l), friction=mu),
        foot("rf", [0.0, -width, 0.0], rot_z(yaw_r), friction=mu),
    ]
    if kind == "tilted":
        tilt = Rotation.from_euler(
            "xy", [draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.3, 0.3))]
        ).as_matrix()
        cs[0] = foot("lf", [ahead, width, 0.04], rot_z(yaw_l) @ tilt, friction=mu)
    if kind in ("feet_hand", "four"):
        cs.append(wall_hand(draw(st.floats(-0.4, 0.0))))
    if kind == "four":
        cs.append(
            Contact(
                "lh",
                [0.35, draw(st.floats(0.2, 0.5)), 0.8],
                np.eye(3),
                (0.05, 0.04),
                0.6,
                10.0,
                150.0,
            )
        )
    fx, fy, fz = (
        draw(st.floats(-60, 60)),
        draw(st.floats(-40, 40)),
        draw(st.floats(-80, 20)),
    )
    inter = [
        InteractionWrench(
            (0.35, 0.0, draw(st.floats(0.7, 1.3))),
            (fx, fy, fz),
            (0.0, 0.0, draw(st.floats(-3, 3))),
        )
    ]
    return cs, inter


def moved(
    cs: list[Contact],
    inter: list[InteractionWrench],
    shift: np.ndarray,
    scale: float = 1.0,
    yaw: float = 0.0,
):
    """The same stance translated by ``shift`` [m], yawed, and its lengths × scale."""
    rz = rot_z(yaw)
    out = [
        Contact(
            c.name,
            scale * (rz @ c.position) + shift,
            rz @ c.rotation,
            (scale * c.half_extents[0], scale * c.half_extents[1]),
            c.friction,
            c.min_normal_force,
            c.max_normal_force,
            c.torsion,
        )
        for c in cs
    ]
    out_i = [
        InteractionWrench(
            tuple(scale * (rz @ np.array(w.point)) + shift),
            tuple(rz @ np.array(w.force)),
            tuple(scale * (rz @ np.array(w.torque))),
        )
        for w in inter
    ]
    return out, out_i


PROPERTY = settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


@PROPERTY
@given(stance=stances(), shift=st.lists(st.floats(-5, 5), min_size=3, max_size=3))
def test_translating_the_stance_translates_argmin(stance, shift: list[float]) -> None:
    cs, inter = stance
    base = BalancePotential(compute_giwc(cs), MASS, inter).argmin()
    assume(base.feasible and base.converged)
    t = np.array(shift)
    cs2, inter2 = moved(cs, inter, t)
    other = BalancePotential(compute_giwc(cs2), MASS, inter2).argmin()
    assert other.feasible
    size = compute_giwc(cs).characteristic_length
    assert np.allclose(
        other.com_xy, base.com_xy + t[:2], atol=TOL["invariance_relative"] * size
    )
    assert math.isclose(
        other.potential, base.potential, rel_tol=TOL["potential_relative"]
    )


@PROPERTY
@given(stance=stances(), yaw=st.floats(-math.pi, math.pi))
def test_length_unit_and_yaw_do_not_move_argmin(stance, yaw: float) -> None:
    cs, inter = stance
    base = BalancePotential(compute_giwc(cs), MASS, inter).argmin()
    assume(base.feasible and base.converged)
    size = compute_giwc(cs).characteristic_length
    cs_cm, inter_cm = moved(cs, inter, np.zeros(3), scale=100.0)  # m → cm
    in_cm = BalancePotential(compute_giwc(cs_cm), MASS, inter_cm).argmin()
    assert np.allclose(
        in_cm.com_xy / 100.0, base.com_xy, atol=TOL["invariance_relative"] * size
    )
    assert math.isclose(
        in_cm.potential, base.potential, rel_tol=TOL["potential_relative"]
    )
    cs_y, inter_y = moved(cs, inter, np.zeros(3), yaw=yaw)
    yawed = BalancePotential(compute_giwc(cs_y), MASS, inter_y).argmin()
    assert np.allclose(
        yawed.com_xy,
        rot_z(yaw)[:2, :2] @ base.com_xy,
        atol=TOL["invariance_relative"] * size,
    )


@PROPERTY
@given(stance=stances())
def test_random_stances_fast_inside_lp_and_gradient_matches(stance) -> None:
    cs, inter = stance
    giwc = compute_giwc(cs)
    pot = BalancePotential(giwc, MASS, inter)
    opt = pot.argmin()
    assume(opt.feasible and opt.converged)
    # the optimal balancing wrench is LP-feasible (fast ⊂ exact)
    assert corner_force_lp(cs, opt.balancing_wrench_at_origin, np.zeros(6)) >= 0
    # and its gradient vanishes there; nearby it matches finite differences
    assert (
        np.linalg.norm(pot.evaluate(opt.com_xy).gradient)
        < 1e-6 * opt.potential / giwc.characteristic_length
    )
    c = opt.com_xy + 0.3 * opt.margin / np.abs(pot.slopes).max() * np.array([0.6, -0.8])
    step = 1e-6 * giwc.characteristic_length
    e = np.eye(2) * step
    fd = [
        (pot.evaluate(c + e[k]).value - pot.evaluate(c - e[k]).value) / (2 * step)
        for k in range(2)
    ]
    grad = pot.evaluate(c).gradient
    assert np.allclose(grad, fd, rtol=1e-4, atol=1e-4 * np.abs(fd).max())


def test_generators_of_giwc_are_inside_it() -> None:
    giwc = giwc_of("feet_and_wall_hand", "fast")
    gens = giwc.generators()
    assert isinstance(gens, VRep)
    # on the faces of the un-margined polyhedron: at most FAST_MARGIN outside
    assert np.all(gens.points @ giwc.A.T <= giwc.b + FAST_MARGIN * (1 + 1e-9))
    assert np.all(gens.rays @ giwc.A.T <= 1e-9)


def test_the_potential_takes_gravity_as_a_parameter() -> None:
    """Only the weight m g enters H: doubling g is doubling m."""
    giwc = giwc_of("two_feet_aligned", "fast")
    heavier = BalancePotential(giwc, 2.0 * MASS)
    stronger = BalancePotential(giwc, MASS, gravity=2.0 * STANDARD_GRAVITY)
    assert stronger.weight == pytest.approx(heavier.weight, rel=1e-15)
    assert np.allclose(stronger.offsets, heavier.offsets, rtol=1e-12, atol=0.0)
    assert BalancePotential(giwc, MASS).gravity == STANDARD_GRAVITY
    with pytest.raises(GeometryError, match="gravity"):
        BalancePotential(giwc, MASS, gravity=0.0)
