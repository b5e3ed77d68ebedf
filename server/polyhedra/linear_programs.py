"""One entry point for the project's linear programs (scipy's HiGHS).

HiGHS' default (dual simplex after presolve) sometimes stops with model status
"Unknown" (scipy status 4, numerical difficulties) on degenerate but well-posed
problems, e.g. several coplanar contacts that nearly coincide: found by the
analysis API's fuzz test, where a valid stance was refused with 422. The interior
point method then decides them. :func:`solve_lp` tries the solvers in turn and
returns the first decided answer (optimal, infeasible or unbounded).
"""

from __future__ import annotations

from typing import Any

from scipy.optimize import OptimizeResult, linprog

DECIDED = (0, 2, 3)
"""scipy status codes that answer the problem: optimal, infeasible, unbounded."""

METHODS = ("highs", "highs-ipm")


def solve_lp(c: Any, **problem: Any) -> OptimizeResult:
    """``linprog(c, method=m, **problem)`` for m in :data:`METHODS`, stopping at the
    first decided answer; the last result if none decides (status 1 or 4)."""
    res = None
    for method in METHODS:
        res = linprog(c, method=method, **problem)
        if res.status in DECIDED:
            return res
    return res
