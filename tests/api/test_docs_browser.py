"""In a real browser (Debian chromium): the API docs' "Try it out" still drives
the lab under the request rules (server/api/request_guard.py), and a page of
another origin cannot.

The lab runs as ``python -m server``; its docs page is opened at
``http://127.0.0.1:PORT/docs``; the foreign page is the lab's own landing page
opened under another origin (``http://localhost:PORT/``: another host name, so
another origin for the browser), from which a script sends what any web page
may send without asking.
"""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from benchmarks.lab_process import LabProcess
from tests.browser import chromium_browser


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as running:
        yield running


def status(lab: LabProcess) -> str:
    return httpx.get(f"{lab.api_url}/api/state", timeout=10).json()["status"]


def try_it_out(page: object, operation: str, path: str) -> int:
    """Expand an operation of the Swagger UI, Try it out, Execute: the status."""
    block = page.locator(f"#{operation}")  # type: ignore[attr-defined]
    block.locator(".opblock-summary").first.click()
    block.locator(".try-out__btn").click()
    with page.expect_response(lambda r: r.url.endswith(path)) as info:  # type: ignore[attr-defined]
        block.locator(".execute").click()
    return info.value.status


def test_the_docs_try_it_out_still_works(lab: LabProcess) -> None:
    with chromium_browser() as browser:
        page = browser.new_page()  # type: ignore[attr-defined]
        page.goto(f"{lab.api_url}/docs")
        page.wait_for_selector("#operations-simulation-pause_api_pause_post")
        try:
            code = try_it_out(
                page, "operations-simulation-pause_api_pause_post", "/api/pause"
            )
            assert code == 200 and status(lab) == "paused"
            code = try_it_out(
                page, "operations-simulation-resume_api_resume_post", "/api/resume"
            )
            assert code == 200 and status(lab) == "standing"
            code = try_it_out(
                page,
                "operations-simulation-clear_forces_api_forces_delete",
                "/api/forces",
            )
            assert code == 200
        finally:
            httpx.post(f"{lab.api_url}/api/resume", json={})


def test_a_page_of_another_origin_cannot_drive_the_lab(lab: LabProcess) -> None:
    target = f"{lab.api_url}/api/pause"
    with chromium_browser() as browser:
        page = browser.new_page()  # type: ignore[attr-defined]
        page.goto(f"http://localhost:{lab.api_port}/")  # another origin
        sent = page.evaluate(
            """async (url) => {
                const out = [];
                for (const init of [
                    {method: "POST", mode: "no-cors"},
                    {method: "POST", mode: "no-cors", body: "{}"},
                    {method: "POST", mode: "no-cors", body: new URLSearchParams("a=1")},
                    {method: "POST", headers: {"content-type": "application/json"},
                     body: "{}"},
                ]) {
                    try { const r = await fetch(url, init); out.push(r.type); }
                    catch (e) { out.push("blocked"); }
                }
                return out;
            }""",
            target,
        )
        # the simple ones went out (opaque answers), the JSON one was stopped at
        # its preflight: none changed anything
        assert sent == ["opaque", "opaque", "opaque", "blocked"], sent
        assert status(lab) == "standing"
        # a form submitted to the lab, as a page would do it
        page.set_content(
            f'<form method="post" action="{target}"><input name="a" value="1">'
            "</form><script>document.forms[0].submit()</script>"
        )
        page.wait_for_load_state()
        assert "must be JSON" in page.content()
        assert status(lab) == "standing"
