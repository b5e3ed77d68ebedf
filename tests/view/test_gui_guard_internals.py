"""The guard fails closed when viser's internals it relies on are missing
(server/view/gui_guard.py): a real viser server, a raw websocket client, and the
internal the guard needs taken away, as a newer viser could. And the Origin rules
(server/view/origin_check.py) for the addresses a test machine cannot be reached
by (a LAN address, a rebound DNS name)."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator

import pytest
import viser

from server.core.errors import BalanceLabError
from server.view.gui_guard import GuardUnavailable, GuiGuard
from server.view.origin_check import OriginPolicy
from server.view.panel.access import AccessGate
from tests.conftest import free_port
from tests.view.raw_viewer import RawViewer


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield server
    server.stop()


def sent_value(server: viser.ViserServer, value: float) -> float:
    """A slider at 5; a raw client sends ``value``; the slider's value after."""
    slider = server.gui.add_slider("x", 0.0, 10.0, 1.0, 5.0)
    viewer = RawViewer(server.get_port())
    try:
        viewer.uuid("x")
        viewer.update(slider._impl.uuid, value=value)
        time.sleep(1.0)
        return float(slider.value)
    finally:
        viewer.close()


def test_guarded_values_within_range_pass(server: viser.ViserServer) -> None:
    GuiGuard(server, AccessGate(server, lambda: None)).install()
    assert sent_value(server, 7.0) == 7.0
    assert sent_value(server, 70.0) == 5.0


def test_a_missing_handler_refuses_every_update(
    server: viser.ViserServer, caplog: pytest.LogCaptureFixture
) -> None:
    server.gui._handle_gui_updates = None  # type: ignore[assignment,method-assign]
    with caplog.at_level(logging.ERROR, logger="server.view.gui_guard"):
        GuiGuard(server, AccessGate(server, lambda: None)).install()
    assert "every GuiUpdateMessage from clients is refused" in caplog.text
    assert sent_value(server, 7.0) == 5.0


def test_no_replaceable_handlers_refuses_to_start(server: viser.ViserServer) -> None:
    interface = server._websock_server
    server._websock_server = None  # type: ignore[assignment]
    try:
        with pytest.raises(GuardUnavailable, match="unguarded"):
            GuiGuard(server, AccessGate(server, lambda: None)).install()
    finally:
        server._websock_server = interface


@pytest.mark.parametrize(
    ("bind", "origin", "host", "allowed"),
    [
        # a lab on 0.0.0.0 reached by its LAN address: the page's own address
        ("0.0.0.0", "http://192.168.1.10:8000", "192.168.1.10:8080", True),
        ("0.0.0.0", "http://[fe80::1]:8000", "[fe80::1]:8080", True),
        # a page on another machine of the LAN
        ("0.0.0.0", "http://192.168.1.11", "192.168.1.10:8080", False),
        # DNS rebinding: a name that resolves to the lab, same "origin" as the Host
        ("0.0.0.0", "http://evil.example:8080", "evil.example:8080", False),
        ("0.0.0.0", "http://localhost.evil.example", "127.0.0.1:8080", False),
        # the bind host's name, any port
        ("lab.local", "http://lab.local:8000", "lab.local:8080", True),
        ("127.0.0.1", "https://LOCALHOST", "127.0.0.1:8080", True),
        ("127.0.0.1", "ws://127.0.0.1", "127.0.0.1:8080", False),
        ("127.0.0.1", "http://127.0.0.1:99999", "127.0.0.1:8080", False),
    ],
)
def test_origin_policy(bind: str, origin: str, host: str, allowed: bool) -> None:
    assert OriginPolicy(bind).allows(origin, host) is allowed


def test_exact_allowed_origin_takes_only_its_scheme_and_port() -> None:
    policy = OriginPolicy("127.0.0.1", ["https://lab.example.org"])
    assert policy.allows("https://lab.example.org", "lab.example.org")
    assert policy.allows("https://lab.example.org:443", "lab.example.org")
    assert not policy.allows("http://lab.example.org", "lab.example.org")
    assert not policy.allows("https://lab.example.org:8443", "lab.example.org")
    with pytest.raises(BalanceLabError, match="host name"):
        OriginPolicy("127.0.0.1", ["https://lab.example.org/s01"])
