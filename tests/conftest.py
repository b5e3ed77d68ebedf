"""Shared fixtures: the real models, and the real lab served on free ports."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import replace

import httpx
import pytest
import uvicorn
from hypothesis import settings

from server.app.lab import LabConfig
from server.robot.model_loading import RobotModels, load_models

# The property tests draw the same examples on every run of the suite (a CI run
# then fails only when the code changed); ``--hypothesis-profile=explore`` draws
# new ones (it found the undecided-LP case server/polyhedra/linear_programs.py handles).
settings.register_profile("default", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile("default")


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


@pytest.fixture(scope="session")
def models() -> RobotModels:
    return load_models("talos")


class RunningLab:
    """A BalanceLab with uvicorn serving its API in a background thread."""

    def __init__(self, config: LabConfig) -> None:
        from server.app.lab import BalanceLab

        self.lab = BalanceLab(config)
        self.config = config
        self.api_url = f"http://127.0.0.1:{config.api_port}"
        self.viser_url = f"http://127.0.0.1:{config.viser_port}"
        self._server = uvicorn.Server(
            uvicorn.Config(
                self.lab.app,
                host=config.host,
                port=config.api_port,
                log_level="warning",
            )
        )
        self._thread = threading.Thread(target=self._server.run, daemon=True)

    def start(self) -> None:
        self.lab.start()
        self._thread.start()
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            try:
                if (
                    httpx.get(f"{self.api_url}/api/health", timeout=1.0).status_code
                    == 200
                ):
                    return
            except httpx.HTTPError:
                time.sleep(0.05)
        raise RuntimeError("API server did not come up within 20 s")

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(10.0)
        self.lab.stop()


@pytest.fixture(scope="module")
def running_lab() -> Iterator[RunningLab]:
    config = replace(LabConfig(), api_port=free_port(), viser_port=free_port())
    lab = RunningLab(config)
    lab.start()
    yield lab
    lab.stop()


LONGEST_FIRST = (
    "tests/view/test_screenshots.py",
    "tests/view/test_demo_browser.py",
    "tests/sim/test_holds.py",
    "tests/scenarios/test_exercises.py",
    "tests/app/test_load.py",
    "tests/deploy/test_reverse_proxy.py",
    "tests/control/test_balance_controller.py",
    "tests/api/test_bounds.py",
    "tests/deploy/test_jupyterhub.py",
    "tests/sim/test_contact_choices.py",
    "tests/sim/test_simulation_process.py",
)
"""Files that take a worker a minute or more (``--durations``), handed out first:
with ``--dist loadfile`` the two workers take whole files in collection order, and
one of these started last kept a single worker busy for minutes at the end."""


def pytest_collection_modifyitems(
    session: pytest.Session, config: pytest.Config, items: list[pytest.Item]
) -> None:
    rank = {path: k for k, path in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))
