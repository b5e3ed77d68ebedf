"""Wrench algebra and the ZMP against their definitions written plainly."""

from __future__ import annotations

import numpy as np
import pytest

from server.core.errors import GeometryError
from server.stability import contact_model, support_areas
from server.stability.wrenches import (
    move_moment_point,
    wrench_of_force_at_point,
    zmp_numerator_rows,
    zmp_of_wrench,
    zmp_of_wrenches,
)


@pytest.mark.parametrize("seed", range(20))
def test_moving_the_moment_point_is_the_cross_product(seed: int) -> None:
    rng = np.random.default_rng(seed)
    w, a, b = rng.normal(size=6) * 100, rng.normal(size=3), rng.normal(size=3)
    moved = move_moment_point(w, a, b)
    expected = np.concatenate([w[:3], w[3:] + np.cross(a - b, w[:3])])
    assert np.array_equal(moved, expected)  # the same operations: the same bits
    assert np.allclose(move_moment_point(moved, b, a), w, rtol=1e-12, atol=1e-9)
    f, t = rng.normal(size=3), rng.normal(size=3)
    at_b = wrench_of_force_at_point(a, f, t, reference_point=b)
    assert np.allclose(at_b, np.concatenate([f, t + np.cross(a - b, f)]))


def test_the_zmp_is_where_the_moment_has_no_horizontal_part() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        w = np.concatenate([rng.normal(size=2) * 50, [800.0], rng.normal(size=3) * 30])
        h = float(rng.uniform(-0.1, 0.3))
        p = zmp_of_wrench(w, h)
        about_p = move_moment_point(w, np.zeros(3), [p[0], p[1], h])
        assert np.abs(about_p[3:5]).max() < 1e-9
        assert np.allclose(zmp_numerator_rows(h) @ w / w[2], p, rtol=0, atol=1e-12)
        point = rng.normal(size=3)
        at_point = move_moment_point(w, np.zeros(3), point)
        assert np.allclose(zmp_of_wrench(at_point, h, moment_point=point), p)
    with pytest.raises(GeometryError, match="f_z"):
        zmp_of_wrench([0.0, 0.0, -1.0, 0.0, 0.0, 0.0])


def test_zmp_of_sole_wrenches() -> None:
    """Two soles on the floor, each wrench at its sole (as the F/T sensors give it):
    x = Σ(p_x f_z − τ_y − p_z f_x) / Σ f_z, y = Σ(p_y f_z + τ_x − p_z f_y) / Σ f_z."""
    soles = [
        (np.array([0.02, 0.09, 0.001]), np.array([5.0, 1.0, 400.0, 3.0, -4.0, 0.5])),
        (np.array([-0.01, -0.09, 0.0]), np.array([-2.0, 0.5, 480.0, -1.0, 2.0, 0.0])),
    ]
    fz = sum(w[2] for _, w in soles)
    x = sum(p[0] * w[2] - w[4] - p[2] * w[0] for p, w in soles) / fz
    y = sum(p[1] * w[2] + w[3] - p[2] * w[1] for p, w in soles) / fz
    assert np.allclose(zmp_of_wrenches(soles), [x, y], rtol=0, atol=1e-12)
    assert zmp_of_wrenches(soles, min_normal_force=1000.0) is None
    assert zmp_of_wrenches([]) is None


def test_the_old_homes_re_export_the_same_functions() -> None:
    assert contact_model.move_moment_point is move_moment_point
    assert support_areas.zmp_of_wrench is zmp_of_wrench
