"""The wrench-distribution QP (eq. 4–6) solved by piqp, against independent oracles.

Oracles: (1) feasibility of the returned wrenches in every contact's own H-rep and
the equality (5) recomputed by hand; (2) optimality against scipy's SLSQP on the hard
problem (no slack): piqp's cost must not exceed SLSQP's; (3) infeasibility against a
scipy LP (linprog) that proves no hard solution exists: then the QP reports
``relaxed`` with a positive slack, and never NaN.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog, minimize

from server.control.wrench_qp import ContactConstraint, WrenchDistributionQP
from server.core.constants import STANDARD_GRAVITY
from server.stability.contact_model import Contact

EQUALITY_TOLERANCE = 1e-3  # [N, N·m] piqp eps_abs ~1e-8 scaled by ~1e3 N wrenches
INEQUALITY_TOLERANCE = 1e-3
COST_TOLERANCE = 1e-4  # relative; SLSQP stops at ~1e-6 relative itself
MASS, G = 90.0, STANDARD_GRAVITY


def feet(spread: float = 0.17, fmin: float = 50.0) -> list[Contact]:
    return [
        Contact(
            name,
            np.array([0.0, y, 0.0]),
            np.eye(3),
            (0.105, 0.065),
            friction=0.7,
            min_normal_force=fmin,
        )
        for name, y in (("left_foot", spread / 2), ("right_foot", -spread / 2))
    ]


def wall_hand() -> Contact:
    # hand on a wall in front (normal -x into the robot): contact z = -x world
    rot = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    return Contact(
        "right_hand", np.array([0.5, -0.3, 1.0]), rot, (0.0, 0.0), 0.7, 5.0, 100.0
    )


def constraints(contacts: list[Contact]) -> list[ContactConstraint]:
    return [ContactConstraint(c.name, c.position, *c.hrep_world_axes) for c in contacts]


def check_solution(qp: WrenchDistributionQP, contacts, com, w_des, forces) -> None:
    grasp = qp.grasp_matrix(com)
    assert np.abs(grasp @ forces.ravel() - w_des).max() < EQUALITY_TOLERANCE
    for contact, wrench in zip(contacts, forces, strict=True):
        a, b = contact.hrep_world_axes
        assert (a @ wrench - b).max() < INEQUALITY_TOLERANCE


def hard_cost_slsqp(qp: WrenchDistributionQP, contacts, com, w_des) -> float:
    grasp = qp.grasp_matrix(com).copy()
    f_def = qp.default_distribution(grasp, w_des)
    q = qp.weights_diagonal
    a = np.zeros((0, grasp.shape[1]))
    rows = []
    for k, c in enumerate(contacts):
        ak, bk = c.hrep_world_axes
        blk = np.zeros((ak.shape[0], grasp.shape[1]))
        blk[:, 6 * k : 6 * k + 6] = ak
        rows.append((blk, bk))
    a = np.vstack([r[0] for r in rows])
    b = np.concatenate([r[1] for r in rows])
    # Solve in units of SCALE newtons: SLSQP's line search copes badly with 1e3 N.
    scale = 100.0
    x0 = np.tile([0, 0, MASS * G / len(contacts), 0, 0, 0], len(contacts)) / scale
    res = minimize(
        lambda y: 0.5 * np.sum(q * (y - f_def / scale) ** 2),
        x0,
        jac=lambda y: q * (y - f_def / scale),
        constraints=[
            {
                "type": "eq",
                "fun": lambda y: grasp @ y - w_des / scale,
                "jac": lambda y: grasp,
            },
            {"type": "ineq", "fun": lambda y: b / scale - a @ y, "jac": lambda y: -a},
        ],
        method="SLSQP",
        options={"maxiter": 1000, "ftol": 1e-14},
    )
    assert res.success, res.message
    return float(res.fun) * scale**2, f_def


def cost(qp, f, f_def) -> float:
    return float(0.5 * np.sum(qp.weights_diagonal * (f.ravel() - f_def) ** 2))


CASES = {
    "standing": (
        feet(),
        np.array([0.0, 0.0, 0.88]),
        np.array([0, 0, MASS * G, 0, 0, 0]),
    ),
    "leaning": (
        feet(),
        np.array([0.06, 0.03, 0.88]),
        np.array([20.0, -10.0, MASS * G, 3.0, -8.0, 1.0]),
    ),
    "hand_on_wall": (
        [*feet(), wall_hand()],
        np.array([0.15, 0.0, 0.85]),
        np.array([-60.0, 5.0, MASS * G, 0.0, 10.0, 0.0]),
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_qp_is_feasible_and_optimal(case: str) -> None:
    contacts, com, w_des = CASES[case]
    qp = WrenchDistributionQP()
    qp.set_contacts(constraints(contacts))
    result = qp.solve(com, w_des)
    assert result.status == "ok", result
    check_solution(qp, contacts, com, w_des, result.forces)
    best, f_def = hard_cost_slsqp(qp, contacts, com, w_des)
    assert cost(qp, result.forces, f_def) <= best * (1 + COST_TOLERANCE) + 1e-6


def test_persistent_solver_tracks_changing_problems() -> None:
    """One setup, many updates (as in the 1 kHz loop): every solution stays exact."""
    contacts = feet()
    qp = WrenchDistributionQP()
    qp.set_contacts(constraints(contacts))
    rng = np.random.default_rng(7)
    for _ in range(200):
        com = np.array([*rng.uniform(-0.04, 0.04, 2), 0.88])
        w_des = np.array(
            [
                *rng.uniform(-30, 30, 2),
                MASS * G + rng.uniform(-50, 50),
                *rng.uniform(-5, 5, 3),
            ]
        )
        result = qp.solve(com, w_des)
        assert result.status == "ok"
        check_solution(qp, contacts, com, w_des, result.forces)


def test_infeasible_request_is_relaxed_not_garbage() -> None:
    """A 2000 N forward pull: an LP proves no hard solution; the QP relaxes (5)."""
    contacts = feet()
    com = np.array([0.0, 0.0, 0.88])
    w_des = np.array([2000.0, 0.0, MASS * G, 0.0, 2000.0 * 0.9, 0.0])
    qp = WrenchDistributionQP()
    qp.set_contacts(constraints(contacts))
    grasp = qp.grasp_matrix(com).copy()
    a = np.zeros((0, 12))
    blocks = []
    for k, c in enumerate(contacts):
        ak, bk = c.hrep_world_axes
        blk = np.zeros((ak.shape[0], 12))
        blk[:, 6 * k : 6 * k + 6] = ak
        blocks.append((blk, bk))
    a = np.vstack([x[0] for x in blocks])
    b = np.concatenate([x[1] for x in blocks])
    lp = linprog(
        np.zeros(12), A_ub=a, b_ub=b, A_eq=grasp, b_eq=w_des, bounds=[(None, None)] * 12
    )
    assert lp.status == 2  # infeasible
    result = qp.solve(com, w_des)
    assert result.status == "relaxed"
    assert result.slack_norm > 1.0
    assert np.all(np.isfinite(result.forces))
    for contact, wrench in zip(contacts, result.forces, strict=True):
        ak, bk = contact.hrep_world_axes
        assert (ak @ wrench - bk).max() < INEQUALITY_TOLERANCE  # contacts stay valid
