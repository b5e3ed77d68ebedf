"""The overlays on a real simulation, the scene tree, pose streaming, drag spring,
plots and lessons — without a browser.

Oracles: the controller's own internal quantities on a real simulation (its
interaction wrench, MuJoCo's site positions), MuJoCo's body poses recomposed from
the scene tree, viser's own handle state. The pure geometry is in
tests/test_overlay_geometry.py.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import viser
from scipy.spatial import cKDTree

from server.robot.model_loading import RobotModels
from server.scenarios.lessons import EXERCISES, exercise_for, markdown_to_html
from server.sim.loop import Simulation
from server.sim.scene_geometry import scene_tree
from server.view.drag_push import spring_force
from server.view.live_plots import RollingSeries
from server.view.overlays.frame import Frame, SiteTable, Stance, derive_frame
from server.view.overlays.geometry import (
    quat_wxyz_to_matrix,
    wrench_at_origin,
)
from server.view.overlays.toggles import SPECS, Overlays
from server.view.panel.status_text import combined_margin, margin_bar_html
from server.view.pose_streaming import PoseWriter, quat_multiply, relative_poses

TOL = {
    # controller vs view: the same frames through Pinocchio vs MuJoCo (≤ 1e-9 in
    # test_model_agreement) times lever arms ≤ 1 m and forces ≤ 1e3 N
    "model_wrench": 1e-5,
    # quiet standing: commanded and measured ZMP differ by the feet's dynamics
    "zmp_standing_m": 0.02,
}
SCENARIOS = (
    "standing",
    "box_carry",
    "box_carry_25kg",
    "table_push",
    "foot_push",
    "contact_switching",
)


@pytest.fixture(scope="module")
def standing(models: RobotModels) -> Simulation:
    sim = Simulation(models)
    sim.add_force("right_hand", [-40.0, 10.0, -20.0])
    sim.step(1500)
    return sim


def test_sites_match_mujoco(standing: Simulation) -> None:
    sites = SiteTable.from_description(standing.scene_description)
    snap = standing.snapshot
    for i in range(standing.model.nsite):
        name = standing.model.site(i).name
        np.testing.assert_allclose(
            sites.site_position(snap, name), standing.data.site_xpos[i], atol=1e-9
        )


def frame_of(sim: Simulation) -> Frame:
    """The view's frame of ``sim``'s snapshot, on the controller's own stance."""
    ctrl = sim.balance_controller
    sites = SiteTable.from_description(sim.scene_description)
    stance = Stance.from_contacts(tuple(ctrl.contacts), ctrl.potential.giwc, ctrl.mass)
    return derive_frame(sim.snapshot, sites, stance, ctrl.k_b)


def assert_the_controllers_interaction(frame: Frame, sim: Simulation) -> None:
    """The interaction wrench rebuilt from the snapshot = the controller's own."""
    np.testing.assert_allclose(
        frame.w_int_at_origin,
        sim.balance_controller.potential.interaction_wrench_at_origin,
        atol=TOL["model_wrench"],
    )


def test_frame_agrees_with_the_controller(standing: Simulation) -> None:
    ctrl = standing.balance_controller
    snap = standing.snapshot
    frame = frame_of(standing)
    assert_the_controllers_interaction(frame, standing)
    assert frame.potential == pytest.approx(snap.controller.potential, rel=1e-6)
    assert frame.margin == pytest.approx(snap.controller.margin, rel=1e-6)
    # the commanded ZMP by hand from the QP's two foot wrenches
    pairs = [
        (c.position, np.asarray(snap.controller.contact_wrenches[c.name]))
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
    hand = standing.model.body(standing.scene.body_aliases["right_hand"]).id
    np.testing.assert_allclose(point, standing.data.xpos[hand], atol=1e-9)


def test_frame_agrees_with_the_controller_while_an_arm_gives_way(
    models: RobotModels,
) -> None:
    """−100 N on the right hand at once: the arm saturates and its spring yields,
    so its commanded F_int no longer carries the pull; the balancing law counts
    the F/T reading instead. The view's margin (the status bar's) must be the
    controller's, not the −200 N of the commanded wrenches alone, which read "none:
    it can tip over (0 N to spare)" while the robot stood."""
    sim = Simulation(models)
    sim.load_scenario("standing")
    sim.step(500)
    sim.add_force("right_hand", [-100.0, 0.0, 0.0])
    sim.step(8000)
    snap = sim.snapshot
    assert snap.status == "standing"
    law = snap.controller.law_interaction_wrenches
    assert law is not None and snap.controller.interaction_wrenches is not None
    # the arm gave way: what the law counts differs from −F_cmd by the pull
    gap = np.subtract(
        law["right_hand"], snap.controller.interaction_wrenches["right_hand"]
    )
    assert gap[0] < -50.0
    frame = frame_of(sim)
    assert_the_controllers_interaction(frame, sim)
    assert frame.margin == pytest.approx(snap.controller.margin, rel=1e-6)
    assert frame.margin > 0
    # what the student reads: newtons to spare, and where to look
    margin, ratio = combined_margin(frame.margin, frame.margin_ratio, snap.health)
    assert margin is not None and margin >= 1.0
    words = margin_bar_html(margin, ratio, fallen=False)
    assert "tip over" not in words and f"({margin:.0f} N to spare)" in words


def test_overlay_toggles_hide_their_nodes(standing: Simulation) -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        overlays = Overlays(server)
        ctrl = standing.balance_controller
        overlays.set_stance(tuple(ctrl.contacts), ctrl.potential.giwc, ctrl.mass)
        sites = SiteTable.from_description(standing.scene_description)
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
    from server.view.scene_view import SceneView

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        first = Simulation(models)
        view = SceneView(server, first)
        panel = view.panel
        robot_nodes = len(view.body_nodes)
        view.push_frame()
        view.update_overlays()
        first.load_scenario("table_push")  # a new scene: the robot and a table
        view.rebind()
        assert view.sim is first and view.panel is panel
        assert len(view.body_nodes) == robot_nodes + 1  # the table
        table = [n for n in view.body_nodes if n.link == "table"]
        assert table and table[0].name.startswith("/objects/")
        view.push_frame()
        frame = view.update_overlays()
        assert frame is not None and view.overlays.stance is not None
        view.rebind()  # already shown: nothing to do
        assert len(view.body_nodes) == robot_nodes + 1
    finally:
        server.stop()


def test_infinite_h_is_drawn_above_the_finite_values() -> None:
    from server.view.live_plots import H_INF_RATIO, _infinite_drawn_high, _label

    h = np.array([0.04, math.inf, 0.05])
    candidate = np.array([0.4, 0.5, math.inf])
    drawn_h, drawn_c = _infinite_drawn_high([h, candidate])
    assert drawn_h[1] == drawn_c[2] == pytest.approx(H_INF_RATIO * 0.5)
    np.testing.assert_allclose(drawn_h[[0, 2]], [0.04, 0.05])
    assert _label("left_foot+right_hand") == "H LF+RH"


def test_the_stream_rate_keeps_the_viewer_frame_budget() -> None:
    """Up to 8 viewers get 30 Hz; beyond, viewers × rate stays within the budget,
    never below the floor rate, and the rate never rises with more viewers."""
    from server.view.scene_view import (
        MIN_STREAM_HZ,
        STREAM_HZ,
        VIEWER_FRAME_BUDGET,
        stream_rate,
    )

    rates = [stream_rate(n) for n in range(0, 41)]
    assert rates[0] == rates[1] == rates[8] == STREAM_HZ
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))  # monotone
    for n, rate in enumerate(rates[1:], start=1):
        assert MIN_STREAM_HZ <= rate <= STREAM_HZ
        assert n * rate <= VIEWER_FRAME_BUDGET + 1e-9 or rate == MIN_STREAM_HZ
