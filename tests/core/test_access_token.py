"""Exposure: where the ports bind, and the optional shared lecture token.

Both modes against real servers: the default lab (127.0.0.1, no token) and a lab
started like a lecture (``--host 0.0.0.0 --token ...``). The listening sockets are
read from the kernel (/proc/net/tcp), not from the configuration.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from benchmarks.lab_process import LabProcess
from server.__main__ import parse_args
from server.api.routes import create_app
from server.app.lab import LabConfig
from server.core.access_token import request_token, token_matches, validate_token
from server.core.errors import CommandError
from server.robot.model_loading import RobotModels
from server.sim.commands import Command
from server.sim.loop import Simulation
from tests.conftest import RunningLab, free_port

TOKEN = "lecture-7f3a9c"


def listening_addresses(port: int) -> set[str]:
    """Local addresses with a socket in LISTEN state on ``port`` (IPv4 and IPv6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            fields = line.split()
            address, port_hex = fields[1].split(":")
            if int(port_hex, 16) != port or fields[3] != "0A":  # 0A = LISTEN
                continue
            raw = bytes.fromhex(address)
            # the kernel prints each 32-bit word in host (little-endian) order
            words = [raw[i : i + 4][::-1] for i in range(0, len(raw), 4)]
            found.add(str(ipaddress.ip_address(b"".join(words))))
    return found


@pytest.fixture(scope="module")
def lecture_lab() -> Iterator[RunningLab]:
    config = LabConfig(
        host="0.0.0.0",
        api_port=free_port(),
        viser_port=free_port(),
        token=TOKEN,
        auto_reset=5.0,
    )
    lab = RunningLab(config)
    lab.start()
    yield lab
    lab.stop()


def test_default_binds_both_ports_to_loopback_only(running_lab: RunningLab) -> None:
    assert parse_args([]).host == "127.0.0.1" and LabConfig().host == "127.0.0.1"
    for port in (running_lab.config.api_port, running_lab.config.viser_port):
        assert listening_addresses(port) == {"127.0.0.1"}, port


def test_host_option_binds_both_ports_there(lecture_lab: RunningLab) -> None:
    for port in (lecture_lab.config.api_port, lecture_lab.config.viser_port):
        assert listening_addresses(port) == {"0.0.0.0"}, port


def test_default_mode_needs_no_token(running_lab: RunningLab) -> None:
    api = running_lab.api_url
    assert httpx.post(f"{api}/api/pause", json={}).status_code == 200
    assert httpx.post(f"{api}/api/resume", json={}).status_code == 200
    assert running_lab.lab.view.panel.gate.token_ok("x")  # no token: no gate
    assert token_matches(None, None) and token_matches("x", None)


@dataclass(frozen=True)
class Settings(Command[tuple]):
    """What a refused request must not change (read in the simulation)."""

    def apply(self, sim: Simulation) -> tuple:
        return (sim.paused, sim.target_rtf, sim.balance_controller.mode, sim.scenario)


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("POST", "/api/pause", None),
        ("POST", "/api/reset", {}),
        ("POST", "/api/simulation", {"realtime_factor": 3.0}),
        ("POST", "/api/controller", {"mode": "com_compliance"}),
        ("POST", "/api/forces", {"body": "torso", "force": [300, 0, 0]}),
        ("DELETE", "/api/forces", None),
        ("POST", "/api/contacts/switch", {"configuration": ["left_foot"]}),
        ("POST", "/api/scenario", {"name": "standing"}),
    ],
)
def test_token_protects_state_changing_endpoints(
    lecture_lab: RunningLab, method: str, path: str, body: dict | None
) -> None:
    api = lecture_lab.api_url
    sim = lecture_lab.lab.sim
    before = sim.run(Settings())
    step_before = sim.snapshot.step
    missing = httpx.request(method, f"{api}{path}", json=body)
    assert missing.status_code == 401
    detail = missing.json()["detail"]
    assert "Authorization: Bearer" in detail and "X-Lab-Token" in detail
    assert missing.headers["www-authenticate"].startswith("Bearer")
    for headers in (
        {"Authorization": "Bearer not-the-token"},
        {"X-Lab-Token": TOKEN + "x"},
        {"Authorization": f"Basic {TOKEN}"},
    ):
        wrong = httpx.request(method, f"{api}{path}", json=body, headers=headers)
        assert wrong.status_code in (401, 403), headers
        assert "token" in wrong.json()["detail"]
    after = sim.run(Settings())
    assert after == before
    assert sim.snapshot.step >= step_before  # still running, not reset


def test_right_token_in_either_header_is_accepted(lecture_lab: RunningLab) -> None:
    api = lecture_lab.api_url
    bearer = {"Authorization": f"Bearer {TOKEN}"}
    paused = httpx.post(f"{api}/api/pause", headers=bearer)
    assert paused.status_code == 200 and paused.json()["status"] == "paused"
    resumed = httpx.post(f"{api}/api/resume", headers={"X-Lab-Token": TOKEN})
    assert resumed.status_code == 200 and resumed.json()["status"] != "paused"


def test_watching_stays_open_with_a_token(lecture_lab: RunningLab) -> None:
    api = lecture_lab.api_url
    for path in ("/api/state", "/api/health", "/api/controller", "/api/contacts"):
        assert httpx.get(f"{api}{path}").status_code == 200, path
    assert httpx.get(f"{api}/api/state").json()["auto_reset"] == 5.0  # --auto-reset
    assert httpx.get(f"{api}/").status_code == 200
    assert httpx.get(lecture_lab.viser_url).status_code == 200  # the 3-D view
    # the analysis computes and changes nothing: open too
    stance = {
        "contacts": [
            {
                "name": "foot",
                "position": [0, 0, 0],
                "rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                "half_extents": [0.1, 0.05],
                "friction": 0.7,
            }
        ],
        "mass": 90.0,
        "com": [0, 0, 0.9],
    }
    analysis = httpx.post(f"{api}/api/analysis/equilibrium", json=stance, timeout=30)
    assert analysis.status_code == 200 and analysis.json()["feasible"] is True


def test_the_gui_and_the_api_compare_tokens_alike(lecture_lab: RunningLab) -> None:
    lab = lecture_lab.lab
    gate = lab.view.panel.gate
    assert lab.config.token == TOKEN and TOKEN not in repr(lab.config)
    for given in (TOKEN, f" {TOKEN}\n"):
        assert gate.token_ok(given) and token_matches(given, TOKEN)
    for wrong in ("", TOKEN[:-1], TOKEN + "0", TOKEN.upper(), "é" * 12):
        assert not gate.token_ok(wrong) and not token_matches(wrong, TOKEN), wrong


def test_token_helpers() -> None:
    assert token_matches("anything", None) and not token_matches(None, TOKEN)
    assert request_token([(b"authorization", b"Bearer abc")]) == "abc"
    assert request_token([(b"x-lab-token", b" abc ")]) == "abc"
    assert request_token([(b"authorization", b"Basic abc")]) is None
    assert request_token([]) is None
    for bad in ("short", "has space inside", "x" * 300, "tab\there12"):
        with pytest.raises(CommandError, match="8 to 256"):
            validate_token(bad)
    with pytest.raises(CommandError):
        replace(LabConfig(), token="short")


def test_command_line_options(monkeypatch: pytest.MonkeyPatch) -> None:
    config = parse_args(["--token", TOKEN, "--auto-reset", "3"])
    assert config.token == TOKEN and config.auto_reset == 3.0
    monkeypatch.setenv("LAB_TOKEN", TOKEN)
    assert parse_args([]).token == TOKEN
    monkeypatch.delenv("LAB_TOKEN")
    assert parse_args([]).token is None and parse_args([]).auto_reset is None
    for argv in (
        ["--token", "short"],
        ["--auto-reset", "-1"],
        ["--realtime-factor", "1e-300"],
    ):
        with pytest.raises(SystemExit):
            parse_args(argv)


def test_behind_a_reverse_proxy(models: RobotModels) -> None:
    """--root-path makes /docs find its schema under the proxy's prefix; --view-url
    makes the landing page link the 3-D view there (escaped as a JS string)."""
    config = parse_args(["--root-path", "/s01/", "--view-url", "view/"])
    assert config.root_path == "/s01" and config.view_url == "view/"
    sim = Simulation(models, realtime_factor=0.0)
    app = create_app(sim, viser_port=8080, view_url='view/"</script>')
    with TestClient(app, root_path="/s01", base_url="http://127.0.0.1") as client:
        assert "/s01/openapi.json" in client.get("/docs").text
        landing = client.get("/").text
    assert 'a.href = "view/\\"\\u003c/script>" ||' in landing
    plain = TestClient(create_app(sim, viser_port=8123), base_url="http://127.0.0.1")
    plain = plain.get("/").text
    assert 'a.href = "" ||' in plain and ":8123/" in plain


def test_the_token_holds_behind_a_path_prefix_however_the_path_is_spelled() -> None:
    """The classroom recipe (``--root-path /s01`` and a token), as a real server
    process: uvicorn passes paths with the prefix included, and a client may spell
    them with repeated slashes or percent-encoding; none may change the lab
    without the token."""
    with LabProcess("--root-path", "/s01", env={"LAB_TOKEN": TOKEN}) as lab:
        base = lab.api_url
        for path in (
            "/api/pause",
            "/s01/api/pause",
            "//api/pause",
            "/s01//api/pause",
            "/api/%70ause",
            "/%61pi/pause",
        ):
            refused = httpx.post(f"{base}{path}")
            assert refused.status_code == 401, (path, refused.status_code)
        assert httpx.get(f"{base}/api/state").json()["status"] == "standing"
        # what the proxy forwards (it strips /s01), with the token
        ok = httpx.post(f"{base}/api/pause", headers={"X-Lab-Token": TOKEN})
        assert ok.status_code == 200 and ok.json()["status"] == "paused"
        assert httpx.post(
            f"{base}/api/analysis/equilibrium", json={"contacts": []}
        ).status_code in (200, 422)  # open (computes, changes nothing)
