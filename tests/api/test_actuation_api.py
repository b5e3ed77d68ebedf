"""The actuation options from outside (issue 13, points 1–3): a real
``python -m server`` process on the ``contact_switching`` scenario, driven over
HTTP — ``POST /api/controller`` turns the actuation-aware sets on and off while
the loop runs, ``POST /api/analysis/equilibrium`` analyses the running robot's
stance and a stance whose limb Jacobians the client gives, and bad bodies are
refused with a message, changing nothing."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest

from benchmarks.lab_process import LabProcess

URL = "/api/analysis/equilibrium"
EYE = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


@pytest.fixture(scope="module")
def client() -> Iterator[httpx.Client]:
    with LabProcess("--idle-suspend", "0") as lab:
        with httpx.Client(base_url=lab.api_url, timeout=30.0) as http:
            yield http


def arm(levers: tuple[float, float], limits: tuple[float, float]) -> dict:
    """A two-joint limb whose vertical force at the hand has these lever arms."""
    jac = np.zeros((6, 2))
    jac[2] = levers
    jac[0] = [-0.2, -0.1]
    jac[4] = [-1.0, -1.0]
    return {
        "jacobian": jac.tolist(),
        "gravity_torque": [0.0, 0.0],
        "effort_limit": list(limits),
    }


def stance(hand_actuation: dict | None, com_x: float) -> dict[str, Any]:
    """One foot and a hand on a table 40 cm ahead: the hand must carry part of
    the weight when the CoM is ahead of the foot."""
    hand: dict[str, Any] = {
        "name": "hand",
        "position": [0.4, 0.0, 0.8],
        "rotation": EYE,
        "half_extents": [0.0, 0.0],
        "friction": 0.01,  # a slippery table: the hand pushes straight up
    }
    if hand_actuation is not None:
        hand["actuation"] = hand_actuation
    return {
        "contacts": [
            {
                "name": "foot",
                "position": [0.0, 0.0, 0.0],
                "rotation": EYE,
                "half_extents": [0.1, 0.06],
                "friction": 0.7,
            },
            hand,
        ],
        "mass": 60.0,
        "com": [com_x, 0.0, 0.9],
        "feasible_region": True,
    }


def test_given_limbs_shrink_the_feasible_region(client: httpx.Client) -> None:
    """With a weak arm (levers 0.3 and 0.2 m, limits 12 and 4 N·m: at most 20 N
    up at the hand), a CoM 20 cm ahead of the foot needs more than the arm has:
    feasible without the arm's set, infeasible with it; the region reaches less
    far forward: the moment balance about the toe of the 20 N at the hand,
    30 cm beyond it (the foot carries the rest of the weight)."""
    free = client.post(URL, json=stance(None, 0.2)).json()
    weak = client.post(URL, json=stance(arm((0.3, 0.2), (12.0, 4.0)), 0.2)).json()
    assert free["feasible"] and not weak["feasible"]
    front_free = max(x for x, _ in free["feasible_region"])
    front_weak = max(x for x, _ in weak["feasible_region"])
    # c_x m g = 0.1 (m g − f) + 0.4 f with f = 20 N
    assert front_weak == pytest.approx(0.1 + 0.3 * 20.0 / (60 * 9.81), abs=1e-3)
    assert front_free > front_weak + 0.05
    assert weak["normal_force_caps"]["hand"] is not None
    assert weak["normal_force_caps"]["hand"] < 20.0


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda b: b["contacts"][1]["actuation"].update(gravity_torque=[0.0]),
            "n joints",
        ),
        (
            lambda b: b["contacts"][1]["actuation"].update(effort_limit=[0.0, 1.0]),
            "greater than 0",
        ),
        (lambda b: b.update(method="exact"), "no actuation sets"),
        (lambda b: b.update(running_robot=True), "give no"),
        (lambda b: b.update(contacts=[]), "running_robot"),
    ],
)
def test_bad_actuation_bodies_are_refused(
    client: httpx.Client, change: Any, message: str
) -> None:
    body = stance(arm((0.3, 0.2), (12.0, 4.0)), 0.0)
    change(body)
    reply = client.post(URL, json=body)
    assert reply.status_code == 422
    assert message in reply.json()["detail"]


def test_the_running_robot_and_the_controller_option(client: httpx.Client) -> None:
    """While the loop runs: the running stance's region contains the CoM; the
    option turns on and off over HTTP; a bad value is refused, changing nothing."""
    assert client.get("/api/controller").json()["actuation_aware"] is False
    running = client.post(URL, json={"running_robot": True})
    assert running.status_code == 200, running.text
    data = running.json()
    analysed = data["stance"]
    assert all(c["actuation"] is not None for c in analysed["contacts"])
    assert data["feasible"]
    region = np.array(data["feasible_region"])
    assert len(region) >= 3
    com = np.array(analysed["com"][:2])
    edges = np.roll(region, -1, axis=0) - region
    outward = np.c_[edges[:, 1], -edges[:, 0]]
    assert np.all(np.sum((com - region) * outward, axis=1) < 0)  # inside
    reply = client.post("/api/controller", json={"actuation_aware": "yes"})
    assert reply.status_code == 422
    assert client.get("/api/controller").json()["actuation_aware"] is False
    reply = client.post("/api/controller", json={"actuation_aware": True})
    assert reply.status_code == 200, reply.text
    assert reply.json()["actuation_aware"] is True
    t0 = client.get("/api/state").json()["time"]
    time.sleep(1.5)
    state = client.get("/api/state").json()
    assert state["time"] > t0 and state["status"] == "standing"
    caps = state["controller"]["normal_force_caps"]
    assert set(caps) == set(state["controller"]["balancing"])
    assert all(v is None or (math.isfinite(v) and v > 0) for v in caps.values())
    reply = client.post("/api/controller", json={"actuation_aware": False})
    assert reply.json()["actuation_aware"] is False
