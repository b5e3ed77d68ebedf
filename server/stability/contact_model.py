"""Contact model: the set of wrenches one balancing contact can exert (paper eq. 6).

A :class:`Contact` is a rigid rectangle (or a point) touching the environment. Its
frame has the z axis along the surface normal pointing **into the robot** and the x
axis along the sole's length; ``half_extents = (X, Y)`` are the half-length and
half-width. A contact wrench ``w = (f, τ)`` is the wrench the environment exerts **on
the robot**, with the moment taken at the contact point, both in contact axes.

The wrench set is ``P = C ∩ {f_min ≤ f_z ≤ f_max}`` where ``C`` is the contact wrench
cone, chosen by ``torsion``:

``"exact"``
    The cone of a rigid rectangle with a linearized friction pyramid
    ``|f_x|, |f_y| ≤ μ f_z`` at each corner, in the closed form of Caron, Pham &
    Nakamura (ICRA 2015) — 16 inequalities::

        |f_x| ≤ μ f_z,   |f_y| ≤ μ f_z                         friction
        |τ_x| ≤ Y f_z,   |τ_y| ≤ X f_z                         CoP in the sole
        τ_min ≤ τ_z ≤ τ_max                                    torsion
        τ_min = −μ(X+Y) f_z + |Y f_x − μ τ_x| + |X f_y − μ τ_y|
        τ_max = +μ(X+Y) f_z − |Y f_x + μ τ_x| − |X f_y + μ τ_y|

    Its generators are the 4 × 4 edges of the corner pyramids (16 rays).

``"paper"``
    Eq. (6) as printed: friction and CoP rows only, the yaw moment τ_z is free (the
    cone contains the line ``(0, 0, 0, 0, 0, ±1)``). 8 inequalities, 16 rays + 1 line.

A point contact (``half_extents = (0, 0)``) keeps only the friction pyramid at the
point (the moment rows force τ = 0, except τ_z in ``"paper"`` mode).

Frames are spelled out in names: :func:`wrench_contact_to_world` is the 6 × 6 adjoint
that maps a wrench at the contact point in contact axes to the same wrench in world
axes with the moment at a reference point (default: the world origin). It and the
other wrench helpers live in :mod:`server.stability.wrenches` and are re-exported
here.

Public API: :class:`Contact`; re-exported: :func:`skew`,
:func:`wrench_contact_to_world`, :func:`wrench_world_to_contact`,
:func:`move_moment_point`, :func:`wrench_of_force_at_point`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
import numpy.typing as npt

from server.core.errors import ContactError
from server.core.types import FloatArray
from server.polyhedra.wrench_polyhedra import HRep, VRep, vrep_from_hrep
from server.stability.actuation import frozen_array, normal_force_cap
from server.stability.wrenches import move_moment_point as move_moment_point
from server.stability.wrenches import skew as skew
from server.stability.wrenches import (
    wrench_contact_to_world as wrench_contact_to_world,
)
from server.stability.wrenches import (
    wrench_of_force_at_point as wrench_of_force_at_point,
)
from server.stability.wrenches import (
    wrench_world_to_contact as wrench_world_to_contact,
)

Torsion = Literal["exact", "paper"]

ROTATION_TOLERANCE = 1e-6
"""Max |RᵀR − I| entry and |det R − 1| accepted for a contact rotation."""


@dataclass(frozen=True, eq=False)
class Contact:
    """One balancing contact: pose, sole size, friction and normal-force bounds.

    Derived quantities (H- and V-representations, world versions) are computed once
    and cached on the instance; arrays returned are read-only.
    """

    name: str
    """Label used in messages and results (e.g. ``"left_foot"``)."""
    position: FloatArray
    """(3,) contact point (sole centre) in the world [m]."""
    rotation: FloatArray
    """(3, 3) world-from-contact rotation; column z = surface normal into the robot,
    column x = along the sole's length."""
    half_extents: tuple[float, float] = (0.0, 0.0)
    """(X, Y) half-length along x and half-width along y [m]; (0, 0) = point."""
    friction: float = 0.7
    """μ of the linearized pyramid ``|f_x|, |f_y| ≤ μ f_z`` (contact axes) [-]."""
    min_normal_force: float = 0.0
    """f_z lower bound (eq. 6; 50 N in the paper) [N]."""
    max_normal_force: float | None = None
    """f_z upper bound, e.g. 100 N on a supporting hand; None = unbounded [N]."""
    torsion: Torsion = "exact"
    """``"exact"``: 16-row rectangle cone; ``"paper"``: τ_z unbounded (eq. 6)."""
    actuation_rows: tuple[FloatArray, FloatArray] | None = None
    """``(A, b)`` of the limb's actuation wrench set in contact axes at the contact
    point (:func:`server.stability.actuation.actuation_rows_local`, eq. A2), or
    None: the contact set of eq. (6) alone. Local axes, so a contact turned with
    its limb (a yawed stance) keeps them."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.name, str) or not self.name:
            raise ContactError(f"name must be a non-empty string, got {self.name!r}")
        where = f"contact '{self.name}': "
        try:
            set_(self, "position", frozen_array(self.position, (3,), "position"))
            rot = frozen_array(self.rotation, (3, 3), "rotation")
            he = frozen_array(self.half_extents, (2,), "half_extents")
        except ContactError as exc:
            raise ContactError(where + str(exc)) from None
        ortho = np.abs(rot.T @ rot - np.eye(3)).max()
        det = float(np.linalg.det(rot))
        if ortho > ROTATION_TOLERANCE or abs(det - 1.0) > ROTATION_TOLERANCE:
            raise ContactError(
                where + f"rotation must be orthonormal with det = +1 "
                f"(|RᵀR − I| = {ortho:.2e}, det = {det:.6f}; "
                f"tolerance {ROTATION_TOLERANCE:g})"
            )
        set_(self, "rotation", rot)
        if np.any(he < 0.0):
            raise ContactError(
                where + f"half_extents must be >= 0 m, got {he.tolist()}"
            )
        set_(self, "half_extents", (float(he[0]), float(he[1])))
        mu = self._finite_float(self.friction, "friction", where)
        if not mu > 0.0:
            raise ContactError(where + f"friction must be > 0, got {mu}")
        set_(self, "friction", mu)
        f_min = self._finite_float(self.min_normal_force, "min_normal_force", where)
        if f_min < 0.0:
            raise ContactError(where + f"min_normal_force must be >= 0 N, got {f_min}")
        set_(self, "min_normal_force", f_min)
        if self.max_normal_force is not None:
            f_max = self._finite_float(self.max_normal_force, "max_normal_force", where)
            if not f_max > f_min:
                raise ContactError(
                    where + f"max_normal_force must be None or > min_normal_force "
                    f"({f_min} N), got {f_max}"
                )
            set_(self, "max_normal_force", f_max)
        if self.torsion not in ("exact", "paper"):
            raise ContactError(
                where + f"torsion must be 'exact' or 'paper', got {self.torsion!r}"
            )
        if self.actuation_rows is not None:
            try:
                a_act, b_act = self.actuation_rows
                b_arr = np.array(b_act, dtype=float)
                a_arr = frozen_array(a_act, (len(b_arr), 6), "actuation_rows A")
                b_arr = frozen_array(b_arr, (len(b_arr),), "actuation_rows b")
            except (TypeError, ValueError):
                raise ContactError(
                    where + "actuation_rows must be a pair (A (r, 6), b (r,))"
                ) from None
            except ContactError as exc:
                raise ContactError(where + str(exc)) from None
            set_(self, "actuation_rows", (a_arr, b_arr))

    @staticmethod
    def _finite_float(value: object, name: str, where: str) -> float:
        try:
            out = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            raise ContactError(
                where + f"{name} must be a number, got {value!r}"
            ) from None
        if not math.isfinite(out):
            raise ContactError(where + f"{name} must be finite, got {out}")
        return out

    # --- geometry -----------------------------------------------------------------

    @property
    def normal(self) -> FloatArray:
        """(3,) unit surface normal in the world, pointing into the robot."""
        return self.rotation[:, 2]

    @property
    def is_point(self) -> bool:
        """True when the sole has zero area."""
        return self.half_extents == (0.0, 0.0)

    @cached_property
    def corners_local(self) -> FloatArray:
        """(4, 3) sole corners in contact axes, counter-clockwise [m]."""
        x, y = self.half_extents
        out = np.array([[x, y, 0.0], [-x, y, 0.0], [-x, -y, 0.0], [x, -y, 0.0]])
        out.flags.writeable = False
        return out

    @cached_property
    def corners_world(self) -> FloatArray:
        """(4, 3) sole corners in the world, counter-clockwise about the normal [m]."""
        out = self.position + self.corners_local @ self.rotation.T
        out.flags.writeable = False
        return out

    def wrench_to_world(
        self, reference_point: npt.ArrayLike | None = None
    ) -> FloatArray:
        """(6, 6) :func:`wrench_contact_to_world` for this contact."""
        return wrench_contact_to_world(self.rotation, self.position, reference_point)

    # --- H-representation -----------------------------------------------------------

    @cached_property
    def cone_hrep_local(self) -> FloatArray:
        """(16, 6) or (8, 6) rows ``a`` of the cone ``C = {w : a·w ≤ 0}``.

        Wrench at the contact point in contact axes. Caron et al. ICRA 2015 closed
        form for ``"exact"``; friction and CoP rows only for ``"paper"``.
        """
        mu = self.friction
        x, y = self.half_extents
        rows = [
            [1.0, 0.0, -mu, 0.0, 0.0, 0.0],  # f_x ≤ μ f_z
            [-1.0, 0.0, -mu, 0.0, 0.0, 0.0],
            [0.0, 1.0, -mu, 0.0, 0.0, 0.0],  # f_y ≤ μ f_z
            [0.0, -1.0, -mu, 0.0, 0.0, 0.0],
            [0.0, 0.0, -y, 1.0, 0.0, 0.0],  # τ_x ≤ Y f_z  (CoP_y = τ_x/f_z ≤ Y)
            [0.0, 0.0, -y, -1.0, 0.0, 0.0],
            [0.0, 0.0, -x, 0.0, 1.0, 0.0],  # τ_y ≤ X f_z  (CoP_x = −τ_y/f_z ≥ −X)
            [0.0, 0.0, -x, 0.0, -1.0, 0.0],
        ]
        if self.torsion == "exact":
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    # τ_min ≤ τ_z, one row per sign pattern of the two |·| terms
                    rows.append(
                        [s1 * y, s2 * x, -mu * (x + y), -s1 * mu, -s2 * mu, -1.0]
                    )
            for s1 in (1.0, -1.0):
                for s2 in (1.0, -1.0):
                    # τ_z ≤ τ_max
                    rows.append([s1 * y, s2 * x, -mu * (x + y), s1 * mu, s2 * mu, 1.0])
        out = np.array(rows)
        out.flags.writeable = False
        return out

    @cached_property
    def hrep_local(self) -> tuple[FloatArray, FloatArray]:
        """``(A_i, b_i)`` of the wrench set ``{w : A_i w ≤ b_i}`` (eq. 6).

        The cone rows of :attr:`cone_hrep_local` followed by ``−f_z ≤ −f_min`` (when
        f_min > 0; else friction already implies f_z ≥ 0) and, when bounded,
        ``f_z ≤ f_max``, then the actuation rows if any (eq. A2). Wrench at the
        contact point in contact axes [N, N·m]. 16 to 18 rows for ``"exact"``, 8
        fewer for ``"paper"``, no redundant row — without actuation rows (of which
        some are usually redundant).
        Cached: cheap to call from the controller.
        """
        cone = self.cone_hrep_local
        extra_a, extra_b = [], []
        if self.min_normal_force > 0.0:  # f_z ≥ 0 already follows from friction
            extra_a.append([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])
            extra_b.append(-self.min_normal_force)
        if self.max_normal_force is not None:
            extra_a.append([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
            extra_b.append(self.max_normal_force)
        a = np.vstack([cone, np.reshape(extra_a, (-1, 6))])
        b = np.concatenate([np.zeros(len(cone)), extra_b])
        if self.actuation_rows is not None:  # the limb's joints (eq. A2)
            a = np.vstack([a, self.actuation_rows[0]])
            b = np.concatenate([b, self.actuation_rows[1]])
        a.flags.writeable = False
        b.flags.writeable = False
        return a, b

    @cached_property
    def hrep_world_axes(self) -> tuple[FloatArray, FloatArray]:
        """``(A, b)`` on ``(f, τ at the contact point)`` in **world axes**.

        What a wrench-distribution QP with per-contact wrenches in world axes needs:
        ``A = A_i blockdiag(Rᵀ, Rᵀ)``. Shapes as :attr:`hrep_local`.
        """
        a_loc, b = self.hrep_local
        rot_t = self.rotation.T
        a = np.hstack([a_loc[:, :3] @ rot_t, a_loc[:, 3:] @ rot_t])
        a.flags.writeable = False
        return a, b

    def hrep_world(
        self, reference_point: npt.ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """``(A, b)`` on the world-axes wrench with the moment at ``reference_point``.

        Default moment point: world origin. ``A = A_i X⁻¹`` with X the adjoint of
        :func:`wrench_contact_to_world`. Shapes as :attr:`hrep_local`.
        """
        a_loc, b = self.hrep_local
        inv = wrench_world_to_contact(self.rotation, self.position, reference_point)
        return a_loc @ inv, b.copy()

    # --- V-representation -----------------------------------------------------------

    @cached_property
    def cone_rays_local(self) -> FloatArray:
        """(k, 6) generators of the cone, each with unit normal force f_z = 1.

        ``"exact"``: the wrench (at the contact point) of each edge of the friction
        pyramid at each corner, 16 for a rectangle, 4 for a point. ``"paper"``: the 16
        vertices of the box cross-section (f_x, f_y, τ_x, τ_y) = (±μ, ±μ, ±Y, ±X) at
        τ_z = 0 (4 for a point); the τ_z line is :attr:`cone_lines_local`.
        """
        mu = self.friction
        edges = np.array(
            [[mu, mu, 1.0], [-mu, mu, 1.0], [-mu, -mu, 1.0], [mu, -mu, 1.0]]
        )
        corners = self.corners_local[:1] if self.is_point else self.corners_local
        rays = []
        if self.torsion == "exact":
            for p in corners:
                for f in edges:
                    rays.append(wrench_of_force_at_point(p, f))
        else:
            x, y = self.half_extents
            moments = (
                [(0.0, 0.0)] if self.is_point else [(y, x), (-y, x), (-y, -x), (y, -x)]
            )
            for f in edges:
                for tx, ty in moments:
                    rays.append(np.concatenate([f, [tx, ty, 0.0]]))
        out = _unique_rows(np.array(rays))
        out.flags.writeable = False
        return out

    @property
    def cone_lines_local(self) -> FloatArray:
        """(l, 6) lineality of the cone: the free τ_z in ``"paper"`` mode, else none."""
        if self.torsion == "paper":
            return np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
        return np.zeros((0, 6))

    @cached_property
    def generators_local(self) -> VRep:
        """V-representation of the wrench set in contact axes at the contact point.

        Every cone ray has f_z = 1, so the slice f_z = t of the cone is t times the
        convex hull of the rays. Hence, with only a lower bound, ``P = conv(f_min
        rays) + cone(rays)``; with an upper bound, ``P = conv(f_min rays ∪ f_max
        rays)`` (the apex 0 when f_min = 0). Lines as :attr:`cone_lines_local`.
        With actuation rows, the vertices (and any rays) of the whole H-rep by
        cdd's double description.
        """
        if self.actuation_rows is not None:  # a polytope: cdd on its H-rep
            return vrep_from_hrep(HRep(*self.hrep_local))
        rays = self.cone_rays_local
        f_min, f_max = self.min_normal_force, self.max_normal_force
        lines = self.cone_lines_local
        if f_max is None:
            points = np.zeros((1, 6)) if f_min == 0.0 else f_min * rays
            return VRep(points=points, rays=rays, lines=lines)
        low = np.zeros((1, 6)) if f_min == 0.0 else f_min * rays
        return VRep(points=np.vstack([low, f_max * rays]), rays=None, lines=lines)

    @cached_property
    def effective_max_normal_force(self) -> float | None:
        """The normal-force bound the fast GIWC uses [N]: :attr:`max_normal_force`,
        or with actuation rows the smaller of it and the limb's
        :func:`~server.stability.actuation.normal_force_cap` (None: unbounded)."""
        if self.actuation_rows is None:
            return self.max_normal_force
        cap = normal_force_cap(
            self.hrep_local, self.cone_rays_local, self.min_normal_force, self.name
        )
        if self.max_normal_force is not None:
            cap = min(cap, self.max_normal_force)
        return None if math.isinf(cap) else cap

    @property
    def giwc_max_normal_force(self) -> float | None:
        """The normal-force bound the fast GIWC uses [N] (None: unbounded): a point
        contact's :attr:`effective_max_normal_force` (its limb's cap with actuation
        rows), an area contact's :attr:`max_normal_force` (server/stability/giwc.py
        says why a sole keeps its cone)."""
        return (
            self.effective_max_normal_force if self.is_point else self.max_normal_force
        )

    def generators_world(self, reference_point: npt.ArrayLike | None = None) -> VRep:
        """:attr:`generators_local` mapped to world axes, moment at the reference."""
        return self.generators_local.transformed(self.wrench_to_world(reference_point))

    def contains_local(self, wrench: npt.ArrayLike, tolerance: float = 0.0) -> bool:
        """True if ``A_i w ≤ b_i + tolerance`` (wrench at the contact point, contact
        axes) [N, N·m]."""
        a, b = self.hrep_local
        return bool(np.all(a @ np.asarray(wrench, dtype=float) <= b + tolerance))


def _unique_rows(a: FloatArray, decimals: int = 12) -> FloatArray:
    """Rows of ``a`` without exact duplicates (first occurrence order kept)."""
    _, idx = np.unique(np.round(a, decimals), axis=0, return_index=True)
    return a[np.sort(idx)]
