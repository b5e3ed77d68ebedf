"""Headless Chromium for the browser tests (Debian chromium, driven by playwright).

Never `playwright install`: the machine has no internet; `make test` installs
Debian's chromium and these flags make it render WebGL in software (SwiftShader).
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

import httpx
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"


@contextmanager
def chromium_browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian chromium is missing: run `make test`, which installs it")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS
        )
        try:
            yield browser
        finally:
            browser.close()


class _Lab(Protocol):
    api_url: str


def poll(predicate: Callable[[], Any], timeout: float) -> Any:
    """``predicate()``'s first truthy value within ``timeout`` [s], else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    return None


def wait_for(predicate: Callable[[], Any], timeout: float, what: str) -> Any:
    """``predicate()``'s first truthy value; fails the test at ``timeout`` [s]."""
    value = poll(predicate, timeout)
    if not value:
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")
    return value


def api(
    lab: _Lab,
    method: str,
    path: str,
    timeout: float = 10.0,
    retry_unavailable: float = 0.0,
    **kwargs: Any,
) -> Any:
    """One API call as a script makes it (with the header no foreign web page can
    send); it must answer 200. A 503 (the simulation process restarting) is
    retried for ``retry_unavailable`` seconds, as its message asks."""
    deadline = time.monotonic() + retry_unavailable
    headers = {"X-Requested-With": "balance-lab-tests", **kwargs.pop("headers", {})}
    while True:
        response = httpx.request(
            method, f"{lab.api_url}{path}", timeout=timeout, headers=headers, **kwargs
        )
        if response.status_code != 503 or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert response.status_code == 200, f"{method} {path}: {response.text}"
    return response.json()


def record_failures(page: Any) -> list[str]:
    """A list that collects every failed request and every response ≥ 400 of
    ``page`` (playwright), as "url: why"."""
    failed: list[str] = []
    page.on("requestfailed", lambda r: failed.append(f"{r.url}: {r.failure}"))
    page.on(
        "response",
        lambda r: r.status >= 400 and failed.append(f"{r.url}: HTTP {r.status}"),
    )
    return failed
