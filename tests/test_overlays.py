"""Overlay geometry, drag spring, plots and lessons — without a browser.

Oracles: hand computations (ZMP of point forces = centre of pressure, CoP shift
−τ_y/f_z), the controller's own internal quantities on a real simulation (its
interaction wrench, MuJoCo's site positions), the potential's eq. (12) wrench, and
geometric identities (shoelace areas, clipped polygons inside their box).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import viser
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from server import external_forces
from server.balance_potential import BalancePotential, InteractionWrench
from server.contact_model import Contact
from server.drag_push import spring_force
from server.giwc import compute_giwc
from server.giwc_slice_overlay import SLICE_CLIP, SLICE_NEWTONS_PER_METRE
from server.lessons import CONCEPTS, EXERCISES, exercise_for, markdown_to_html
from server.live_plots import RollingSeries
from server.model_loading import RobotModels
from server.overlay_frame import SiteTable, Stance, derive_frame
from server.overlay_geometry import (
    COLOURS,
    LEVEL_RESOLUTION,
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
    zmp,
)
from server.overlays import SPECS, Overlays
from server.pose_streaming import PoseWriter, quat_multiply, relative_poses
from server.scene_tree import scene_tree
from server.simulation import Simulation

TOL = {
    # exact formulas evaluated in double precision on O(1) numbers
    "exact": 1e-9,
    # controller vs view: the same frames through Pinocchio vs MuJoCo (≤ 1e-9 in
    # test_model_agreement) times lever arms ≤ 1 m and forces ≤ 1e3 N
    "model_wrench": 1e-5,
    # quiet standing: commanded and measured ZMP differ by the feet's dynamics
    "zmp_standing_m": 0.02,
    # level-set vertices are linear interpolations on the grid: each lies within
    # one grid step of the true level set (distance ≈ |H − level| / |∇H|)
    "level_m": LEVEL_RESOLUTION,
}
SCENARIOS = (
    "standing",
    "box_carry",
    "box_carry_25kg",
    "table_push",
    "foot_push",
    "contact_switching",
)

finite = st.floats(-2.0, 2.0, allow_nan=False)
positive = st.floats(20.0, 800.0, allow_nan=False)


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


@pytest.fixture(scope="module")
def standing(models: RobotModels) -> Simulation:
    sim = Simulation(models)
    sim.add_force("right_hand", [-40.0, 10.0, -20.0])
    sim.step(1500)
    return sim


def test_sites_match_mujoco(standing: Simulation) -> None:
    sites = SiteTable.from_model(standing.model, external_forces.BODY_ALIASES)
    snap = standing.snapshot
    for i in range(standing.model.nsite):
        name = standing.model.site(i).name
        np.testing.assert_allclose(
            sites.site_position(snap, name), standing.data.site_xpos[i], atol=1e-9
        )


def test_frame_agrees_with_the_controller(standing: Simulation) -> None:
    ctrl = standing.balance_controller
    sites = SiteTable.from_model(standing.model, external_forces.BODY_ALIASES)
    stance = Stance.from_contacts(tuple(ctrl.contacts), ctrl.potential.giwc, ctrl.mass)
    snap = standing.snapshot
    frame = derive_frame(snap, sites, stance, ctrl.k_b)
    # the interaction wrench rebuilt from the snapshot = the controller's own
    np.testing.assert_allclose(
        frame.w_int_at_origin,
        ctrl.potential.interaction_wrench_at_origin,
        atol=TOL["model_wrench"],
    )
    assert frame.potential == pytest.approx(snap.controller["potential"], rel=1e-6)
    assert frame.margin == pytest.approx(snap.controller["margin"], rel=1e-6)
    # the commanded ZMP by hand from the QP's two foot wrenches
    pairs = [
        (c.position, np.asarray(snap.controller["contact_wrenches"][c.name]))
        for c in ctrl.contacts
    ]
    total = sum(wrench_at_origin(p, w) for p, w in pairs)
    by_hand = np.array([-total[4], total[3]]) / total[2]
    np.testing.assert_allclose(frame.zmp_commanded, by_hand, atol=1e-6)
    assert frame.zmp_measured is not None
    assert (
        np.linalg.norm(frame.zmp_commanded - frame.zmp_measured) < TOL["zmp_standing_m"]
    )
    # the external force is drawn at the hand, with the force applied
    (point, force, source) = frame.external[0]
    np.testing.assert_allclose(force, [-40.0, 10.0, -20.0])
    assert source == "api"
    hand = standing.model.body(external_forces.BODY_ALIASES["right_hand"]).id
    np.testing.assert_allclose(point, standing.data.xpos[hand], atol=1e-9)


def test_overlay_toggles_hide_their_nodes(standing: Simulation) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        overlays = Overlays(server)
        ctrl = standing.balance_controller
        overlays.set_stance(tuple(ctrl.contacts), ctrl.potential.giwc, ctrl.mass)
        sites = SiteTable.from_model(standing.model, external_forces.BODY_ALIASES)
        frame = derive_frame(standing.snapshot, sites, overlays.stance, ctrl.k_b)
        overlays.update(frame)
        for spec in SPECS:
            assert overlays.node_visible(spec.key) == spec.visible, spec.key
        for spec in SPECS:
            overlays.set_visible(spec.key, not spec.visible)
        overlays.update(frame)
        for spec in SPECS:
            assert overlays.node_visible(spec.key) != spec.visible, spec.key
        with pytest.raises(KeyError, match="valid"):
            overlays.set_visible("nonsense", True)
    finally:
        server.stop()


def test_pose_writer_keeps_the_handle_state() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        handle = server.scene.add_box("/box", dimensions=(0.1, 0.1, 0.1))
        writer = PoseWriter()
        assert writer.fast, "viser internals changed: update PoseWriter"
        writer.write(handle, np.array([1.0, 2.0, 3.0]), np.array([0.0, 1.0, 0.0, 0.0]))
        np.testing.assert_allclose(handle.position, [1, 2, 3])
        np.testing.assert_allclose(handle.wxyz, [0, 1, 0, 0])
        writer.write(handle, None, np.array([1.0, 0.0, 0.0, 0.0]))  # orientation only
        np.testing.assert_allclose(handle.position, [1, 2, 3])
        np.testing.assert_allclose(handle.wxyz, [1, 0, 0, 0])
    finally:
        server.stop()


# --- drag spring, plots, lessons ----------------------------------------------------


def test_spring_force_and_its_cap() -> None:
    f = spring_force([0.1, 0, 0], [0, 0, 0], [0.0, 0.2, 0], 1000.0, 50.0, 500.0)
    np.testing.assert_allclose(f, [100.0, -10.0, 0.0])
    capped = spring_force([2.0, 0, 0], [0, 0, 0], [0, 0, 0], 1000.0, 50.0, 500.0)
    np.testing.assert_allclose(capped, [500.0, 0, 0])


def test_rolling_series_keeps_the_window_and_restarts_on_reset() -> None:
    series = RollingSeries(("a",), window=1.0)
    for i in range(30):
        series.append(0.1 * i, {"a": float(i) if i != 25 else math.nan})
    t, a = series.arrays()
    assert 0.9 - 1e-9 <= t[-1] - t[0] <= 1.0 + 1e-9
    assert np.all(np.isfinite(a)) and a[np.isclose(t, 2.5)][0] == 24.0
    version = series.version
    series.append(t[-1], {"a": 5.0})  # paused: same time, no new sample
    assert series.version == version and len(series.arrays()[0]) == len(t)
    series.append(0.0, {"a": 1.0})  # time went back: a reset
    assert len(series.arrays()[0]) == 1


def test_every_scenario_has_an_exercise_and_lessons_render() -> None:
    for name in SCENARIOS:
        lesson = exercise_for(name)
        assert lesson is not None and lesson.text.strip(), name
    assert {e.key for e in EXERCISES} == set(SCENARIOS)
    html = markdown_to_html("Intro **bold** `code`\n\n1. one\n   more\n2. two\n- a")
    assert "<strong>bold</strong>" in html and "<code>code</code>" in html
    assert "<ol><li>one more</li><li>two</li></ol>" in html and "<ul><li>a</li>" in html
    assert exercise_for("nonsense") is None


# --- the 3-D view's kinematic tree ----------------------------------------------------


def test_scene_tree_recomposes_the_mujoco_poses(standing: Simulation) -> None:
    model, data = standing.model, standing.data
    root = model.body(standing.models.config.base_link).id
    nodes = scene_tree(model, root)
    bodies = np.array([n.body_id for n in nodes])
    parents = np.array([n.parent_id for n in nodes])
    rel_p, rel_q = relative_poses(data.xpos, data.xquat, bodies, parents)
    world_p = {0: np.zeros(3)}
    world_q = {0: np.array([1.0, 0.0, 0.0, 0.0])}
    for node, p, q in zip(nodes, rel_p, rel_q, strict=True):
        # what viser does: compose each node's pose with its parent's
        parent_rot = quat_wxyz_to_matrix(world_q[node.parent_id])
        world_p[node.body_id] = world_p[node.parent_id] + parent_rot @ p
        world_q[node.body_id] = quat_multiply(world_q[node.parent_id][None], q[None])[0]
        assert node.name.startswith("/robot/" if node.in_robot else "/objects/")
        np.testing.assert_allclose(
            world_p[node.body_id], data.xpos[node.body_id], atol=1e-9
        )
        sign = np.sign(world_q[node.body_id] @ data.xquat[node.body_id])
        np.testing.assert_allclose(
            sign * world_q[node.body_id], data.xquat[node.body_id], atol=1e-9
        )


def test_welded_links_are_merged_into_their_moving_parent(standing: Simulation) -> None:
    model, data = standing.model, standing.data
    root = model.body(standing.models.config.base_link).id
    nodes = {n.link: n for n in scene_tree(model, root)}
    assert "gripper_left_base_link" not in nodes  # welded to the wrist
    node = nodes["arm_left_7_link"]
    rot = quat_wxyz_to_matrix(data.xquat[node.body_id])
    drawn = data.xpos[node.body_id] + node.vertices @ rot.T
    # every visual mesh vertex of the wrist and of the gripper bodies welded to it
    expected = []
    for g in range(model.ngeom):
        body = model.geom_bodyid[g]
        name = model.body(body).name
        if model.geom_group[g] != 1 or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        if name != "arm_left_7_link" and not (
            name.startswith(("gripper_left", "wrist_left"))
            and model.body_jntnum[body] == 0
        ):
            continue
        mesh = model.geom_dataid[g]
        verts = model.mesh_vert[
            model.mesh_vertadr[mesh] : model.mesh_vertadr[mesh]
            + model.mesh_vertnum[mesh]
        ]
        expected.append(data.geom_xpos[g] + verts @ data.geom_xmat[g].reshape(3, 3).T)
    expected = np.concatenate(expected)
    # each mesh vertex MuJoCo places is drawn there (primitive geoms come on top)
    distance, _ = cKDTree(drawn).query(expected)
    assert distance.max() < 1e-6
    assert len(drawn) >= len(expected)


def test_rebind_rebuilds_the_bodies_and_keeps_the_gui(models: RobotModels) -> None:
    from server.model_loading import SceneObject, load_models
    from server.viser_scene import SceneView

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        first = Simulation(models)
        view = SceneView(server, first)
        panel = view.panel
        robot_nodes = len(view._handles)
        view.push_frame()
        view.update_overlays()
        box = SceneObject("crate", (0.3, 0.3, 0.3), (0.8, 0.4, 0.15), mass=2.0)
        second = Simulation(load_models("talos", objects=[box]))
        view.rebind(second)
        assert view.sim is second and view.panel is panel
        assert len(view._handles) == robot_nodes + 1  # the crate
        crate = [n for n in view._nodes if n.link == "crate"]
        assert crate and crate[0].name.startswith("/objects/")
        view.push_frame()
        frame = view.update_overlays()
        assert frame is not None and view.overlays.stance is not None
        view.rebind(second)  # already shown: nothing to do
        assert len(view._handles) == robot_nodes + 1
    finally:
        server.stop()


def test_infinite_h_is_drawn_above_the_finite_values() -> None:
    from server.live_plots import H_INF_RATIO, _infinite_drawn_high, _label

    h = np.array([0.04, math.inf, 0.05])
    candidate = np.array([0.4, 0.5, math.inf])
    drawn_h, drawn_c = _infinite_drawn_high([h, candidate])
    assert drawn_h[1] == drawn_c[2] == pytest.approx(H_INF_RATIO * 0.5)
    np.testing.assert_allclose(drawn_h[[0, 2]], [0.04, 0.05])
    assert _label("left_foot+right_hand") == "H LF+RH"
