"""The interactive demo end to end: headless Chromium against a real lab.

(Replaces the first smoke test, tests/test_browser.py: its checks — the page
connects, the canvas is not blank, the status shows live data — are here.)

One lab and one browser page for the module (SwiftShader renders a few frames per
second, so every page load costs seconds). Checks: the scene renders; the force
controls and the presets change the forces the JSON API reports; a shift-drag on a
link creates a drag force and plain drag orbits instead; two tabs show the same
simulation; the overlay checkboxes hide and show their scene nodes (the viser
server's node visibility; pixels only for "not blank" — every screenshot costs
10–40 s here). Screenshots go to test-artifacts/; with BALANCE_LAB_SCREENSHOT=1 the
overview also replaces web/screenshot.png (the landing page's picture).
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from server.sim.commands import LoadScenario
from tests.browser import ARTIFACTS, api, chromium_browser, poll, wait_for
from tests.conftest import RunningLab

pytestmark = pytest.mark.browser

BLANK_STD = 4.0
"""A canvas whose pixel standard deviation is below this is one flat colour."""
WEB_SCREENSHOT = Path(__file__).resolve().parents[2] / "web" / "screenshot.png"
VIEWPORT = {"width": 1280, "height": 800}
"""The overview screenshot's size (a projector-like 16:10)."""
SMALL_VIEWPORT = {"width": 800, "height": 520}
"""The other tests run smaller: SwiftShader's cost grows with the pixel count."""
TINY_VIEWPORT = {"width": 480, "height": 320}


def crop(png: bytes, box: dict[str, float]) -> bytes:
    image = Image.open(io.BytesIO(png))
    left, top = int(box["x"]), int(box["y"])
    image = image.crop((left, top, left + int(box["width"]), top + int(box["height"])))
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def grey(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)


@contextmanager
def paused(lab: RunningLab) -> Iterator[dict]:
    """Simulation paused for the block: the page then redraws only on changes, so
    SwiftShader keeps up with the clicks (commands still run while paused)."""
    state = api(lab, "POST", "/api/pause")
    try:
        yield state
    finally:
        api(lab, "POST", "/api/resume")


def settle(page: Any, ms: int = 2500) -> None:
    """Let SwiftShader draw a few frames."""
    page.wait_for_timeout(ms)


def status_value(page: Any, key: str) -> str:
    """The value cell of a row of the status table."""
    return page.evaluate(
        """key => {
            for (const td of document.querySelectorAll('td')) {
                if (td.textContent.trim() === key && td.nextElementSibling)
                    return td.nextElementSibling.textContent.trim();
            }
            return null;
        }""",
        key,
    )


def number_input(page: Any, label: str) -> Any:
    """The number box next to a viser slider or number field, by its label."""
    target = page.locator("label", has_text=label).first.get_attribute("for")
    row = page.locator(f"[id='{target}']").first
    box = row.locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]")
    return box.locator("input:not([type=checkbox])").last


def text_input(page: Any, label: str) -> Any:
    """The text box of a viser text field, by its label."""
    row = page.locator("label", has_text=label).first.locator(
        "xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]"
    )
    return row.locator("input").first


def project(lab: RunningLab, page: Any, point: np.ndarray) -> tuple[float, float]:
    """Page pixel of a world point, with the viewer's camera (pinhole, vertical
    field of view)."""
    client = next(iter(lab.lab.viser.get_clients().values()))
    cam = client.camera
    position = np.asarray(cam.position)
    forward = np.asarray(cam.look_at) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(cam.up_direction))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    d = point - position
    box = page.locator("canvas").first.bounding_box()
    tan = math.tan(cam.fov / 2)
    aspect = box["width"] / box["height"]
    x_ndc = (d @ right) / (d @ forward) / (tan * aspect)
    y_ndc = (d @ up) / (d @ forward) / tan
    return (
        box["x"] + (x_ndc + 1) / 2 * box["width"],
        box["y"] + (1 - y_ndc) / 2 * box["height"],
    )


@pytest.fixture(scope="module")
def page(running_lab: RunningLab) -> Iterator[Any]:
    ARTIFACTS.mkdir(exist_ok=True)
    with chromium_browser() as browser:
        context = browser.new_context(viewport=VIEWPORT)
        page = context.new_page()
        page.goto(running_lab.viser_url, wait_until="domcontentloaded")
        wait_for(running_lab.lab.viser.get_clients, 30, "a viser client")
        page.locator("canvas").first.wait_for(state="visible", timeout=30_000)
        page.get_by_text("STANDING").first.wait_for(timeout=60_000)
        close = page.locator(".mantine-Notification-closeButton")  # "software WebGL"
        if close.count():
            close.first.click(force=True)
        # the scene fades in once the backlog has arrived; wait for the overlays
        page.wait_for_timeout(8000)
        yield page
        context.close()


def test_the_scene_renders_with_overlays(running_lab: RunningLab, page: Any) -> None:
    api(running_lab, "POST", "/api/reset")
    # a load that moves the overlays: the table-push reaction on both hands
    for hand in ("left_hand", "right_hand"):
        api(
            running_lab,
            "POST",
            "/api/forces",
            json={"body": hand, "force": [-40.0, 0.0, 0.0]},
        )
    page.get_by_role("tab", name="Overlays").click(force=True)
    settle(page, 6000)  # running: the CoM moves forward under the load
    png = page.screenshot(timeout=120_000)  # running: the status says STANDING
    (ARTIFACTS / "demo_overview_page.png").write_bytes(png)
    canvas = crop(png, page.locator("canvas").first.bounding_box())
    (ARTIFACTS / "demo_overview.png").write_bytes(canvas)
    if os.environ.get("BALANCE_LAB_SCREENSHOT") == "1":
        WEB_SCREENSHOT.write_bytes(png)
    assert grey(canvas).std() > BLANK_STD, "the 3-D canvas is blank"
    page.set_viewport_size(SMALL_VIEWPORT)
    assert page.get_by_text("GIWC force slice").first.is_visible()  # a legend row
    assert page.get_by_text("sim time").first.is_visible()  # the live status
    view = running_lab.lab.view
    assert view.frames_sent > 0 and view.overlays.rebuilds > 0
    for key in ("com", "support_polygon", "giwc_slice", "external_forces"):
        assert view.overlays.node_visible(key), key
    api(running_lab, "DELETE", "/api/forces")


def test_overlay_checkboxes_hide_and_show_their_nodes(
    running_lab: RunningLab, page: Any
) -> None:
    overlays = running_lab.lab.view.overlays
    with paused(running_lab):
        page.get_by_role("tab", name="Overlays").click(force=True)
        for label, key in (
            ("GIWC force slice", "giwc_slice"),
            ("Floor map", "floor_map"),
        ):
            box = page.get_by_label(label, exact=False).first
            assert box.is_checked() and overlays.node_visible(key), key
            box.dispatch_event("click")
            wait_for(lambda key=key: not overlays.node_visible(key), 15, f"{key} off")
            assert not box.is_checked()
            box.dispatch_event("click")
            wait_for(lambda key=key: overlays.node_visible(key), 15, f"{key} on")
            assert box.is_checked()
        # off by default: the friction pyramids appear when ticked
        box = page.get_by_label("Friction pyramids")
        assert not overlays.node_visible("friction")
        box.dispatch_event("click")
        wait_for(lambda: overlays.node_visible("friction"), 15, "pyramids shown")
        box.dispatch_event("click")
        wait_for(lambda: not overlays.node_visible("friction"), 15, "pyramids hidden")


def test_force_fields_and_presets_drive_the_api_forces(
    running_lab: RunningLab, page: Any
) -> None:
    def forces() -> list[dict]:
        return api(running_lab, "GET", "/api/state")["forces"]

    with paused(running_lab):
        page.get_by_role("tab", name="Controls").click(force=True)
        fx = number_input(page, "Fx [N]")

        def slider_force() -> list[dict]:
            return [f for f in forces() if f["source"] == "gui:right_hand"]

        gui = None
        for _ in range(3):  # a key press a loaded headless Chromium drops: again
            fx.fill("-60", force=True)
            fx.press("Enter")
            gui = poll(slider_force, 5.0)
            if gui:
                break
        assert gui, "the slider force never reached GET /api/state (3 tries)"
        assert len(gui) == 1 and gui[0]["body"] == "right_hand"
        assert gui[0]["force"] == pytest.approx([-60.0, 0.0, 0.0])
        page.get_by_role("button", name="Clear all").click(force=True)
        wait_for(lambda: not forces(), 15, "forces cleared")
        page.get_by_role("button", name="80 N table push").click(force=True)
        preset = wait_for(forces, 15, "the preset forces")
        assert sorted(f["body"] for f in preset) == ["left_hand", "right_hand"]
        assert sum(f["force"][0] for f in preset) == pytest.approx(-80.0)
        page.get_by_role("button", name="Clear all").click(force=True)
        wait_for(lambda: not forces(), 15, "forces cleared")


def test_shift_drag_pushes_and_plain_drag_orbits(
    running_lab: RunningLab, page: Any
) -> None:
    lab = running_lab.lab
    api(running_lab, "POST", "/api/reset")

    def drag_force() -> list[dict]:
        state = api(running_lab, "GET", "/api/state")
        return [f for f in state["forces"] if f["source"] == "drag"]

    # paused: the robot stays put however long SwiftShader takes to draw
    with paused(running_lab):
        # pan the view 0.35 m to the right: the robot moves left on screen, clear
        # of the control panel, which in this small window starts right beside
        # the trunk (a press there lands on the panel, not on the robot)
        cam = next(iter(lab.viser.get_clients().values())).camera
        forward = np.asarray(cam.look_at) - np.asarray(cam.position)
        right = np.cross(forward, np.asarray(cam.up_direction))
        cam.position = np.asarray(cam.position) + 0.35 * right / np.linalg.norm(right)
        settle(page, 1500)  # the pose and the camera reach the page
        links = api(running_lab, "GET", "/api/bodies")["links"]
        # focus the 3-D view (the previous test typed into the panel's fields):
        # a click in the sky, which nothing handles
        box = page.locator("canvas").first.bounding_box()
        page.mouse.click(box["x"] + 15, box["y"] + 15)
        page.keyboard.down("Shift")
        try:
            # aim at a few points of the trunk, each projected afresh (camera and
            # pose): a press SwiftShader misses on a busy machine is tried again
            force = None
            for link, dz in (
                ("torso_2_link", 0.12),
                ("torso_2_link", 0.0),
                ("base_link", 0.0),
                ("torso_2_link", 0.06),
            ):
                snap = lab.sim.snapshot
                point = snap.body_xpos[snap.body_names.index(link)] + [0.0, 0.0, dz]
                x, y = project(running_lab, page, point)
                page.mouse.move(x, y)
                settle(page, 300)
                page.mouse.down()
                for k in range(1, 5):
                    page.mouse.move(x - 20 * k, y)
                found = poll(drag_force, 6.0)
                if found:
                    (force,) = found
                    break
                page.mouse.up()
            if force is None:
                cam = next(iter(lab.viser.get_clients().values())).camera
                page.screenshot(path=str(ARTIFACTS / "demo_drag_missed.png"))
                raise AssertionError(
                    f"no drag force after 4 presses, the last at ({x:.0f}, {y:.0f}); "
                    f"camera {np.round(cam.position, 3)} -> "
                    f"{np.round(cam.look_at, 3)}, fov {cam.fov:.3f}"
                )
            assert force["body"] in links  # the link under the pointer
            assert np.linalg.norm(force["force"]) > 5.0
            settle(page, 1000)
            page.screenshot(path=str(ARTIFACTS / "demo_drag.png"), timeout=120_000)
            page.mouse.up()
        finally:
            page.keyboard.up("Shift")
        wait_for(lambda: not drag_force(), 15, "the drag force removed on release")
        # plain drag: the camera orbits, no force
        client = next(iter(lab.viser.get_clients().values()))
        before = np.array(client.camera.position)
        page.mouse.move(x, y)
        page.mouse.down()
        for k in range(1, 5):
            page.mouse.move(x - 40 * k, y + 5 * k)
        page.mouse.up()
        wait_for(
            lambda: np.linalg.norm(np.array(client.camera.position) - before) > 1e-3,
            15,
            "the camera to orbit",
        )
        assert not drag_force()


def test_two_tabs_see_the_same_simulation(running_lab: RunningLab, page: Any) -> None:
    # both tabs small: SwiftShader draws every tab continuously, and the first
    # one would starve the second while it loads its meshes
    page.set_viewport_size(TINY_VIEWPORT)
    with paused(running_lab) as state:
        expected = f"{state['time']:.2f} s"
        second = page.context.browser.new_page(viewport=TINY_VIEWPORT)
        try:
            second.goto(running_lab.viser_url, wait_until="domcontentloaded")
            for tab in (page, second):
                wait_for(
                    lambda tab=tab: status_value(tab, "sim time") == expected,
                    90,
                    f"sim time {expected} in both tabs",
                )
            # two viewers, each with its own camera (viser counts a viewer once its
            # 3-D view has reported a camera)
            clients = wait_for(
                lambda: (
                    len(running_lab.lab.viser.get_clients()) >= 2
                    and running_lab.lab.viser.get_clients()
                ),
                90,
                "two connected viewers",
            )
            cameras = [c.camera.position for c in clients.values()]
            assert len(cameras) >= 2
        finally:
            second.close()
            page.set_viewport_size(SMALL_VIEWPORT)


def test_landing_page_lists_the_lessons(running_lab: RunningLab, page: Any) -> None:
    from server.scenarios.lessons import all_lessons

    landing = page.context.browser.new_page(viewport={"width": 1000, "height": 800})
    try:
        landing.goto(running_lab.api_url, wait_until="load")
        for lesson in all_lessons():
            assert landing.locator(f"#lesson-{lesson.key}").count() == 1, lesson.key
        href = landing.locator("#view3d").get_attribute("href")
        assert href.endswith(f":{running_lab.config.viser_port}/")
        loaded = landing.evaluate(
            "() => document.querySelector('img.shot').naturalWidth"
        )
        assert loaded > 0, "web/screenshot.png is missing"
    finally:
        landing.close()


# -- scenario picker, contact switches, lecture token (kept last: they change the
# -- lab's scenario and its token) --

TOKEN = "lecture-token-for-tests"


def contacts(lab: RunningLab) -> dict:
    return api(lab, "GET", "/api/contacts")


def button(page: Any, label: str) -> Any:
    return page.get_by_role("button", name=label).first


def choose(page: Any, label: str, option: str) -> None:
    """Pick ``option`` in the viser dropdown labelled ``label`` (a Mantine select)."""
    page.get_by_label(label, exact=True).first.click(force=True)
    page.get_by_role("option", name=option, exact=True).first.click(force=True)


def test_scenario_picker_loads_a_scenario(running_lab: RunningLab, page: Any) -> None:
    page.set_viewport_size(SMALL_VIEWPORT)
    page.get_by_role("tab", name="Controls").click(force=True)
    picker = running_lab.lab.view.panel.scenarios
    # the variant scenario is flagged in the list and in its description
    choose(page, "Scenario", "box_carry_25kg (NOT the real robot)")
    wait_for(
        lambda: "NOT the real robot" in picker.description.content,
        15,
        "the variant's warning under the picker",
    )
    choose(page, "Scenario", "contact_switching")
    wait_for(
        lambda: picker.description.content.startswith("Experiment 4 of the paper"),
        15,
        "contact_switching's description",
    )
    with paused(running_lab):  # fewer frames to draw while the scene is rebuilt
        button(page, "Load scenario").click(force=True)
        wait_for(
            lambda: (
                api(running_lab, "GET", "/api/state")["scenario"] == "contact_switching"
            ),
            60,
            "the API to report the loaded scenario",
        )
    wait_for(
        lambda: status_value(page, "scenario") == "contact_switching",
        30,
        "the status panel to show the new scenario",
    )


def test_contact_switch_button_starts_the_switch(
    running_lab: RunningLab, page: Any
) -> None:
    lab = running_lab.lab
    if lab.sim.snapshot.scenario != "contact_switching":
        lab.sim.run(LoadScenario("contact_switching"), timeout=60.0)
    api(running_lab, "POST", "/api/reset")
    # half speed: 3 s of wall time between the hand touching (t ≈ 2.5 s) and the
    # scenario's own switch (t = 4 s), for a loaded machine
    api(running_lab, "POST", "/api/simulation", json={"realtime_factor": 0.5})
    target = ["left_foot", "right_foot", "right_hand"]
    label = "Switch to left foot + right foot + right hand"
    # the button exists but is disabled while the hand is off the wall
    api(running_lab, "POST", "/api/pause")
    try:
        wall = button(page, "Right hand onto the wall")
        wall.wait_for(timeout=15_000)
        switch = button(page, label)
        wait_for(lambda: switch.count() and switch.is_disabled(), 20, "disabled")
        page.get_by_text("not in contact: right hand", exact=False).first.wait_for(
            timeout=15_000
        )
        wall.click(force=True)  # the scenario's own move (t = 0.5 s) goes there too
    finally:
        api(running_lab, "POST", "/api/resume")
    # the scenario switches by itself at t = 4 s: stop as soon as the hand touches
    wait_for(
        lambda: "right_hand" in contacts(running_lab)["in_contact"],
        60,
        "the right hand on the wall",
    )
    with paused(running_lab) as state:
        assert state["time"] < 4.0, "too slow: the scenario's own switch started"
        assert contacts(running_lab)["switch"] is None
        wait_for(lambda: switch.is_enabled(), 20, f"'{label}' enabled")
        switch.click(force=True)
        started = wait_for(
            lambda: contacts(running_lab)["switch"], 15, "the switch in /api/contacts"
        )
        assert started["target"] == target
        api(running_lab, "POST", "/api/simulation", json={"realtime_factor": 1.0})
    # running again: the controller reports the switch and the status panel its
    # phase and α (the scenario's own switch at t = 4 s is refused: one at a time)
    switching = wait_for(
        lambda: api(running_lab, "GET", "/api/state")["controller"]["switch"],
        20,
        "the switch in GET /api/state",
    )
    assert switching["target"] == target
    wait_for(
        lambda: "α" in (status_value(page, "contact switch") or ""),
        30,
        "switch phase and α in the status panel",
    )
    switch.scroll_into_view_if_needed()  # the buttons and their reasons in view
    page.screenshot(path=str(ARTIFACTS / "demo_contact_switch.png"), timeout=120_000)


@contextmanager
def lecture_token(lab: RunningLab, token: str) -> Iterator[None]:
    """The 3-D view is gated by ``token`` for the block (as with ``--token``)."""
    view = lab.lab.view
    view.set_token(token)
    try:
        yield
    finally:
        view.set_token(lab.lab.config.token)


def test_lecture_token_gates_the_controls(running_lab: RunningLab, page: Any) -> None:
    headers = {"X-Lab-Token": TOKEN}
    api(running_lab, "POST", "/api/resume", headers=headers)
    page.get_by_role("tab", name="Controls").click(force=True)
    with lecture_token(running_lab, TOKEN):
        page.locator("label", has_text="Lecture token").first.wait_for(timeout=20_000)
        field = text_input(page, "Lecture token")
        pause = button(page, "Pause")
        load = button(page, "Load scenario")
        wait_for(lambda: pause.is_disabled() and load.is_disabled(), 20, "locked")
        # the overlays shown are shared too: the teacher's choice
        page.get_by_role("tab", name="Overlays").click(force=True)
        friction = page.get_by_label("Friction pyramids").first
        wait_for(lambda: friction.is_disabled(), 20, "overlay toggles locked")
        page.get_by_role("tab", name="Controls").click(force=True)
        page.get_by_text("Watching only", exact=False).first.wait_for(timeout=10_000)
        field.fill("wrong-token", force=True)
        page.wait_for_timeout(1000)
        assert pause.is_disabled()
        field.fill(TOKEN, force=True)
        wait_for(lambda: pause.is_enabled() and load.is_enabled(), 20, "unlocked")
        pause.click(force=True)
        wait_for(
            lambda: api(running_lab, "GET", "/api/state")["status"] == "paused",
            15,
            "the unlocked Pause button to pause the simulation",
        )
        api(running_lab, "POST", "/api/resume", headers=headers)
    # without a token again, everyone may use the controls
    wait_for(lambda: pause.is_enabled(), 20, "the controls open without a token")
    wait_for(
        lambda: page.locator("label", has_text="Lecture token").count() == 0,
        20,
        "the token field removed",
    )


def curve_pixels(png: bytes) -> int:
    """Strongly coloured pixels of ``png`` (a plot's axes, grid and text are grey;
    its series are the palette's saturated colours)."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    return int(((rgb.max(axis=2) - rgb.min(axis=2)) > 80).sum())


def test_every_plot_draws_its_curve(running_lab: RunningLab, page: Any) -> None:
    """The Plots tab once drew axes and legends but no curves (stale scales):
    each plot's canvas must show its series, also after a reset sends time back
    to zero."""
    force = {"body": "right_hand", "force": [-20, 0, 0]}
    api(running_lab, "POST", "/api/forces", json=force)
    try:
        page.get_by_role("tab", name="Plots").click(force=True)
        settle(page, 6000)  # a few seconds of samples
        api(running_lab, "POST", "/api/reset")
        api(running_lab, "POST", "/api/forces", json=force)
        settle(page, 6000)
        canvases = page.locator(".uplot canvas")
        wait_for(lambda: canvases.count() >= 4, 30, "the plots' canvases")
        counts = []
        with paused(running_lab):  # the ranges stop moving: no plot is redrawn
            settle(page, 3000)
            for k in range(canvases.count()):
                png = canvases.nth(k).screenshot(timeout=60_000)  # scrolls into view
                (ARTIFACTS / f"demo_plot_{k}.png").write_bytes(png)
                counts.append(curve_pixels(png))
        assert min(counts) > 50, f"a plot shows no curve (coloured pixels: {counts})"
    finally:
        api(running_lab, "DELETE", "/api/forces")
