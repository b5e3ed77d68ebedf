"""Nothing the lab's pages load comes from off the lab's own host: a lecture hall
without internet (or behind a firewall) gets the same pages.

A real lab process and a real Chromium record every request of the landing page,
/docs (Swagger UI) and the 3-D view (viser's client, its websocket,
meshes, environment map): each must go to the lab's own origins (the API port and
the viser port on 127.0.0.1, or a ``data:``/``blob:`` URL the page made itself),
and none may fail. (The lab serves no /redoc: ReDoc's bundle fetches its footer
logo from its CDN.)
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest

from benchmarks.lab_process import LabProcess
from tests.browser import chromium_browser

pytestmark = pytest.mark.browser

LOCAL_SCHEMES = {"data", "blob", "about"}
"""URLs that never leave the browser."""


class RequestLog:
    """Every request of one page, and the failed ones with their reason."""

    def __init__(self, page: Any) -> None:
        self.urls: list[str] = []
        self.failed: list[tuple[str, str]] = []
        self.bad_status: list[tuple[str, int]] = []
        page.on("request", lambda r: self.urls.append(r.url))
        page.on("websocket", lambda ws: self.urls.append(ws.url))
        page.on("requestfailed", lambda r: self.failed.append((r.url, r.failure)))
        page.on(
            "response",
            lambda r: r.status >= 400 and self.bad_status.append((r.url, r.status)),
        )

    def foreign(self, origins: set[tuple[str, str]]) -> list[str]:
        """Requests to anything but ``origins`` ((host, port) pairs)."""
        out = []
        for url in self.urls:
            parts = urlsplit(url)
            if parts.scheme in LOCAL_SCHEMES:
                continue
            if (parts.hostname, str(parts.port)) not in origins:
                out.append(url)
        return out


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as lab:
        yield lab


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium_browser() as browser:
        yield browser


def origins(lab: LabProcess) -> set[tuple[str, str]]:
    return {("127.0.0.1", str(lab.api_port)), ("127.0.0.1", str(lab.viser_port))}


def visit(browser: Any, url: str, ready: Any, settle_ms: int = 3000) -> RequestLog:
    """Open ``url`` in a fresh context; ``ready(page)`` waits for its content."""
    context = browser.new_context(viewport={"width": 1024, "height": 768})
    try:
        page = context.new_page()
        log = RequestLog(page)
        page.goto(url, wait_until="load", timeout=90_000)
        ready(page)
        page.wait_for_timeout(settle_ms)  # late fetches (fonts, images, workers)
        return log
    finally:
        context.close()


def check(log: RequestLog, lab: LabProcess, what: str) -> None:
    assert log.urls, f"{what}: no request recorded"
    foreign = log.foreign(origins(lab))
    assert not foreign, f"{what} loads from off the lab's host: {foreign}"
    assert not log.failed, f"{what}: failed requests {log.failed}"
    assert not log.bad_status, f"{what}: error responses {log.bad_status}"


def test_landing_page_loads_only_from_the_lab(lab: LabProcess, browser: Any) -> None:
    log = visit(
        browser,
        lab.api_url + "/",
        lambda page: page.locator("#view3d").wait_for(timeout=30_000),
    )
    check(log, lab, "the landing page")
    assert any(u.endswith("/web/screenshot.png") for u in log.urls)


@pytest.mark.parametrize("path", ["/docs"])
def test_api_docs_load_only_from_the_lab(
    lab: LabProcess, browser: Any, path: str
) -> None:
    assert httpx.get(lab.api_url + path, timeout=10).status_code == 200

    def ready(page: Any) -> None:
        # the docs render the schema's routes (fetched from /openapi.json)
        page.get_by_text("/api/state").first.wait_for(timeout=60_000)

    log = visit(browser, lab.api_url + path, ready)
    check(log, lab, path)
    assert any(u.endswith("/openapi.json") for u in log.urls), log.urls


def test_3d_view_loads_only_from_the_lab(lab: LabProcess, browser: Any) -> None:
    def ready(page: Any) -> None:
        page.locator("canvas").first.wait_for(state="visible", timeout=60_000)
        page.get_by_text("sim time").first.wait_for(timeout=90_000)

    log = visit(browser, f"http://127.0.0.1:{lab.viser_port}/", ready, 8000)
    check(log, lab, "the 3-D view")
    assert any(u.startswith("ws://") for u in log.urls), "no websocket opened"
