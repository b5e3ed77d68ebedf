"""Every costly request is bounded — checked from outside, against ``python -m
server`` as a real process (benchmarks/lab_process.py), with real HTTP clients.

* analyses run in a worker process with a time limit; when the workers are busy
  and the queue is full the answer is 429 at once; the lab keeps its pace;
* at most 16 external forces; ``GET /api/contacts`` shared by concurrent callers;
  one scenario load at a time (409); at most 8 commands in flight to the
  simulation process (503 at once beyond).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import pytest

from benchmarks.lab_process import LabProcess, process_tree
from server.api.analysis_pool import WORKER_NAME
from server.sim.external_forces import MAX_FORCES
from server.sim.process import MAX_IN_FLIGHT

JSON = {"content-type": "application/json"}
EYE = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def rot_z(angle: float) -> list[list[float]]:
    c, s = math.cos(angle), math.sin(angle)
    return [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]


def capped_stance(n: int) -> dict[str, Any]:
    """n yawed rectangles around a circle, each with a force cap: the stance whose
    GIWC took 70 s of CPU for n = 8 (server/api/analysis.py)."""
    contacts = []
    for i in range(n):
        a = 2 * math.pi * i / n
        r = 0.15 + 0.05 * (i % 2)
        contacts.append(
            {
                "name": f"c{i}",
                "position": [r * math.cos(a), r * math.sin(a), 0.0],
                "rotation": rot_z(0.3 * i + 0.1),
                "half_extents": [0.1, 0.06],
                "friction": 0.7,
                "max_normal_force": 600.0,
            }
        )
    return {"contacts": contacts, "mass": 90.0, "com": [0.0, 0.0, 0.9]}


def analysis_workers(server_pid: int) -> list[int]:
    """The analysis worker processes under the server (by their process name)."""
    out = []
    for pid in process_tree(server_pid)[1:]:
        try:
            if Path(f"/proc/{pid}/comm").read_text().strip() == WORKER_NAME:
                out.append(pid)
        except OSError:  # ended meanwhile
            pass
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as running:
        yield running


def state(lab: LabProcess) -> dict[str, Any]:
    response = httpx.get(f"{lab.api_url}/api/state", timeout=10.0)
    assert response.status_code == 200
    return response.json()


# --- analyses -------------------------------------------------------------------


def test_the_analysis_limits_are_in_the_schema_and_enforced(lab: LabProcess) -> None:
    api = lab.api_url
    schema = httpx.get(f"{api}/openapi.json").json()
    request = schema["components"]["schemas"]["EquilibriumRequest"]
    limits = request["x-limits"]
    assert request["properties"]["contacts"]["maxItems"] == limits["contacts"] == 8
    assert "at most 4 of them with max_normal_force" in str(request)
    responses = schema["paths"]["/api/analysis/equilibrium"]["post"]["responses"]
    assert {"422", "429", "504"} <= set(responses)
    bounded = limits["contacts_with_max_normal_force"]
    ok = httpx.post(
        f"{api}/api/analysis/equilibrium", json=capped_stance(bounded), timeout=60
    )
    assert ok.status_code == 200, ok.text
    t0 = time.monotonic()
    over = httpx.post(
        f"{api}/api/analysis/equilibrium", json=capped_stance(bounded + 1), timeout=60
    )
    assert over.status_code == 422 and time.monotonic() - t0 < 2.0
    assert f"at most {bounded} contacts may have max_normal_force" in over.text
    nine = capped_stance(2)
    nine["contacts"] = [dict(nine["contacts"][0], name=f"c{i}") for i in range(9)]
    for c in nine["contacts"]:
        c["max_normal_force"] = None
    too_many = httpx.post(f"{api}/api/analysis/equilibrium", json=nine)
    assert too_many.status_code == 422 and "at most 8" in too_many.text


def test_heavy_analyses_are_stopped_and_never_stall_the_lab() -> None:
    """The issue's case, with the contact limit raised so that the requests are
    heavy (8 capped contacts: over a minute of CPU each): 3 at once against one
    worker and a queue of one. One is refused at once (429, Retry-After); the
    others are stopped at the time limit (504) and their workers killed; all the
    while /api/health and /api/state answer within 1 s and simulated time keeps
    its pace."""
    timeout = 4.0
    env = {
        "LAB_ANALYSIS_MAX_BOUNDED_CONTACTS": "8",
        "LAB_ANALYSIS_TIMEOUT": str(timeout),
        "LAB_ANALYSIS_WORKERS": "1",
        "LAB_ANALYSIS_QUEUE": "1",
    }
    with LabProcess(env=env) as lab:
        api = lab.api_url
        t0, w0 = state(lab)["time"], time.monotonic()
        time.sleep(2.0)
        baseline = (state(lab)["time"] - t0) / (time.monotonic() - w0)

        answers: list[tuple[int, float, httpx.Response]] = []
        lock = threading.Lock()

        def analyse(i: int) -> None:
            start = time.monotonic()
            r = httpx.post(
                f"{api}/api/analysis/equilibrium", json=capped_stance(8), timeout=120
            )
            with lock:
                answers.append((i, time.monotonic() - start, r))

        threads = [threading.Thread(target=analyse, args=(i,)) for i in range(3)]
        poll_times: list[float] = []
        seen_workers: set[int] = set()
        t1, w1 = state(lab)["time"], time.monotonic()
        for th in threads:
            th.start()
        with httpx.Client(base_url=api, timeout=10.0) as client:
            while any(th.is_alive() for th in threads):
                for path in ("/api/health", "/api/state"):
                    start = time.monotonic()
                    assert client.get(path).status_code == 200
                    poll_times.append(time.monotonic() - start)
                seen_workers.update(analysis_workers(lab.pid))
                time.sleep(0.1)
            t2, w2 = client.get("/api/state").json()["time"], time.monotonic()
        for th in threads:
            th.join()
        during = (t2 - t1) / (w2 - w1)

        codes = sorted(r.status_code for _, _, r in answers)
        assert codes == [429, 504, 504], [(c, r.text[:200]) for _, c, r in answers]
        busy = next((d, r) for _, d, r in answers if r.status_code == 429)
        assert busy[0] < 1.0, busy  # at once
        assert int(busy[1].headers["retry-after"]) >= 1
        assert "busy" in busy[1].json()["detail"]
        for d, r in ((d, r) for _, d, r in answers if r.status_code == 504):
            assert f"longer than {timeout:g} s" in r.json()["detail"]
            assert d < 3 * timeout + 30.0, d  # queued behind the first: two limits
        assert max(poll_times) < 1.0, sorted(poll_times)[-5:]
        # the killed workers are gone (their CPU released), none left running
        assert seen_workers, "no analysis worker was ever seen"
        deadline = time.monotonic() + 5.0
        while any(alive(p) for p in seen_workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in seen_workers if alive(p)]
        assert analysis_workers(lab.pid) == []
        # the simulation kept its pace (the machine is shared: against its own
        # pace just before, with a generous margin)
        assert during > 0.6 * baseline, (during, baseline)
        # and the lab still analyses: a new worker starts for the next request
        two_feet = capped_stance(2)
        again = httpx.post(f"{api}/api/analysis/equilibrium", json=two_feet, timeout=60)
        assert again.status_code == 200, again.text
        assert "Traceback" not in lab.log()


# --- forces, contacts, scenarios, the command pipe -------------------------------


def test_the_number_of_forces_is_capped(lab: LabProcess) -> None:
    api = lab.api_url
    assert httpx.delete(f"{api}/api/forces", headers=JSON).status_code == 200
    try:
        for i in range(MAX_FORCES):
            r = httpx.post(
                f"{api}/api/forces",
                json={"body": "torso", "force": [0.1 * (i + 1), 0.0, 0.0]},
            )
            assert r.status_code == 200, r.text
        before = state(lab)["forces"]
        assert len(before) == MAX_FORCES
        over = httpx.post(
            f"{api}/api/forces", json={"body": "torso", "force": [1.0, 0.0, 0.0]}
        )
        assert over.status_code == 422
        assert f"at most {MAX_FORCES} external forces" in over.json()["detail"]
        assert state(lab)["forces"] == before  # nothing changed
    finally:
        httpx.delete(f"{api}/api/forces", headers=JSON)
    assert state(lab)["forces"] == []


def test_concurrent_contact_pollers_share_one_computation(lab: LabProcess) -> None:
    api = lab.api_url
    assert httpx.get(f"{api}/api/contacts", timeout=60).status_code == 200  # warm
    # a state-changing request makes the cached answer stale
    assert httpx.post(f"{api}/api/resume", json={}).status_code == 200
    before = httpx.get(f"{api}/api/contacts", timeout=60).json()["computation"]
    assert httpx.post(f"{api}/api/resume", json={}).status_code == 200
    barrier = threading.Barrier(20)

    def poll(_: int) -> int:
        with httpx.Client(timeout=60) as client:
            barrier.wait()
            response = client.get(f"{api}/api/contacts")
        assert response.status_code == 200
        return response.json()["computation"]

    with ThreadPoolExecutor(20) as pool:
        numbers = list(pool.map(poll, range(20)))
    # all 20 answers come from computations after the change, and the 20
    # concurrent callers caused at most 2 (one, unless 0.1 s of simulated time
    # passed while the first was being computed)
    assert min(numbers) > before
    assert max(numbers) - before <= 2, numbers
    assert len(set(numbers)) <= 2, numbers


def test_one_scenario_load_at_a_time(lab: LabProcess) -> None:
    api = lab.api_url
    barrier = threading.Barrier(5)

    def load(_: int) -> tuple[int, float, str]:
        with httpx.Client(timeout=120) as client:
            barrier.wait()
            start = time.monotonic()
            r = client.post(f"{api}/api/scenario", json={"name": "table_push"})
        return r.status_code, time.monotonic() - start, r.text

    try:
        with ThreadPoolExecutor(5) as pool:
            results = list(pool.map(load, range(5)))
        codes = sorted(code for code, _, _ in results)
        assert codes == [200, 409, 409, 409, 409], results
        for code, took, text in results:
            if code == 409:
                assert took < 2.0 and "one scenario load at a time" in text, text
        assert state(lab)["scenario"] == "table_push"
    finally:
        reply = httpx.post(
            f"{api}/api/scenario", json={"name": "standing"}, timeout=120
        )
        assert reply.status_code == 200, reply.text


def test_the_command_pipe_is_bounded_and_never_blocks_a_caller(
    lab: LabProcess,
) -> None:
    """While a scenario load holds the simulation thread for seconds, 24 more
    commands arrive at once: at most MAX_IN_FLIGHT wait for it (they run after it,
    or give up after their own 5 s, 503 "retry"), the others get 503 at once with
    a clear message; no caller hangs."""
    api = lab.api_url
    results: list[tuple[int, float, str]] = []
    loaded: list[httpx.Response] = []
    lock = threading.Lock()

    def load(name: str) -> None:
        r = httpx.post(f"{api}/api/scenario", json={"name": name}, timeout=120)
        loaded.append(r)

    def pause(_: int) -> None:
        with httpx.Client(timeout=120) as client:
            start = time.monotonic()
            r = client.post(f"{api}/api/pause", json={})
        with lock:
            results.append((r.status_code, time.monotonic() - start, r.text))

    busy = f"{MAX_IN_FLIGHT} commands are already waiting"
    try:
        # the load must hold the simulation thread when the pauses arrive: they
        # are sent right behind it (a load of a model built before takes a
        # fraction of a second); if it was done before they came, every pause
        # just runs (200, fast) and the case is tried again
        for attempt in range(6):
            results.clear()
            loaded.clear()
            name = ("table_push", "box_carry")[attempt % 2]
            loader = threading.Thread(target=load, args=(name,))
            loader.start()
            time.sleep(0.02)  # the load goes first
            with ThreadPoolExecutor(24) as pool:
                list(pool.map(pause, range(24)))
            loader.join()
            assert loaded and loaded[0].status_code == 200, loaded[0].text
            if any(code != 200 for code, _, _ in results):
                break
        at_once = [(t, text) for code, t, text in results if busy in text]
        # the load holds one place: at most MAX_IN_FLIGHT - 1 pauses wait behind
        # it (pauses that arrive after it ends run at once); the others are
        # refused at once
        waited = [t for _, t, text in results if busy not in text and t > 1.0]
        assert at_once and len(waited) <= MAX_IN_FLIGHT - 1, results
        assert all(t < 2.0 for t, _ in at_once), at_once  # never queued
        assert all(code in (200, 503) for code, _, _ in results), results
        assert all(t < 30.0 for _, t, _ in results), results  # nobody hangs
    finally:
        httpx.post(f"{api}/api/scenario", json={"name": "standing"}, timeout=120)
        httpx.post(f"{api}/api/resume", json={})
    assert state(lab)["status"] == "standing"
