"""The classroom deployment of deploy/, run for real: nginx and Caddy each in front
of two labs (``python -m server --root-path /sNN --view-url view/`` with its own
token), checked through the proxy as students' browsers and scripts use it.

The proxies run the shipped files: nginx the template of deploy/nginx with only its
``${...}`` placeholders filled (listen address, upstreams), Caddy deploy/Caddyfile
itself with its ``{$...}`` environment placeholders set. Each proxy gets two labs
of its own: s01 reads its token from a file, s02 from standard input.
"""

from __future__ import annotations

import io
import re
import secrets
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import pytest
from PIL import Image

from benchmarks.lab_process import LabProcess
from tests.browser import chromium_browser, record_failures
from tests.deploy.processes import Proxy, binary, viser_stream

PROXIES = ("nginx", "caddy")


@dataclass
class Deployment:
    proxy: Proxy
    labs: dict[str, LabProcess]
    tokens: dict[str, str]


@pytest.fixture(scope="module", params=PROXIES)
def deployment(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Deployment]:
    kind = request.param
    if binary(kind) is None:
        pytest.skip(f"{kind} is not installed (`make test` installs it with apt-get)")
    work = tmp_path_factory.mktemp(kind)
    tokens = {name: secrets.token_urlsafe(16) for name in ("s01", "s02")}
    token_file = work / "s01.token"
    token_file.write_text(tokens["s01"] + "\n")
    token_file.chmod(0o600)
    common = ("--view-url", "view/")
    labs = {
        "s01": LabProcess(
            "--root-path",
            "/s01",
            *common,
            "--token-file",
            str(token_file),
            log_level="info",
        ),
        "s02": LabProcess(
            "--root-path",
            "/s02",
            *common,
            "--token-stdin",
            log_level="info",
            stdin_text=tokens["s02"] + "\n",
        ),
    }
    proxy = Proxy(kind, work / "proxy", labs)
    try:
        for lab in labs.values():
            lab.start()
        proxy.start()
        yield Deployment(proxy, labs, tokens)
    finally:
        proxy.stop()
        for lab in labs.values():
            lab.stop()


def test_api_state_is_open_through_the_proxy(deployment: Deployment) -> None:
    for name in ("s01", "s02"):
        state = httpx.get(f"{deployment.proxy.url}/{name}/api/state", timeout=10)
        assert state.status_code == 200, state.text
        assert state.json()["status"] in ("standing", "paused")


def test_state_changes_need_this_labs_token(deployment: Deployment) -> None:
    url = f"{deployment.proxy.url}/s01/api/pause"
    tokens = deployment.tokens
    missing = httpx.post(url, timeout=10)
    assert missing.status_code == 401, missing.text
    assert "token" in missing.json()["detail"]
    other = httpx.post(url, headers={"Authorization": f"Bearer {tokens['s02']}"})
    assert other.status_code == 403, other.text
    state = httpx.get(f"{deployment.proxy.url}/s01/api/state", timeout=10).json()
    assert state["status"] != "paused"  # the refusals changed nothing
    ok = httpx.post(url, headers={"Authorization": f"Bearer {tokens['s01']}"})
    assert ok.status_code == 200 and ok.json()["status"] == "paused", ok.text
    # and the other way round: s02 takes its own token (read from stdin), not s01's
    s02 = f"{deployment.proxy.url}/s02/api/pause"
    assert httpx.post(s02, headers={"X-Lab-Token": tokens["s01"]}).status_code == 403
    assert httpx.post(s02, headers={"X-Lab-Token": tokens["s02"]}).status_code == 200
    for name in ("s01", "s02"):
        resumed = httpx.post(
            f"{deployment.proxy.url}/{name}/api/resume",
            headers={"X-Lab-Token": tokens[name]},
        )
        assert resumed.status_code == 200 and resumed.json()["status"] != "paused"


def test_landing_page_and_docs_load_under_the_prefix(deployment: Deployment) -> None:
    base = deployment.proxy.url
    bare = httpx.get(f"{base}/s01", timeout=10)  # no trailing slash: redirected
    assert bare.status_code in (301, 302, 308) and bare.headers["location"].endswith(
        "/s01/"
    )
    landing = httpx.get(f"{base}/s01/", timeout=10)
    assert landing.status_code == 200 and "text/html" in landing.headers["content-type"]
    assert 'a.href = "view/"' in landing.text  # --view-url: the link to the 3-D view
    # the page's own links keep the prefix (they had led to the proxy's root)
    links = re.findall(r'(?:href|src)="([^"#{]+)"', landing.text)
    assert links and all(link.startswith("/s01/") for link in links), links
    for link in links:
        reply = httpx.get(f"{base}{link}", timeout=10)
        assert reply.status_code == 200 and reply.content, link
    # the curl examples name the address the reader used
    shown = re.findall(r"curl -s (?:-X \w+ )?(\S+)/api/", landing.text)
    assert shown and set(shown) == {f"{base}/s01"}, shown
    docs = httpx.get(f"{base}/s01/docs", timeout=10)
    assert docs.status_code == 200 and "/s01/openapi.json" in docs.text
    schema = httpx.get(f"{base}/s01/openapi.json", timeout=10)
    assert schema.status_code == 200 and "/api/state" in schema.json()["paths"]
    # the view's page itself (viser's index.html) and its redirect
    assert httpx.get(f"{base}/s01/view/", timeout=10).status_code == 200
    view = httpx.get(f"{base}/s01/view", timeout=10)
    assert view.status_code in (301, 302, 308)
    assert view.headers["location"].endswith("/s01/view/")


@pytest.mark.parametrize("path", ["/s01/view", "/s01/view/"])
def test_view_websocket_streams_through_the_proxy(
    deployment: Deployment, path: str
) -> None:
    """viser's page opens its websocket at its own URL without the trailing slash
    (/s01/view); a client may also use the page's URL itself."""
    ws_url = deployment.proxy.url.replace("http://", "ws://") + path
    messages = viser_stream(ws_url, seconds=6.0)
    # the scene backlog (meshes, GUI) at once, then the live stream (30 Hz on a
    # quiet machine; a loaded one sends fewer frames, so the bound is loose)
    assert sum(len(m) for _, m in messages) > 100_000, len(messages)
    live = [t for t, _ in messages if t > 3.0]
    assert len(live) >= 5, f"{len(messages)} messages, {len(live)} after 3 s"


@pytest.mark.browser
def test_view_renders_in_chromium_through_the_proxy(
    deployment: Deployment, tmp_path: Path
) -> None:
    """The page loads (no request fails or gets an error status), its canvas is
    there, and the status shows the lab's state: it came over the websocket."""
    url = f"{deployment.proxy.url}/s01/view/"
    with chromium_browser() as browser:
        page = browser.new_page(viewport={"width": 640, "height": 400})
        failed = record_failures(page)
        page.goto(url, wait_until="load", timeout=90_000)
        page.locator("canvas").first.wait_for(state="attached", timeout=90_000)
        try:
            page.get_by_text("STANDING").first.wait_for(timeout=120_000)
        finally:
            png = page.screenshot(path=str(tmp_path / "view.png"), timeout=60_000)
        # the 3-D view's canvas: the largest one (the plots have their own)
        box = page.evaluate(
            """() => {
                let best = null;
                for (const c of document.querySelectorAll('canvas')) {
                    const r = c.getBoundingClientRect();
                    if (!best || r.width * r.height > best.width * best.height)
                        best = {x: r.x, y: r.y, width: r.width, height: r.height};
                }
                return best;
            }"""
        )
        page.close()
    assert not failed, failed
    assert box["width"] > 100 and box["height"] > 100, box
    image = Image.open(io.BytesIO(png)).convert("L")
    left, top = int(box["x"]), int(box["y"])
    canvas = image.crop((left, top, left + int(box["width"]), top + int(box["height"])))
    assert np.asarray(canvas, dtype=float).std() > 4.0, "the 3-D canvas is blank"


def test_proxy_logs_show_no_errors_and_no_token(deployment: Deployment) -> None:
    """After the requests above: the proxy logged no error (nginx's error log,
    Caddy's output) and neither it nor the labs logged a token."""
    logs = deployment.proxy.logs()
    assert logs.strip(), "the proxy wrote no log at all"
    bad = [
        line
        for line in logs.splitlines()
        if any(
            level in line
            for level in ("[error]", "[crit]", "[alert]", "[emerg]", '"level":"error"')
        )
    ]
    assert not bad, bad[:5]
    texts = {"proxy": logs} | {
        name: lab.output() for name, lab in deployment.labs.items()
    }
    for token in deployment.tokens.values():
        assert not [where for where, text in texts.items() if token in text]
