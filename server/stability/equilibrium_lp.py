"""Exact static feasibility of a stance by linear programming, without the GIWC.

Do per-contact wrenches inside their contact sets (eq. 6) balance gravity and the
interaction wrench? One LP (HiGHS) over the 6k contact wrenches: the reference the
GIWC routes are checked against, and the analysis API's exact answer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.core.constants import STANDARD_GRAVITY
from server.core.errors import GeometryError
from server.core.types import FloatArray
from server.polyhedra.linear_programs import solve_lp
from server.stability.contact_model import Contact


@dataclass(frozen=True)
class EquilibriumLP:
    """Result of :func:`static_equilibrium_lp`."""

    feasible: bool
    contact_wrenches_local: FloatArray | None
    """(k, 6) per-contact wrenches (contact point, contact axes) when feasible."""
    message: str


def static_equilibrium_lp(
    contacts: Sequence[Contact],
    mass: float,
    com: npt.ArrayLike,
    interaction_wrench: npt.ArrayLike | None = None,
    gravity: float = STANDARD_GRAVITY,
) -> EquilibriumLP:
    """Exact static feasibility: do per-contact wrenches in their sets balance gravity
    and the interaction wrench? An LP (HiGHS) over the 6k contact wrenches.

    Args:
        contacts: balancing contacts.
        mass: [kg]. com: (3,) CoM position [m].
        interaction_wrench: (6,) total interaction wrench on the robot at the world
            origin [N, N·m] (see :func:`interaction_wrench_at_origin`).
        gravity: g [m/s²]; gravity is (0, 0, −g).
    """
    com = np.asarray(com, dtype=float)
    weight = mass * gravity
    w_int = (
        np.zeros(6) if interaction_wrench is None else np.asarray(interaction_wrench)
    )
    required = np.array([0.0, 0.0, weight, weight * com[1], -weight * com[0], 0.0])
    required = required - w_int
    k = len(contacts)
    a_eq = np.hstack([c.wrench_to_world() for c in contacts])
    blocks = [c.hrep_local for c in contacts]
    rows = sum(len(b) for _, b in blocks)
    a_ub = np.zeros((rows, 6 * k))
    b_ub = np.zeros(rows)
    r = 0
    for i, (a_i, b_i) in enumerate(blocks):
        a_ub[r : r + len(b_i), 6 * i : 6 * i + 6] = a_i
        b_ub[r : r + len(b_i)] = b_i
        r += len(b_i)
    # Forces in units of the weight, so every LP is O(1) whatever the mass.
    scale = max(weight, 1e-9)
    res = solve_lp(
        np.zeros(6 * k),
        A_ub=a_ub,
        b_ub=b_ub / scale,
        A_eq=a_eq,
        b_eq=required / scale,
        bounds=[(None, None)] * (6 * k),
    )
    if res.status == 0:
        return EquilibriumLP(True, scale * res.x.reshape(k, 6), "feasible")
    if res.status == 2:
        return EquilibriumLP(False, None, "infeasible")
    raise GeometryError(f"equilibrium LP failed: {res.message}")
