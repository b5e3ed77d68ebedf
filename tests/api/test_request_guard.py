"""The pages a lab user visits cannot drive the lab (server/api/request_guard.py):
raw requests against ``python -m server`` as a real process.

What a cross-site page can send without asking (a form POST, ``text/plain``, a
``fetch`` with no body) is refused and changes nothing; JSON, or a custom header,
is accepted. A Host the lab does not serve (DNS rebinding) gets 400.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from benchmarks.lab_process import LabProcess

PROXY_NAME = "lab.example.org"


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess("--allowed-host", PROXY_NAME) as running:
        yield running


def status(lab: LabProcess) -> str:
    return httpx.get(f"{lab.api_url}/api/state", timeout=10).json()["status"]


def raw(lab: LabProcess, request: bytes) -> tuple[int, bytes]:
    """Send ``request`` as it is on a socket; (status, body)."""
    with socket.create_connection(("127.0.0.1", lab.api_port), timeout=10) as sock:
        sock.sendall(request)
        data = b""
        while True:
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
            head, _, body = data.partition(b"\r\n\r\n")
            length = [
                int(line.split(b":", 1)[1])
                for line in head.split(b"\r\n")
                if line.lower().startswith(b"content-length:")
            ]
            if length and len(body) >= length[0]:
                break
    return int(data.split(b" ", 2)[1]), data.partition(b"\r\n\r\n")[2]


@pytest.mark.parametrize(
    ("kwargs", "what"),
    [
        ({"data": {"paused": "1"}}, "a form POST (urlencoded)"),
        ({"files": {"f": ("x.txt", b"{}")}}, "a form POST (multipart)"),
        (
            {"content": b"{}", "headers": {"content-type": "text/plain"}},
            "text/plain",
        ),
        ({}, "no body, no header"),
    ],
)
def test_what_a_foreign_page_can_send_is_refused(
    lab: LabProcess, kwargs: dict[str, Any], what: str
) -> None:
    assert status(lab) == "standing"
    reply = httpx.post(f"{lab.api_url}/api/pause", **kwargs)
    assert reply.status_code == 415, (what, reply.text)
    detail = reply.json()["detail"]
    assert "Content-Type: application/json" in detail and "X-Requested-With" in detail
    assert status(lab) == "standing", what  # nothing changed
    # DELETE too (it clears the forces), and the open analysis route
    assert httpx.request("DELETE", f"{lab.api_url}/api/forces").status_code == 415
    refused = httpx.post(
        f"{lab.api_url}/api/analysis/equilibrium",
        content=b'{"contacts": []}',
        headers={"content-type": "text/plain"},
    )
    assert refused.status_code == 415


@pytest.mark.parametrize(
    "kwargs",
    [
        {"json": {}},
        {"content": b"", "headers": {"content-type": "application/json"}},
        {
            "content": b"{}",
            "headers": {"content-type": "application/json; charset=utf-8"},
        },
        {"headers": {"X-Requested-With": "balance-lab"}},
    ],
)
def test_json_or_the_custom_header_is_accepted(
    lab: LabProcess, kwargs: dict[str, Any]
) -> None:
    api = lab.api_url
    try:
        paused = httpx.post(f"{api}/api/pause", **kwargs)
        assert paused.status_code == 200, paused.text
        assert paused.json()["status"] == "paused" and status(lab) == "paused"
    finally:
        resumed = httpx.post(f"{api}/api/resume", json={})
        assert resumed.status_code == 200
    assert status(lab) == "standing"


def test_no_cross_origin_request_is_granted(lab: LabProcess) -> None:
    """A browser asks before it sends JSON from another origin; the answer grants
    nothing, so the browser never sends it."""
    reply = httpx.options(
        f"{lab.api_url}/api/pause",
        headers={
            "Origin": "http://evil.example",
            "Access-Control-Request-Method": "POST",
            "Access-Control-Request-Headers": "content-type",
        },
    )
    assert "access-control-allow-origin" not in reply.headers
    assert status(lab) == "standing"


@pytest.mark.parametrize(
    "host", [b"evil.example", b"evil.example:{port}", b"localhost.evil.example", b""]
)
def test_a_host_the_lab_does_not_serve_is_refused(lab: LabProcess, host: bytes) -> None:
    host = host.replace(b"{port}", str(lab.api_port).encode())
    for request in (
        b"GET /api/state HTTP/1.1\r\nHost: " + host + b"\r\n\r\n",
        b"POST /api/pause HTTP/1.1\r\nHost: " + host + b"\r\n"
        b"Content-Type: application/json\r\nContent-Length: 2\r\n\r\n{}",
    ):
        code, body = raw(lab, request)
        assert code == 400, (host, code, body[:200])
        assert b"not a name this lab serves" in body and b"--allowed-host" in body
    assert status(lab) == "standing"


@pytest.mark.parametrize(
    "host",
    [
        "127.0.0.1:{port}",
        "localhost:{port}",
        "LOCALHOST",
        "[::1]:{port}",
        PROXY_NAME,
        f"{PROXY_NAME}:443",
    ],
)
def test_the_names_it_serves_are_accepted(lab: LabProcess, host: str) -> None:
    name = host.replace("{port}", str(lab.api_port)).encode()
    code, body = raw(lab, b"GET /api/health HTTP/1.1\r\nHost: " + name + b"\r\n\r\n")
    assert code == 200, (host, body[:200])
    code, body = raw(
        lab,
        b"POST /api/resume HTTP/1.1\r\nHost: " + name + b"\r\n"
        b"Content-Type: application/json\r\nContent-Length: 2\r\n\r\n{}",
    )
    assert code == 200, (host, body[:200])
