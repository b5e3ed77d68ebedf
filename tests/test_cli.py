"""``python -m server`` starts the whole lab and stops cleanly on SIGTERM / Ctrl-C."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from tests.conftest import free_port


def port_is_free(port: int) -> bool:
    """Can a restarted server listen here? (Servers set SO_REUSEADDR, so sockets
    left in TIME_WAIT by closed connections do not count as occupying the port.)"""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_starts_serves_and_stops(sig: signal.Signals) -> None:
    api, view = free_port(), free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "server",
            "--api-port",
            str(api),
            "--viser-port",
            str(view),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if (
                    httpx.get(
                        f"http://127.0.0.1:{api}/api/health", timeout=1
                    ).status_code
                    == 200
                ):
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        else:
            pytest.fail("server did not come up in 30 s")
        assert httpx.get(f"http://127.0.0.1:{view}/", timeout=5).status_code == 200
        # bound to localhost only by default
        with socket.socket() as sock:
            sock.settimeout(0.5)
            host_ip = socket.gethostbyname(socket.gethostname())
            if host_ip != "127.0.0.1" and not host_ip.startswith("127."):
                assert sock.connect_ex((host_ip, api)) != 0
        started = time.monotonic()
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - started < 5.0
        assert port_is_free(api) and port_is_free(view)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_unknown_scenario_is_refused() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "server", "--scenario", "moonwalk"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode != 0
    assert "standing" in result.stderr  # names the valid choices
