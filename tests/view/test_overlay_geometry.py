"""Overlay geometry without a browser or a simulation: pure functions, checked by
hand computations (ZMP of point forces = centre of pressure, CoP shift −τ_y/f_z),
the potential's eq. (12) wrench and geometric identities (shoelace areas, clipped
polygons inside their box); hypothesis property tests where a formula must hold
for any input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.scenarios.lessons import CONCEPTS
from server.stability.balance_potential import BalancePotential, InteractionWrench
from server.stability.contact_model import Contact
from server.stability.giwc import compute_giwc
from server.stability.wrenches import zmp_of_wrenches
from server.view.overlays.geometry import (
    COLOURS,
    LEVEL_RESOLUTION,
    MIN_ZMP_NORMAL_FORCE,
    arrow_segments,
    clip_polygon_to_box,
    friction_pyramid_segments,
    level_set_segments,
    loop_segments,
    margin_colour,
    point_in_body,
    point_in_world,
    polygon_fan,
    quat_wxyz_to_matrix,
    segments_in_box,
    slice_moment_at_com,
    wrench_at_origin,
)
from server.view.overlays.giwc_slice import SLICE_CLIP, SLICE_NEWTONS_PER_METRE

TOL = {
    # exact formulas evaluated in double precision on O(1) numbers
    "exact": 1e-9,
    # level-set vertices are linear interpolations on the grid: each lies within
    # one grid step of the true level set (distance ≈ |H − level| / |∇H|)
    "level_m": LEVEL_RESOLUTION,
}

finite = st.floats(-2.0, 2.0, allow_nan=False)
positive = st.floats(20.0, 800.0, allow_nan=False)


def zmp(pairs: list, height: float) -> np.ndarray | None:
    """The one ZMP (server/stability/wrenches.py) with the view's threshold."""
    return zmp_of_wrenches(pairs, height, MIN_ZMP_NORMAL_FORCE)


def foot(name: str, x: float, y: float) -> Contact:
    return Contact(
        name,
        np.array([x, y, 0.0]),
        np.eye(3),
        half_extents=(0.105, 0.065),
        friction=0.7,
        min_normal_force=50.0,
    )


# --- wrenches and the ZMP ------------------------------------------------------------


def test_wrench_at_origin_adds_the_lever_moment() -> None:
    w = wrench_at_origin([1.0, 2.0, 3.0], [0.0, 0.0, 10.0, 1.0, 0.0, 0.0])
    # p × f = (2·10 − 3·0, 3·0 − 1·10, 0) = (20, −10, 0)
    np.testing.assert_allclose(w, [0, 0, 10, 21, -10, 0], atol=TOL["exact"])


def test_zmp_of_a_foot_with_a_moment_shifts_by_minus_tau_y_over_fz() -> None:
    # force (fx, 0, fz) and moment τ_y at a sole at (px, py, 0): ZMP_x = px − τ_y/fz
    p = np.array([0.1, -0.2, 0.0])
    wrench = np.array([15.0, 0.0, 400.0, 0.0, 8.0, 0.0])
    out = zmp([(p, wrench)], 0.0)
    assert out is not None
    np.testing.assert_allclose(out, [0.1 - 8.0 / 400.0, -0.2], atol=TOL["exact"])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(finite, finite, positive, finite, finite), min_size=1, max_size=4
    ),
    st.floats(-0.5, 0.5),
)
def test_zmp_of_point_forces_is_their_centre_of_pressure(
    forces: list[tuple[float, float, float, float, float]], height: float
) -> None:
    # point forces applied on the plane z = h: ZMP = Σ f_z p / Σ f_z, whatever the
    # tangential parts (they have no horizontal moment about points of the plane)
    pairs = [
        (np.array([x, y, height]), np.array([fx, fy, fz, 0.0, 0.0, 0.0]))
        for x, y, fz, fx, fy in forces
    ]
    weights = np.array([fz for _, _, fz, _, _ in forces])
    points = np.array([[x, y] for x, y, *_ in forces])
    expected = weights @ points / weights.sum()
    out = zmp(pairs, height)
    assert out is not None
    np.testing.assert_allclose(out, expected, atol=TOL["exact"])


def test_zmp_is_undefined_without_normal_force() -> None:
    assert zmp([(np.zeros(3), np.array([10.0, 0, 5.0, 0, 0, 0]))], 0.0) is None
    assert zmp([], 0.0) is None


# --- frames --------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    st.lists(finite, min_size=4, max_size=4), st.lists(finite, min_size=6, max_size=6)
)
def test_body_frame_round_trip(quat: list[float], points: list[float]) -> None:
    q = np.array(quat) + np.array([3.0, 0, 0, 0])  # away from zero
    q /= np.linalg.norm(q)
    rot = quat_wxyz_to_matrix(q)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=TOL["exact"])
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=TOL["exact"])
    body, local = np.array(points[:3]), np.array(points[3:])
    world = point_in_world(body, q, local)
    np.testing.assert_allclose(point_in_body(body, q, world), local, atol=1e-9)


# --- arrows and polygons ---------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(finite, finite, finite), min_size=1, max_size=5),
    st.floats(100.0, 4000.0),
)
def test_arrows_are_force_over_scale_long(
    forces: list[tuple[float, float, float]], scale: float
) -> None:
    f = 300.0 * np.array(forces)
    origins = np.arange(3 * len(f), dtype=float).reshape(-1, 3)
    segs = arrow_segments(origins, f, scale, min_length=0.0)
    assert segs.shape == (len(f), 2, 3)
    np.testing.assert_allclose(segs[:, 0], origins)
    np.testing.assert_allclose(segs[:, 1] - segs[:, 0], f / scale, atol=TOL["exact"])


def test_short_arrows_are_dropped_and_bad_scales_refused() -> None:
    segs = arrow_segments([[0, 0, 0], [1, 0, 0]], [[1.0, 0, 0], [500.0, 0, 0]], 1000.0)
    assert len(segs) == 1 and segs[0, 1, 0] == pytest.approx(1.5)
    with pytest.raises(ValueError, match="newtons_per_metre"):
        arrow_segments([[0, 0, 0]], [[1, 0, 0]], 0.0)


def shoelace(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def test_loop_and_fan_of_a_polygon() -> None:
    poly = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.5, 1.5]])
    segs = loop_segments(poly, z=0.01)
    assert segs.shape == (4, 2, 3)
    np.testing.assert_allclose(segs[-1, 1], segs[0, 0])  # closed
    vertices, faces = polygon_fan(poly)
    area = sum(
        0.5 * abs(np.cross(vertices[b] - vertices[a], vertices[c] - vertices[a])[2])
        for a, b, c in faces
    )
    assert area == pytest.approx(shoelace(poly), abs=TOL["exact"])


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(finite, finite), min_size=3, max_size=10),
    st.tuples(finite, finite),
    st.floats(0.05, 1.5),
)
def test_clipped_polygons_stay_in_their_box(
    points: list[tuple[float, float]], centre: tuple[float, float], half: float
) -> None:
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(np.array(points))
    except QhullError:
        return
    poly = np.array(points)[hull.vertices]
    clipped = clip_polygon_to_box(poly, centre, half)
    if len(clipped):
        assert np.all(np.abs(clipped - centre) <= half + 1e-9)
        assert shoelace(clipped) <= shoelace(poly) + 1e-9
    if np.all(np.abs(poly - centre) <= half):
        assert shoelace(clipped) == pytest.approx(shoelace(poly), abs=1e-9)


def test_clipping_a_square_by_a_smaller_box() -> None:
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    clipped = clip_polygon_to_box(square, (0.0, 0.0), 0.5)
    assert shoelace(clipped) == pytest.approx(1.0)
    segs = np.array([[[0, 0, 0], [0.2, 0, 0]], [[0, 0, 0], [0.9, 0, 0]]], float)
    assert len(segments_in_box(segs, (0, 0), 0.5)) == 1


def test_friction_pyramid_edges_have_slope_mu() -> None:
    contact = foot("left_foot", 0.3, 0.1)
    segs = friction_pyramid_segments(contact, height=0.2)
    assert segs.shape == (8, 2, 3)
    for start, tip in segs[:4]:
        np.testing.assert_allclose(start, contact.position)
        d = tip - start
        assert abs(d[0]) / d[2] == pytest.approx(contact.friction)
        assert abs(d[1]) / d[2] == pytest.approx(contact.friction)


def test_margin_colours() -> None:
    assert margin_colour(-1.0) == COLOURS["bad"]
    assert margin_colour(math.inf) == COLOURS["bad"]
    assert margin_colour(0.8) == COLOURS["good"]
    assert margin_colour(0.2) not in (COLOURS["good"], COLOURS["bad"])


# --- potential overlays -----------------------------------------------------------


@pytest.fixture(scope="module")
def two_feet() -> BalancePotential:
    giwc = compute_giwc([foot("left_foot", 0.0, 0.09), foot("right_foot", 0.0, -0.09)])
    push = InteractionWrench((0.4, -0.2, 1.0), (-60.0, 10.0, 0.0))
    return BalancePotential(giwc, 90.0, [push])


def test_level_sets_lie_on_their_level(two_feet: BalancePotential) -> None:
    optimum = two_feet.argmin()
    assert optimum.feasible
    levels = [1.2 * optimum.potential, 2.0 * optimum.potential]
    per_level = level_set_segments(two_feet, optimum.com_xy, levels)
    for level, segs in zip(levels, per_level, strict=True):
        assert len(segs) > 10
        for p in segs.reshape(-1, 3)[::7]:
            h, grad, feasible = two_feet.evaluate(p[:2])
            assert feasible
            distance = abs(h - level) / np.linalg.norm(grad)
            assert distance < TOL["level_m"]


def test_slice_moment_is_the_moment_of_eq_12_about_the_com(
    two_feet: BalancePotential,
) -> None:
    com = np.array([0.03, -0.01, 0.88])
    w_bal = two_feet.balancing_wrench(com[:2])  # at the origin
    expected = w_bal[3:] - np.cross(com, w_bal[:3])  # moved to the CoM
    moment = slice_moment_at_com(two_feet.interaction_wrench_at_origin, com)
    np.testing.assert_allclose(moment, expected, atol=TOL["exact"] * 1e3)


def test_slice_scale_in_the_lesson_matches_the_drawing() -> None:
    text = next(c.text for c in CONCEPTS if c.key == "giwc_slice")
    assert f"1 m = {SLICE_NEWTONS_PER_METRE:.0f} N" in text
    assert f"{SLICE_CLIP:.0f} N" in text


# --- against a real simulation -----------------------------------------------------
