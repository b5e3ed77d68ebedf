"""A value typed beyond a control's range, in a real browser: refused, the field
shows the value in force, the viewer is told the valid range.

Headless Chromium against a lab process (no token: every viewer may drive it, and
the range checks of server/view/gui_guard.py hold all the same).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from benchmarks.lab_process import LabProcess
from tests.browser import chromium_browser
from tests.view.test_demo_browser import TINY_VIEWPORT, number_input, wait_for

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as running:
        yield running


@pytest.fixture(scope="module")
def page(lab: LabProcess) -> Iterator[Any]:
    with chromium_browser() as browser:
        page = browser.new_page(viewport=TINY_VIEWPORT)  # type: ignore[attr-defined]
        page.goto(f"http://127.0.0.1:{lab.viser_port}")
        page.locator("label", has_text="Fx [N]").first.wait_for(timeout=60_000)
        yield page


def state(lab: LabProcess) -> dict:
    return httpx.get(f"{lab.api_url}/api/state", timeout=10).json()


def shown(field: Any) -> float | None:
    try:
        return float(field.input_value(timeout=5_000))
    except (ValueError, Exception):
        return None


def test_typed_force_beyond_the_range_is_refused(lab: LabProcess, page: Any) -> None:
    field = number_input(page, "Fx [N]")
    field.click(force=True)
    field.press_sequentially("99999", delay=80)  # as typed: 9, 99, 999, …
    field.press("Enter")
    page.get_by_text("[-500, 500]", exact=False).first.wait_for(timeout=20_000)

    def agrees() -> bool:
        forces = [f for f in state(lab)["forces"] if f["source"] == "gui:right_hand"]
        acting = forces[0]["force"][0] if forces else 0.0
        return shown(field) == acting and abs(acting) <= 500

    wait_for(agrees, 20, "the Fx field showing the force that acts")
    time.sleep(1.5)
    assert agrees()


def test_typed_speed_beyond_the_range_is_refused(lab: LabProcess, page: Any) -> None:
    field = number_input(page, "Speed (real-time factor)")
    field.click(force=True)
    field.fill("1000")
    field.press("Enter")
    page.get_by_text("[0, 4]", exact=False).first.wait_for(timeout=20_000)
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:  # never applied, not even for a moment
        assert state(lab)["target_realtime_factor"] <= 4.0
        time.sleep(0.1)
    wait_for(
        lambda: shown(field) == state(lab)["target_realtime_factor"],
        20,
        "the speed field showing the speed in force",
    )
