"""Browser smoke test: the viser page loads in headless Chromium, connects, renders."""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from PIL import Image

from tests.browser import ARTIFACTS, chromium_browser
from tests.conftest import RunningLab

pytestmark = pytest.mark.browser

BLANK_STD = 4.0
"""A canvas whose pixel standard deviation is below this is one flat colour."""


def test_viser_page_renders_the_robot(running_lab: RunningLab) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    with chromium_browser() as browser:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(running_lab.viser_url, wait_until="domcontentloaded")
        deadline = time.monotonic() + 30
        while not running_lab.lab.viser.get_clients() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert running_lab.lab.viser.get_clients(), "no viser client connected"
        canvas = page.locator("canvas").first
        canvas.wait_for(state="visible", timeout=30_000)
        page.wait_for_timeout(4000)  # SwiftShader renders a few frames per second
        box = canvas.bounding_box()
        assert box and box["width"] > 400 and box["height"] > 300
        # page.screenshot with a clip: an element screenshot waits for the
        # continuously redrawn canvas to be "stable", which it never is.
        png = page.screenshot(clip=box, timeout=120_000)
        (ARTIFACTS / "viser_standing.png").write_bytes(png)
        page.screenshot(path=str(ARTIFACTS / "viser_standing_page.png"), timeout=120_000)
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
        assert pixels.std() > BLANK_STD, "the 3-D canvas is blank"
        # The status panel shows live simulation data.
        assert page.get_by_text("sim time", exact=False).first.is_visible()
        assert page.get_by_text("STANDING", exact=False).first.is_visible()
