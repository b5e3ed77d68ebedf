"""The simulation in its own process (server/sim/process.py), for real: a
child process with MuJoCo, Pinocchio and the controller, driven through the same
interface the views and the API use. The rest of the suite drives it through the
API and the browser (the labs of tests/conftest.py run it this way)."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api.routes import create_app
from server.core.errors import CommandError, LoadInProgress, SimulationUnavailable
from server.sim.commands import (
    AddForce,
    ClearForces,
    Command,
    ConfigureController,
    LoadScenario,
    Reset,
    SetPaused,
    SetRealtimeFactor,
)
from server.sim.handle import SimulationHandle
from server.sim.loop import Simulation
from server.sim.process import MAX_IN_FLIGHT, SimulationProcess
from tests.sim_helpers import process_alive
from tests.sim_helpers import wait_until as wait_for

# Commands of these tests only: they read what the API does not expose. They are
# module-level dataclasses, so the child unpickles them by reference, like the
# lab's own commands.


@dataclass(frozen=True)
class Pid(Command[int]):
    def apply(self, sim: Simulation) -> int:
        return os.getpid()


@dataclass(frozen=True)
class Settings(Command[tuple]):
    def apply(self, sim: Simulation) -> tuple:
        return (len(sim.forces.active), sim.target_rtf, sim.paused)


@dataclass(frozen=True)
class StepCount(Command[int]):
    def apply(self, sim: Simulation) -> int:
        return sim.step_count


@dataclass(frozen=True)
class ChildView(Command[Any]):
    def apply(self, sim: Simulation) -> Any:
        return sim.controller_view()


@dataclass(frozen=True)
class Slow(Command[float]):
    """Holds the simulation thread for ``seconds``."""

    seconds: float = 1.0

    def apply(self, sim: Simulation) -> float:
        time.sleep(self.seconds)
        return self.seconds


@dataclass(frozen=True)
class Answer(Command[int]):
    def apply(self, sim: Simulation) -> int:
        return 41 + 1


@pytest.fixture(scope="module")
def proc() -> Iterator[SimulationProcess]:
    sim = SimulationProcess("standing")
    sim.start()
    yield sim
    sim.stop()


def test_the_simulation_runs_in_another_process_at_real_time(
    proc: SimulationProcess,
) -> None:
    assert isinstance(proc, SimulationHandle)
    assert proc.run(Pid()) == proc.pid != os.getpid()
    t0, w0 = proc.snapshot.time, time.monotonic()
    assert wait_for(lambda: proc.snapshot.time > t0 + 1.0)
    rate = (proc.snapshot.time - t0) / (time.monotonic() - w0)
    # paced: never ahead of the wall clock (unpaced it runs at 3–6 × here); how
    # far behind depends on the machine's load (0.63 × seen in a full CI run), so
    # no lower bound but "it runs" — speed is for the benchmarks
    assert rate < 1.3 and proc.running, rate
    assert proc.snapshot.target_realtime_factor == 1.0
    assert proc.snapshot.status == "standing"


def test_a_command_returns_its_result_and_the_state_it_made(
    proc: SimulationProcess,
) -> None:
    assert proc.run(AddForce("torso", (20.0, 0.0, 0.0))) is None
    # the reply follows the snapshot the command published: read-your-writes
    assert [f.body for f in proc.snapshot.forces] == ["torso"]
    proc.run(ClearForces())
    assert proc.snapshot.forces == ()


def test_a_refused_command_raises_its_own_error_and_changes_nothing(
    proc: SimulationProcess,
) -> None:
    before = proc.run(Settings())
    with pytest.raises(CommandError, match="Unknown body 'nope'; valid"):
        proc.run(AddForce("nope", (1.0, 0.0, 0.0)))
    valid = r"realtime_factor must be 0 .* \[0\.01, 100\]"
    with pytest.raises(CommandError, match=valid):
        proc.run(SetRealtimeFactor(float("nan")))
    assert proc.run(Settings()) == before
    assert proc.running


def test_the_controller_view_matches_the_child_and_keeps_its_giwc(
    proc: SimulationProcess,
) -> None:
    view = proc.controller_view()
    child = proc.run(ChildView())
    assert view.key()[:6] == child.key()[:6] and view.active
    assert view.balancing == ("left_foot", "right_foot")
    assert np.array_equal(view.giwc.A, child.giwc.A)
    time.sleep(0.2)  # many forwarded snapshots later: the same object
    assert proc.controller_view().giwc is view.giwc
    # a new view (mode, gains) without a new stance keeps the GIWC object too
    proc.run(ConfigureController(mode="com_compliance"))
    assert proc.controller_view().mode == "com_compliance"
    assert proc.controller_view().giwc is view.giwc
    proc.run(ConfigureController(gains=(("com_stiffness_xy", 900.0),)))
    assert proc.controller_view().gains.com_stiffness_xy == 900.0
    assert proc.controller_view().giwc is view.giwc
    proc.run(Reset())  # the scenario's own mode and gains, same stance
    assert proc.controller_view().mode == "giwc"


def test_every_reply_follows_the_state_its_command_made(
    proc: SimulationProcess,
) -> None:
    try:
        for k in range(40):
            paused = k % 2 == 0
            proc.run(SetPaused(paused))
            assert (proc.snapshot.status == "paused") == paused, k
    finally:
        proc.run(SetPaused(False))


class TwoArgumentError(Exception):
    """Pickles, but does not unpickle (its __init__ wants two arguments)."""

    def __init__(self, a: str, b: str) -> None:
        super().__init__(f"{a} and {b}")


@dataclass(frozen=True)
class RaiseTwo(Command[None]):
    def apply(self, sim: Simulation) -> None:
        raise TwoArgumentError("this", "that")


class Unreadable:
    """Pickles in the child; unpickling it raises (in the parent)."""

    def __reduce__(self) -> tuple:
        return (_explode, ())


def _explode() -> None:
    raise RuntimeError("cannot be rebuilt")


@dataclass(frozen=True)
class MakeUnreadable(Command[Any]):
    def apply(self, sim: Simulation) -> Any:
        return Unreadable()


def test_results_and_errors_that_cannot_travel_fail_only_their_command(
    proc: SimulationProcess,
) -> None:
    with pytest.raises(CommandError, match="TwoArgumentError: this and that"):
        proc.run(RaiseTwo())
    with pytest.raises(CommandError, match="unreadable reply.*cannot be rebuilt"):
        proc.run(MakeUnreadable())
    with pytest.raises(CommandError, match="not a command"):
        proc.run(42)  # type: ignore[arg-type]
    assert proc.run(Answer()) == 42  # the reader goes on
    t0 = proc.snapshot.time
    assert wait_for(lambda: proc.snapshot.time > t0 + 0.1)


def test_loading_a_scenario_sends_its_scene_as_data(proc: SimulationProcess) -> None:
    version = proc.scene_description.version
    proc.run(LoadScenario("table_push"), timeout=60.0)
    scene = proc.scene_description
    assert proc.snapshot.scenario == "table_push" and scene.version == version + 1
    assert "table" in proc.snapshot.body_names
    assert scene.nbody == len(proc.snapshot.body_names)
    assert scene.scenario.name == "table_push"
    assert any(n.link == "table" and n.vertices is not None for n in scene.nodes)
    proc.run(LoadScenario("standing"), timeout=60.0)
    assert proc.snapshot.scenario == "standing"


def test_a_dead_child_is_restarted_on_its_scenario(proc: SimulationProcess) -> None:
    proc.run(LoadScenario("table_push"), timeout=60.0)
    restarts, old = proc.restarts, proc.pid
    assert old is not None
    os.kill(old, signal.SIGKILL)
    assert wait_for(lambda: not proc.ready, 10.0)
    with pytest.raises(SimulationUnavailable, match="restarting; retry"):
        proc.run(Reset())  # refused at once, never queued
    # the API says so too (a new child takes seconds to import and load)
    api = TestClient(create_app(proc), base_url="http://127.0.0.1")
    down = api.post("/api/reset", json={})
    assert down.status_code == 503 and "retry" in down.json()["detail"]
    assert api.get("/api/health").status_code == 503
    assert wait_for(lambda: proc.restarts == restarts + 1 and proc.running, 60.0)
    assert api.get("/api/health").json()["status"] == "ok"
    assert proc.pid != old and proc.snapshot.scenario == "table_push"
    t0 = proc.snapshot.time
    assert wait_for(lambda: proc.snapshot.time > t0 + 0.3)
    assert proc.run(Pid()) == proc.pid
    assert proc.run(StepCount()) > 0  # the refused reset never ran


def test_stop_during_a_restart_leaves_no_process() -> None:
    sim = SimulationProcess("standing")
    sim.start()
    first = sim.pid
    assert first is not None
    os.kill(first, signal.SIGKILL)
    assert wait_for(lambda: sim.pid != first, 10.0)  # the new child is starting
    second = sim.pid
    sim.stop()
    assert wait_for(lambda: not process_alive(second), 10.0) and not sim.running


def test_the_in_process_simulation_offers_the_same_view(models) -> None:  # noqa: ANN001
    sim = Simulation(models, realtime_factor=0.0)
    view = sim.controller_view()
    assert view.balancing == ("left_foot", "right_foot") and view.active
    assert view.giwc is sim.balance_controller.potential.giwc
    assert isinstance(sim, SimulationHandle)


@dataclass(frozen=True)
class EndTheThread(Command[None]):
    """Ends the simulation thread (a BaseException is no fault the loop catches):
    what an unforeseen failure would do, with the process still alive."""

    def apply(self, sim: Simulation) -> None:
        raise SystemExit("injected: the simulation thread ends")


def test_a_simulation_thread_that_ends_is_noticed_and_restarted() -> None:
    sim = SimulationProcess("standing")
    sim.start()
    api = TestClient(create_app(sim), base_url="http://127.0.0.1")
    try:
        assert wait_for(lambda: sim.running, 10.0)
        restarts, pid = sim.restarts, sim.pid
        with pytest.raises(Exception):  # noqa: B017 - its caller only times out
            sim.run(EndTheThread(), timeout=0.5)
        # at once (a second on a quiet machine; 5 s allowed for a loaded CI):
        # health and state say the simulation does not run
        assert wait_for(lambda: api.get("/api/health").status_code == 503, 5.0)
        assert api.get("/api/state").json()["status"] == "stopped"
        # then the parent kills the silent child and starts a new one
        assert wait_for(lambda: sim.restarts == restarts + 1 and sim.running, 60.0)
        assert sim.pid != pid and process_alive(sim.pid)
        assert api.get("/api/health").json()["status"] == "ok"
        assert api.get("/api/state").json()["status"] == "standing"
    finally:
        sim.stop()


def test_a_silent_child_is_waited_for_then_replaced() -> None:
    """A child that says nothing for a while (here: stopped with SIGSTOP, as a
    starved process on a loaded machine would be) is not killed before
    SILENCE_LIMIT; one that stays silent longer is killed and replaced."""
    from server.sim.process import SILENCE_LIMIT, STALL_LIMIT

    sim = SimulationProcess("standing")
    sim.start()
    try:
        assert wait_for(lambda: sim.running, 60.0)
        restarts, pid = sim.restarts, sim.pid
        assert pid is not None
        os.kill(pid, signal.SIGSTOP)
        time.sleep(3 * STALL_LIMIT)  # silent three times the thread's stall limit
        os.kill(pid, signal.SIGCONT)
        time.sleep(1.0)
        assert sim.pid == pid and sim.restarts == restarts and sim.running
        os.kill(pid, signal.SIGSTOP)  # now for good
        stopped = time.monotonic()
        assert wait_for(lambda: sim.pid != pid, SILENCE_LIMIT + 10.0)
        assert time.monotonic() - stopped >= SILENCE_LIMIT - 0.5
        assert wait_for(lambda: sim.running and sim.restarts == restarts + 1, 60.0)
        assert not process_alive(pid)
    finally:
        sim.stop()


def test_a_paused_child_is_not_taken_for_a_dead_one(proc: SimulationProcess) -> None:
    """Paused, the state does not change, but the child keeps saying it runs."""
    restarts = proc.restarts
    proc.run(SetPaused(True))
    try:
        time.sleep(2.5)
        assert proc.running and proc.restarts == restarts
    finally:
        proc.run(SetPaused(False))


def test_at_most_max_in_flight_commands_wait_for_the_child(
    proc: SimulationProcess,
) -> None:
    """MAX_IN_FLIGHT slow commands fill the pipe; one more fails at once with a
    clear message (never queued behind them, never run), and once they are
    answered commands run again."""
    results: list[object] = []
    with ThreadPoolExecutor(MAX_IN_FLIGHT) as pool:
        futures = [pool.submit(proc.run, Slow(0.4), 10.0) for _ in range(MAX_IN_FLIGHT)]
        time.sleep(0.2)  # all sent (each thread sends at once); the first runs
        start = time.monotonic()
        with pytest.raises(SimulationUnavailable, match="commands are already"):
            proc.run(Answer())
        assert time.monotonic() - start < 0.5
        results = [f.result() for f in futures]
    assert results == [0.4] * MAX_IN_FLIGHT
    assert proc.run(Answer()) == 42


@pytest.mark.parametrize("where", ["child process", "this process"])
def test_one_scenario_load_at_a_time_through_the_handle(
    where: str,
    proc: SimulationProcess,
    models,  # noqa: ANN001
) -> None:
    """Whoever asks (the API, a viewer's button), a second load while one runs is
    refused at once with LoadInProgress (the API's 409), and changes nothing; once
    the first is done, loads run again."""
    sim: SimulationHandle = (
        proc if where == "child process" else Simulation(models, realtime_factor=1.0)
    )
    if where == "this process":
        sim.start()
    try:
        first: list[BaseException | None] = []

        def load() -> None:
            try:
                sim.run(LoadScenario("table_push"), timeout=60.0)
                first.append(None)
            except BaseException as exc:  # noqa: BLE001 - reported below
                first.append(exc)

        loader = threading.Thread(target=load)
        loader.start()
        deadline = time.monotonic() + 10
        while not sim.loads.current and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.005)
        start = time.monotonic()
        with pytest.raises(LoadInProgress, match="'table_push' is being loaded"):
            sim.run(LoadScenario("box_carry"), timeout=60.0)
        assert time.monotonic() - start < 0.5  # at once, not after the first
        loader.join()
        assert first == [None]
        assert sim.snapshot.scenario == "table_push"
        sim.run(LoadScenario("standing"), timeout=60.0)  # free again
        assert sim.snapshot.scenario == "standing"
    finally:
        if where == "this process":
            sim.stop()
