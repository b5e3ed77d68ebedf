"""Wrench algebra: frames, moment points, and the ZMP of a wrench.

A wrench is ``w = (f, τ)`` (6,) [N, N·m]: a force and the moment it makes about a
stated point, in stated axes. Moving the moment point from ``a`` to ``b`` keeps the
force and adds the moment of the force applied at ``a`` about ``b``:
``τ_b = τ_a + (a − b) × f`` (:func:`move_moment_point`). The lab has one function for
it; the few per-tick loops that write it out in floats say so and why.

**ZMP.** On the plane z = h, the zero-moment point of a wrench with moment ``τ`` at
the world origin is the point p of the plane about which the moment has no
horizontal part: ``τ − p × f`` has zero x and y components, i.e.
``p_x = (h f_x − τ_y) / f_z``, ``p_y = (h f_y + τ_x) / f_z``, defined for f_z > 0
(:func:`zmp_of_wrench`, :func:`zmp_of_wrenches` for a set of ground wrenches,
:func:`zmp_numerator_rows` for the linear form the support areas use).

Public API: :func:`skew`, :func:`wrench_contact_to_world`,
:func:`wrench_world_to_contact`, :func:`move_moment_point`,
:func:`wrench_of_force_at_point`, :func:`zmp_numerator_rows`, :func:`zmp_of_wrench`,
:func:`zmp_of_wrenches`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from server.core.errors import GeometryError
from server.core.types import FloatArray


def skew(v: npt.ArrayLike) -> FloatArray:
    """(3, 3) matrix ``[v]×`` with ``[v]× u = v × u``."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def wrench_contact_to_world(
    rotation: npt.ArrayLike,
    position: npt.ArrayLike,
    reference_point: npt.ArrayLike | None = None,
) -> FloatArray:
    """(6, 6) map of a wrench at the contact point in contact axes to world axes.

    ``w_world = X w_contact`` with ``f_w = R f_c`` and
    ``τ_w = R τ_c + (p − o) × (R f_c)``, the moment taken at ``reference_point`` o
    (default: world origin).

    Args:
        rotation: (3, 3) world-from-contact rotation R.
        position: (3,) contact point p in the world [m].
        reference_point: (3,) moment point o in the world [m].
    """
    rot = np.asarray(rotation, dtype=float)
    lever = np.asarray(position, dtype=float)
    if reference_point is not None:
        lever = lever - np.asarray(reference_point, dtype=float)
    out = np.zeros((6, 6))
    out[:3, :3] = rot
    out[3:, 3:] = rot
    out[3:, :3] = skew(lever) @ rot
    return out


def wrench_world_to_contact(
    rotation: npt.ArrayLike,
    position: npt.ArrayLike,
    reference_point: npt.ArrayLike | None = None,
) -> FloatArray:
    """(6, 6) inverse of :func:`wrench_contact_to_world`."""
    rot_t = np.asarray(rotation, dtype=float).T
    lever = np.asarray(position, dtype=float)
    if reference_point is not None:
        lever = lever - np.asarray(reference_point, dtype=float)
    out = np.zeros((6, 6))
    out[:3, :3] = rot_t
    out[3:, 3:] = rot_t
    out[3:, :3] = -rot_t @ skew(lever)
    return out


def move_moment_point(
    wrench: npt.ArrayLike, from_point: npt.ArrayLike, to_point: npt.ArrayLike
) -> FloatArray:
    """(6,) the same wrench with its moment taken at ``to_point`` instead.

    ``τ_to = τ_from + (from − to) × f`` [N·m]; points in the same frame [m].

    In floats, operation for operation what ``np.cross`` computes (the same bits):
    ~3 µs a call where ``np.cross`` alone takes ~28 µs (numpy 2.4, this VM).
    """
    fx, fy, fz, tx, ty, tz = np.asarray(wrench, dtype=float).tolist()
    return _moved((fx, fy, fz), (tx, ty, tz), from_point, to_point)


def wrench_of_force_at_point(
    point: npt.ArrayLike,
    force: npt.ArrayLike,
    torque: npt.ArrayLike | None = None,
    reference_point: npt.ArrayLike | None = None,
) -> FloatArray:
    """(6,) wrench of a force [N] (plus a pure torque [N·m]) applied at ``point`` [m].

    The moment is taken at ``reference_point`` (default: world origin).
    """
    f = np.asarray(force, dtype=float).tolist()
    pure = [0.0, 0.0, 0.0] if torque is None else np.asarray(torque, float).tolist()
    to = (0.0, 0.0, 0.0) if reference_point is None else reference_point
    return _moved(f, pure, point, to)


def _moved(
    force: Sequence[float],
    moment: Sequence[float],
    from_point: npt.ArrayLike,
    to_point: npt.ArrayLike,
) -> FloatArray:
    """(f, τ + (from − to) × f) (6,), in floats."""
    fx, fy, fz = force
    tx, ty, tz = moment
    ax, ay, az = np.asarray(from_point, dtype=float).tolist()
    bx, by, bz = np.asarray(to_point, dtype=float).tolist()
    lx, ly, lz = ax - bx, ay - by, az - bz
    return np.array(
        [
            fx,
            fy,
            fz,
            tx + (ly * fz - lz * fy),
            ty + (lz * fx - lx * fz),
            tz + (lx * fy - ly * fx),
        ]
    )


def zmp_numerator_rows(plane_height: float) -> FloatArray:
    """(2, 6) S with ``S w = (h f_x − τ_y, h f_y + τ_x)`` for a wrench w at the origin.

    The ZMP on the plane z = h is ``S w / f_z`` (module docstring): the support
    areas use this linear-fractional form on whole polyhedra of wrenches.
    """
    h = float(plane_height)
    return np.array([[h, 0.0, 0.0, 0.0, -1.0, 0.0], [0.0, h, 0.0, 1.0, 0.0, 0.0]])


def zmp_of_wrench(
    wrench: npt.ArrayLike,
    plane_height: float = 0.0,
    moment_point: npt.ArrayLike | None = None,
) -> FloatArray:
    """(2,) ZMP [m] on the plane z = ``plane_height`` of one wrench.

    Args:
        wrench: (6,) (f, τ) [N, N·m], the moment at ``moment_point``.
        plane_height: h [m].
        moment_point: (3,) [m]; default: the world origin.

    Raises:
        GeometryError: f_z ≤ 0 (the ZMP is undefined).
    """
    w = np.asarray(wrench, dtype=float)
    if moment_point is not None:
        w = move_moment_point(w, moment_point, np.zeros(3))
    fx, fy, fz, tx, ty, _ = w.tolist()
    if not fz > 0.0:
        raise GeometryError(f"ZMP undefined: vertical force f_z = {fz} N is not > 0")
    return np.array([(plane_height * fx - ty) / fz, (plane_height * fy + tx) / fz])


def total_wrench_at_origin(
    wrenches: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
) -> FloatArray:
    """(6,) sum of ``(point, wrench)`` pairs, each moment at its point, with the
    moment moved to the world origin [N, N·m]."""
    total = np.zeros(6)
    origin = np.zeros(3)
    for point, wrench in wrenches:
        total += move_moment_point(wrench, point, origin)
    return total


def zmp_of_wrenches(
    wrenches: Iterable[tuple[npt.ArrayLike, npt.ArrayLike]],
    plane_height: float = 0.0,
    min_normal_force: float = 0.0,
) -> FloatArray | None:
    """(2,) ZMP [m] on z = ``plane_height`` of the total of ``(point, wrench)`` pairs.

    Each wrench (6,) has its moment at its own point (3,) [m] (e.g. a sole's
    force/torque sensor). None when the total f_z is below ``min_normal_force`` [N]
    or not positive: the robot is (almost) airborne.
    """
    total = total_wrench_at_origin(wrenches)
    if not total[2] >= min_normal_force or not total[2] > 0.0:
        return None
    return zmp_of_wrench(total, plane_height)
