"""``python -m server`` starts the whole lab and stops cleanly on SIGTERM / Ctrl-C."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from benchmarks.lab_process import LabProcess, process_tree
from tests.conftest import free_port
from tests.sim_helpers import process_alive, wait_until

HEAVY = {"libmujoco", "libpinocchio"}


def loaded_libraries(pid: int) -> set[str]:
    """Which of HEAVY the process ``pid`` has mapped (its shared libraries)."""
    maps = Path(f"/proc/{pid}/maps").read_text()
    return {name for name in HEAVY if name in maps}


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
        start_new_session=True,  # its own process group, as under a terminal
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
        children = process_tree(proc.pid)[1:]
        assert simulation_children(children), "the simulation runs in a child"
        # the view and the API get what they draw as data: no simulator or robot
        # model library is loaded in the server's own process, only in the child
        assert loaded_libraries(proc.pid) & HEAVY == set()
        assert loaded_libraries(simulation_children(children)[0]) & HEAVY == HEAVY
        started = time.monotonic()
        # to the whole group, as Ctrl-C at a terminal or a service manager sends it:
        # the simulation process ignores it and the server stops it
        os.killpg(proc.pid, sig)
        assert proc.wait(timeout=10) == 0
        assert time.monotonic() - started < 5.0
        assert port_is_free(api) and port_is_free(view)
        assert wait_gone(children), "a child process outlived the server"
    finally:
        if proc.poll() is None:
            proc.kill()


def simulation_children(pids: list[int]) -> list[int]:
    """The simulation processes among ``pids`` (by their process name: not the
    resource tracker, not the analysis workers)."""
    from server.sim.process_child import PROCESS_NAME

    out = []
    for pid in pids:
        try:
            name = Path(f"/proc/{pid}/comm").read_text().strip()
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if name == PROCESS_NAME and state != "Z":  # a zombie keeps its name
            out.append(pid)
    return out


def wait_gone(pids: list[int], timeout: float = 10.0) -> bool:
    """Have all ``pids`` exited (zombies count as exited)?"""
    return wait_until(lambda: not any(process_alive(p) for p in pids), timeout)


def test_the_simulation_process_ends_with_a_killed_server() -> None:
    """SIGKILL leaves no time to clean up: the child sees its pipe close and exits."""
    api = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "server", "--api-port", str(api)]
        + ["--viser-port", str(free_port())],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"http://127.0.0.1:{api}/api/health").is_success:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        else:
            pytest.fail("server did not come up in 60 s")
        children = process_tree(proc.pid)[1:]
        assert simulation_children(children)
        proc.kill()
        proc.wait(timeout=10)
        assert wait_gone(children), "the simulation process outlived a killed server"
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


def test_a_simulation_that_keeps_dying_stops_the_server_with_an_error() -> None:
    """After the restart budget, the server exits non-zero, so that a supervisor
    (Docker, systemd, a hub) restarts the whole lab instead of serving a dead one."""
    from server.sim.process import MAX_RESTARTS

    with LabProcess() as lab:

        def healthy() -> bool:
            try:
                return httpx.get(f"{lab.api_url}/api/health", timeout=1).is_success
            except httpx.HTTPError:
                return False

        killed: set[int] = set()

        def new_child() -> list[int]:
            pids = simulation_children(process_tree(lab.pid)[1:])
            return [pid for pid in pids if pid not in killed]

        for _ in range(MAX_RESTARTS + 1):
            # health may still say ok for a moment after a kill: wait for a new child
            assert wait_until(lambda: healthy() and bool(new_child()), 60.0), (
                "the simulation did not come (back) up"
            )
            child = new_child()
            assert len(child) == 1  # one simulation process, never two
            killed.add(child[0])
            os.kill(child[0], signal.SIGKILL)
        assert lab.proc is not None and lab.proc.wait(timeout=30) == 1
