"""The brute-force LP the stability tests measure the GIWC and the contact sets
against: how far a wrench can move along a direction and stay a sum of contact
forces (scipy's HiGHS, tight tolerances)."""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linprog

LP_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
}


def ray_length(
    w: np.ndarray,
    ub_rows: list[np.ndarray],
    ub_rhs: list[float],
    centre: np.ndarray,
    direction: np.ndarray,
) -> float:
    """max t ≥ 0 with ``centre + t·direction = w[:, :-1] @ x`` and
    ``ub_rows @ (x, t) ≤ ub_rhs`` (the last variable is t: ``w``'s last column is
    ignored, −direction takes its place). +inf if unbounded, −1 if even the centre
    is infeasible."""
    nv = w.shape[1]
    a_eq = np.c_[w[:, :-1], -direction]
    cost = np.zeros(nv)
    cost[-1] = -1.0
    res = linprog(
        cost,
        A_ub=np.array(ub_rows),
        b_ub=np.array(ub_rhs),
        A_eq=a_eq,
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
