"""Every tab of the panel in every scenario at 1024×768, looked at as the audience
does: a real lab process, a real Chromium, screenshots kept as test artifacts.

One lab (``python -m server``) and one page for the module; scenarios are loaded
through the API, run (as fast as the machine allows) to a moment with something to
see, then paused while the four tabs are shot. Screenshots go to
test-artifacts/screenshots/<scenario>_<tab>.png. For each screenshot:

* the tab's own content is visible, and the status panel is (with the live
  simulated time of GET /api/state), also with the force controls scrolled into
  view;
* the 3-D view is not blank (pixels off the sky and floor greys) and no panel
  lies over it (the page's element at points all over the canvas is the canvas);
* the robot's CoM is in view with the camera the browser reports over its
  websocket; in the wall scenarios the right hand on the wall too, seen from the
  robot's side of the wall (the line of sight misses the wall);
* the 3-D labels the server sent are at least 16 px high.

Then a 0.1 s push: its arrow must stay drawn for at least a second (fading).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import tomllib
from PIL import Image

from benchmarks.lab_process import LabProcess
from tests.browser import ARTIFACTS, chromium_browser, wait_for
from tests.browser import api as browser_api
from tests.view.viser_wire import WireRecorder

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[2]
SAME_SCENE = {"auto_contacts": "contact_switching"}
"""Scenarios whose scene (objects), camera and first seconds (the hand onto the
wall) are another's: shot once, as the other (test_same_scene_is_the_same checks
the claim; their own texts are checked in tests/scenarios)."""
SCENARIOS = sorted(
    p.stem for p in (ROOT / "scenarios").glob("*.toml") if p.stem not in SAME_SCENE
)
SHOTS = ARTIFACTS / "screenshots"
VIEWPORT = {"width": 1024, "height": 768}
TABS = {
    "Controls": lambda page: page.get_by_role("button", name="Reset").first,
    "Overlays": lambda page: page.get_by_text("GIWC force slice", exact=True).first,
    "Plots": lambda page: page.locator(".uplot canvas").first,
    "Lessons": lambda page: page.get_by_label("Topic").first,
}
"""Tab -> an element only that tab shows."""
RUN_TO = 1.5
"""Simulated seconds run after loading a scenario before its screenshots [s]."""
LABEL_EM_PX = 12.0
"""viser draws a screen-space label 12 CSS px high per unit of its scale."""
MIN_LABEL_PX = 16.0
COLOURED_PIXELS = 400
"""A rendered scene shows at least this many saturated pixels (robot meshes,
overlays); sky and floor are greys."""


def api(lab: LabProcess, method: str, path: str, **kwargs: Any) -> Any:
    """One API call; a 503 (the simulation process restarting, which a loaded
    machine can cause) is retried for up to 30 s, as its message asks."""
    return browser_api(
        lab, method, path, timeout=60.0, retry_unavailable=30.0, **kwargs
    )


VIEW_CANVAS_JS = """
const viewCanvas = () => {
    const all = [...document.querySelectorAll('canvas')]
        .filter(c => !c.closest('.uplot'));
    const area = c => c.getBoundingClientRect().width
        * c.getBoundingClientRect().height;
    return all.sort((a, b) => area(b) - area(a))[0];
};
"""
"""Finds the 3-D view's canvas (viser layers more than one)."""


class Viewer:
    """The page, its websocket recorder and the lab it looks at."""

    def __init__(self, lab: LabProcess, page: Any, wire: WireRecorder) -> None:
        self.lab, self.page, self.wire = lab, page, wire

    def status_value(self, key: str) -> str | None:
        """The value cell of the status row ``key`` when it is in the viewport."""
        return self.page.evaluate(
            """key => {
                for (const td of document.querySelectorAll('td')) {
                    if (td.textContent.trim() !== key || !td.nextElementSibling)
                        continue;
                    const r = td.getBoundingClientRect();
                    if (r.width > 0 && r.top >= 0 && r.bottom <= innerHeight
                        && document.elementFromPoint(r.x + r.width / 2,
                                                   r.y + r.height / 2)
                           === td)
                        return td.nextElementSibling.textContent.trim();
                }
                return null;
            }""",
            key,
        )

    def canvas_box(self) -> dict[str, float]:
        """The 3-D view's canvas (the largest canvas outside the plots)."""
        return self.page.evaluate(
            "() => {"
            + VIEW_CANVAS_JS
            + """
                const r = viewCanvas().getBoundingClientRect();
                return {x: r.x, y: r.y, width: r.width, height: r.height};
            }"""
        )

    def canvas_uncovered(self) -> list[tuple[int, int, str]]:
        """Points of a grid over the canvas where another element is on top,
        with that element's tag and class."""
        return self.page.evaluate(
            "() => {"
            + VIEW_CANVAS_JS
            + """
                const c = viewCanvas();
                const r = c.getBoundingClientRect();
                const covered = [];
                for (let i = 1; i < 10; i++) for (let j = 1; j < 10; j++) {
                    const x = r.x + r.width * i / 10, y = r.y + r.height * j / 10;
                    const e = document.elementFromPoint(x, y);
                    const scene = e && e.tagName === 'CANVAS' && !e.closest('.uplot');
                    if (!scene && !(e && e.contains(c)))
                        covered.push([Math.round(x), Math.round(y),
                                      e ? e.tagName + '.' + e.className : null]);
                }
                return covered;
            }"""
        )

    def project(self, point: np.ndarray) -> tuple[float, float]:
        """Page pixel of a world point with the browser's own camera (pinhole,
        vertical field of view, over the canvas)."""
        cam = self.wire.camera()
        assert cam is not None, "the browser never reported its camera"
        position = np.asarray(cam["position"], dtype=float)
        forward = np.asarray(cam["look_at"], dtype=float) - position
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(cam["up_direction"], dtype=float))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        d = np.asarray(point, dtype=float) - position
        assert d @ forward > 0, f"{point} is behind the camera"
        box = self.canvas_box()
        tan = math.tan(cam["fov"] / 2)
        aspect = box["width"] / box["height"]
        x_ndc = (d @ right) / (d @ forward) / (tan * aspect)
        y_ndc = (d @ up) / (d @ forward) / tan
        return (
            box["x"] + (x_ndc + 1) / 2 * box["width"],
            box["y"] + (1 - y_ndc) / 2 * box["height"],
        )

    def in_view(self, point: np.ndarray, margin: float = 0.03) -> bool:
        x, y = self.project(point)
        box = self.canvas_box()
        mx, my = margin * box["width"], margin * box["height"]
        return (
            box["x"] + mx <= x <= box["x"] + box["width"] - mx
            and box["y"] + my <= y <= box["y"] + box["height"] - my
        )


@pytest.fixture(scope="module")
def viewer() -> Iterator[Viewer]:
    SHOTS.mkdir(parents=True, exist_ok=True)
    with LabProcess() as lab, chromium_browser() as browser:
        context = browser.new_context(viewport=VIEWPORT)
        page = context.new_page()
        wire = WireRecorder()
        wire.attach(page)
        page.goto(f"http://127.0.0.1:{lab.viser_port}/", wait_until="domcontentloaded")
        page.locator("canvas").first.wait_for(state="visible", timeout=60_000)
        view = Viewer(lab, page, wire)
        wait_for(lambda: view.status_value("sim time"), 90, "the live status")
        close = page.locator(".mantine-Notification-closeButton")  # software WebGL
        if close.count():
            close.first.click(force=True)
        page.wait_for_timeout(3000)  # the scene's backlog fades in
        yield view
        context.close()


def run_until(lab: LabProcess, done: Any, timeout: float = 90.0) -> dict:
    """Run as fast as possible until ``done(state)``, then pause; the state."""
    api(lab, "POST", "/api/simulation", json={"realtime_factor": 0})
    api(lab, "POST", "/api/resume")
    try:
        wait_for(lambda: done(api(lab, "GET", "/api/state")), timeout, "the moment")
    finally:
        state = api(lab, "POST", "/api/pause")
        api(lab, "POST", "/api/simulation", json={"realtime_factor": 1.0})
    return api(lab, "GET", "/api/state") if "time" not in state else state


def wall_and_hand(scenario: str) -> tuple[dict, np.ndarray] | None:
    """The scenario's wall (an object named "wall") and where its script moves
    the right hand onto it, or None."""
    spec = tomllib.loads((ROOT / "scenarios" / f"{scenario}.toml").read_text())
    walls = [o for o in spec.get("objects", []) if o.get("name") == "wall"]
    moves = [
        e
        for e in spec.get("events", [])
        if e.get("action") == "move" and e.get("end_effector") == "right_hand"
    ]
    if not walls or not moves:
        return None
    return walls[0], np.asarray(moves[0]["target"], dtype=float)


def segment_hits_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Whether the segment a–b passes through the box [lo, hi] (slab test)."""
    t0, t1 = 0.0, 1.0
    d = b - a
    for i in range(3):
        if abs(d[i]) < 1e-12:
            if not lo[i] <= a[i] <= hi[i]:
                return False
            continue
        ta, tb = (lo[i] - a[i]) / d[i], (hi[i] - a[i]) / d[i]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0 <= t1


def coloured_pixels(png: bytes, box: dict[str, float]) -> int:
    """Saturated pixels of the screenshot inside ``box``."""
    image = Image.open(io.BytesIO(png)).convert("RGB")
    left, top = int(box["x"]), int(box["y"])
    crop = image.crop((left, top, left + int(box["width"]), top + int(box["height"])))
    rgb = np.asarray(crop, dtype=int)
    return int(((rgb.max(axis=2) - rgb.min(axis=2)) > 60).sum())


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_tab_of_every_scenario(viewer: Viewer, scenario: str) -> None:
    lab, page = viewer.lab, viewer.page
    api(lab, "POST", "/api/scenario", json={"name": scenario})
    wall = wall_and_hand(scenario)
    if wall is None:
        state = run_until(lab, lambda s: s["time"] >= RUN_TO)
    else:  # the right hand on the wall

        def on_wall(s: dict) -> bool:
            contacts = api(lab, "GET", "/api/contacts")
            return "right_hand" in contacts["in_contact"] and s["time"] >= RUN_TO

        state = run_until(lab, on_wall)
    expected_time = f"{state['time']:.2f} s"
    wait_for(
        lambda: (
            (viewer.status_value("scenario") or " ").split()[0] == scenario
            and viewer.status_value("sim time") == expected_time
        ),
        30,
        f"the status to show {scenario} at {expected_time}",
    )
    page.wait_for_timeout(2500)  # the new scene's meshes and the camera arrive
    for tab, marker in TABS.items():
        page.get_by_role("tab", name=tab).click(force=True)
        marker(page).wait_for(state="visible", timeout=15_000)
        page.wait_for_timeout(800)
        png = page.screenshot(timeout=120_000)
        (SHOTS / f"{scenario}_{tab}.png").write_bytes(png)
        assert marker(page).is_visible(), f"{tab}: its content is not shown"
        assert viewer.status_value("sim time") == expected_time, (
            f"{tab}: the status is not in view"
        )
        covered = viewer.canvas_uncovered()
        assert not covered, f"{tab}: a panel lies over the 3-D view at {covered[:3]}"
        pixels = coloured_pixels(png, viewer.canvas_box())
        assert pixels > COLOURED_PIXELS, f"{tab}: the 3-D view looks blank ({pixels})"
    # the force controls scrolled into view: the status stays
    page.get_by_role("tab", name="Controls").click(force=True)
    push = page.get_by_role("button", name="Push from behind").first
    push.scroll_into_view_if_needed()
    page.wait_for_timeout(500)
    assert push.is_visible()
    assert viewer.status_value("sim time") == expected_time, (
        "the status scrolled away with the force controls"
    )
    if scenario == SCENARIOS[0]:
        page.screenshot(path=str(SHOTS / f"{scenario}_force_controls.png"))
    # what the camera sees
    com = np.asarray(state["com"], dtype=float)
    assert viewer.in_view(com), f"the CoM {com} is out of view"
    if wall is not None:
        box, target = wall
        centre = np.asarray(box["position"], dtype=float)
        half = np.asarray(box["size"], dtype=float) / 2
        side = math.copysign(1.0, state["base"]["position"][1] - centre[1])
        # the hand on the wall's face on the robot's side
        hand = target.copy()
        hand[1] = centre[1] + side * (half[1] + 0.03)
        cam = np.asarray(viewer.wire.camera()["position"], dtype=float)
        assert viewer.in_view(hand), f"the right hand {hand} is out of view"
        assert side * (cam[1] - centre[1]) > half[1], "the camera is behind the wall"
        assert not segment_hits_box(cam, hand, centre - half, centre + half), (
            "the wall stands between the camera and the hand"
        )
    # every label readable on a projector
    labels = viewer.wire.of_type("LabelMessage")
    assert labels, "no 3-D labels were sent"
    for _, message in labels:
        props = message["props"]
        if props["font_size_mode"] == "screen":
            px = LABEL_EM_PX * props["font_screen_scale"]
            assert px >= MIN_LABEL_PX, f"{message['name']}: {px:.0f} px"


def test_a_short_push_stays_visible_for_a_second(viewer: Viewer) -> None:
    """The "push from behind" lasts 0.1 s (three frames): its arrow must stay
    drawn, fading, for at least a second (server send times of the node's
    visibility changes)."""
    lab, page = viewer.lab, viewer.page
    api(lab, "POST", "/api/scenario", json={"name": "standing"})
    run_until(lab, lambda s: s["time"] >= 1.0)
    page.get_by_role("tab", name="Overlays").click(force=True)
    page.wait_for_timeout(1000)
    start = viewer.wire.server_now()
    ended = "/overlays/external_forces/ended"

    def changes(visible: bool, since: float) -> list[float]:
        page.wait_for_timeout(50)  # lets playwright hand over the frames
        return [t for t, v in viewer.wire.visibility(ended, since) if v == visible]

    api(lab, "POST", "/api/resume")
    try:
        api(
            lab,
            "POST",
            "/api/forces",
            json={"body": "torso", "force": [120.0, 0.0, 0.0], "duration": 0.1},
        )
        shown = wait_for(lambda: changes(True, start), 10, "the ended push's arrow")
        page.screenshot(path=str(SHOTS / "push_ended.png"), timeout=120_000)
        hidden = wait_for(
            lambda: changes(False, shown[0]), 15, "the ended push's arrow to go"
        )
        assert not api(lab, "GET", "/api/state")["forces"], "the push lasts 0.1 s"
    finally:
        api(lab, "POST", "/api/pause")
    seen = hidden[0] - shown[0]
    assert seen >= 1.0, f"the ended push was drawn for {seen:.2f} s only"


@pytest.mark.parametrize(("scenario", "shot_as"), sorted(SAME_SCENE.items()))
def test_same_scene_is_the_same(scenario: str, shot_as: str) -> None:
    from server.scenarios.loading import load_scenario
    from server.view.scene_view import scenario_camera

    mine, theirs = load_scenario(scenario), load_scenario(shot_as)
    assert mine.objects == theirs.objects and mine.variant == theirs.variant
    assert scenario_camera(scenario) == scenario_camera(shot_as)
    first = [e for e in mine.events if e.time <= RUN_TO + 2.5]
    assert first == [e for e in theirs.events if e.time <= RUN_TO + 2.5]
