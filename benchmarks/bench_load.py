"""Load and soak: the lab under many viewers and API clients, and over a long run.

:func:`measure_load` — the issue's load case: a real server process
(``python -m server``, target real-time factor 1) with ``viewers`` real websocket
viewers of its viser server (benchmarks/viewer_clients.py, another process) for
``seconds``, plus ``rate`` API requests per second from this process (mostly
``GET /api/state``, some contacts, controller, small pushes and analyses). It
samples the real-time factor through ``GET /api/state`` (``realtime_factor``,
measured by the simulation over 0.5 s) and the server's RSS every second, and
returns one dict of figures. ``make bench`` can call it.

:func:`soak` — long simulated time at maximum speed (``--realtime-factor 0``,
``--auto-reset 1``) with random pushes, contact switches, controller modes,
resets and scenario changes through the API; returns crash / error / memory
figures. Memory growth is measured from after a warm-up in which every scenario
was loaded once (first loads allocate caches that are kept).

Run: ``python -m benchmarks bench_load`` (defaults: 20 viewers, 50 requests/s,
60 s) or ``python -m benchmarks.bench_load --soak 600``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np

from benchmarks.lab_process import LabProcess
from benchmarks.viewer_clients import ViewerProcess

VIEWER_WARMUP = 6.0
"""Seconds for the viewers to connect and receive the scene backlog [s]."""
RTF_SAMPLE_PERIOD = 0.5
"""Real-time-factor sampling period [s] (the lab measures it over 0.5 s)."""
RSS_SAMPLE_PERIOD = 1.0
"""[s]"""
API_WORKERS = 4
"""Threads sharing the request rate, so one slow answer does not stall it."""
SOAK_SCENARIO_PERIOD = 15.0
"""A long soak changes the scenario at least this often [s of wall time]."""
MIB = 1024 * 1024
STANCE = {
    "contacts": [
        {
            "name": foot,
            "position": [0.0, y, 0.0],
            "rotation": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            "half_extents": [0.105, 0.065],
            "friction": 0.7,
            "min_normal_force": 50.0,
        }
        for foot, y in (("left_foot", 0.085), ("right_foot", -0.085))
    ],
    "mass": 90.3,
    "com": [0.0, 0.0, 0.88],
}
"""A two-feet stance for ``POST /api/analysis/equilibrium``."""


def _request_mix(rng: random.Random) -> tuple[str, str, dict[str, Any] | None]:
    """One API request, drawn like a class of students would send them."""
    r = rng.random()
    if r < 0.70:
        return "GET", "/api/state", None
    if r < 0.80:
        return "GET", "/api/contacts", None
    if r < 0.86:
        return "GET", "/api/controller", None
    if r < 0.92:
        return "GET", "/api/forces", None
    if r < 0.96:  # ~2 small pushes per second: the robot moves, the stream flows
        hand = rng.choice(["left_hand", "right_hand"])
        force = [rng.uniform(-20, 20), rng.uniform(-20, 20), 0.0]
        return "POST", "/api/forces", {"body": hand, "force": force, "duration": 0.2}
    return "POST", "/api/analysis/equilibrium", STANCE


def _warm_up(api_url: str) -> None:
    """Each kind of request of :func:`_request_mix` once, before memory is
    measured: the first ``GET /api/contacts`` builds the candidate stances' GIWCs
    (≈ 27 MiB in the simulation process, once), which is start-up, not growth."""
    rng = random.Random(1)
    seen: set[tuple[str, str]] = set()
    with httpx.Client(base_url=api_url, timeout=30.0) as client:
        for _ in range(500):
            method, path, body = _request_mix(rng)
            if (method, path) not in seen:
                seen.add((method, path))
                client.request(method, path, json=body)
            if len(seen) == 6:
                break
    time.sleep(1.0)


class _Sampler(threading.Thread):
    """Calls ``sample()`` every ``period`` seconds until stopped."""

    def __init__(self, period: float, sample: Callable[[], None]) -> None:
        super().__init__(daemon=True)
        self.period = period
        self.sample = sample
        self.halt = threading.Event()

    def run(self) -> None:
        next_t = time.monotonic()
        while not self.halt.is_set():
            try:
                self.sample()
            except Exception:  # a missed sample is not a result
                pass
            next_t += self.period
            self.halt.wait(max(0.0, next_t - time.monotonic()))


def _api_load(url: str, rate: float, seconds: float, seed: int) -> dict[str, Any]:
    """``rate`` requests/s for ``seconds`` from API_WORKERS threads."""
    latencies: list[float] = []
    statuses: list[int] = []
    failures: list[str] = []
    limited: list[str] = []
    """Paths answered 429 (the analysis pool full: its designed answer)."""
    lock = threading.Lock()
    start = time.monotonic() + 0.1
    end = start + seconds

    def worker(i: int) -> None:
        rng = random.Random(seed * 100 + i)
        interval = API_WORKERS / rate
        next_t = start + i / rate
        with httpx.Client(base_url=url, timeout=10.0) as client:
            while next_t < end:
                delay = next_t - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                method, path, body = _request_mix(rng)
                t0 = time.perf_counter()
                try:
                    response = client.request(method, path, json=body)
                    status = response.status_code
                except httpx.HTTPError as exc:
                    status = -1
                    with lock:
                        failures.append(f"{method} {path}: {exc!r}")
                latency = time.perf_counter() - t0
                with lock:
                    latencies.append(latency)
                    statuses.append(status)
                    if status == 429:  # a bound at work (analyses): counted apart
                        limited.append(path)
                    elif status >= 400:
                        failures.append(f"{method} {path}: {status}")
                next_t += interval

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(API_WORKERS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    lat = np.array(latencies or [math.nan]) * 1e3
    codes = np.array(statuses or [0])
    return {
        "requests": len(statuses),
        "rate_achieved": len(statuses) / seconds,
        "http_5xx_or_failed": int(np.sum((codes >= 500) | (codes < 0))),
        "http_4xx": int(np.sum((codes >= 400) & (codes < 500) & (codes != 429))),
        "http_429": len(limited),
        "http_429_paths": sorted(set(limited)),
        "latency_median_ms": float(np.median(lat)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "failures": failures[:10],
    }


def _rss_summary(rss: list[int]) -> dict[str, float]:
    if len(rss) < 2:
        return {"rss_start_mib": math.nan, "rss_end_mib": math.nan}
    start, end = rss[0], rss[-1]
    slope = np.polyfit(np.arange(len(rss)) * RSS_SAMPLE_PERIOD, np.array(rss), 1)[0]
    return {
        "rss_start_mib": start / MIB,
        "rss_end_mib": end / MIB,
        "rss_max_mib": max(rss) / MIB,
        "rss_growth_pct": 100.0 * (end - start) / start,
        "rss_slope_mib_per_min": 60.0 * slope / MIB,
    }


def measure_load(
    viewers: int = 20,
    rate: float = 50.0,
    seconds: float = 60.0,
    seed: int = 0,
    server_args: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The lab under ``viewers`` websocket viewers and ``rate`` API requests/s.

    Returns the real-time factor (median, p10, min of 0.5 s samples through
    ``/api/state``), viewers connected and dropped, request counts, errors and
    latencies, the server's RSS at the start and end of the window [MiB] and its
    growth [%], whether the robot fell, and whether the server survived.
    """
    load_before = os.getloadavg()[0]
    with LabProcess(*server_args) as lab:
        viewer_proc = ViewerProcess(
            lab.viser_port, viewers, VIEWER_WARMUP + seconds + 2.0, VIEWER_WARMUP
        )
        if viewers:
            viewer_proc.start()
        time.sleep(VIEWER_WARMUP)
        _warm_up(lab.api_url)
        rtf: list[float] = []
        fallen: list[str] = []
        rss: list[int] = []
        state = httpx.Client(base_url=lab.api_url, timeout=10.0)

        def sample_rtf() -> None:
            snap = state.get("/api/state").json()
            rtf.append(float(snap["realtime_factor"]))
            if snap["status"] == "fallen":
                fallen.append(f"t = {snap['time']:.1f} s: {snap['fall_reason']}")

        samplers = [
            _Sampler(RTF_SAMPLE_PERIOD, sample_rtf),
            _Sampler(RSS_SAMPLE_PERIOD, lambda: rss.append(lab.rss())),
        ]
        for s in samplers:
            s.start()
        cpu0, wall0 = lab.cpu(), time.monotonic()
        api = _api_load(lab.api_url, rate, seconds, seed)
        cpu_share = (lab.cpu() - cpu0) / (time.monotonic() - wall0)
        for s in samplers:
            s.halt.set()
            s.join()
        state.close()
        stats = viewer_proc.results() if viewers else []
        alive = lab.alive()
        log = lab.stop()
    window = np.array(rtf[1:] or [math.nan])  # the first window saw the warm-up
    dropped = [v.dropped for v in stats if v.dropped is not None]
    received = [v.received_bytes for v in stats] or [0]
    return {
        "viewers": viewers,
        "viewers_connected": sum(v.connected for v in stats),
        "viewers_dropped": len(dropped),
        "drop_reasons": dropped[:5],
        "viewer_messages_min": min((v.messages for v in stats), default=0),
        "kib_per_viewer_s": float(np.median(received)) / seconds / 1024.0,
        "rate_target": rate,
        **api,
        "seconds": seconds,
        "rtf_median": float(np.median(window)),
        "rtf_p10": float(np.percentile(window, 10)),
        "rtf_min": float(np.min(window)),
        "rtf_samples": len(window),
        "server_cpu_cores": cpu_share,
        "fallen": bool(fallen),
        "fall_reasons": sorted(set(fallen))[:3],
        **_rss_summary(rss),
        "server_alive": alive,
        "server_log_errors": sum("ERROR" in line for line in log.splitlines()),
        "load_average_before": load_before,
    }


def soak(
    seconds: float = 30.0, seed: int = 0, scenarios: list[str] | None = None
) -> dict[str, Any]:
    """Random use at maximum speed for ``seconds`` after a warm-up; figures.

    ``scenarios``: the ones to switch between (default: all of GET /api/scenarios).
    """
    rng = random.Random(seed)
    errors: list[str] = []
    actions: dict[str, int] = {}
    sim_seconds = 0.0
    with LabProcess("--realtime-factor", "0", "--auto-reset", "1") as lab:
        client = httpx.Client(base_url=lab.api_url, timeout=60.0)

        def call(method: str, path: str, body: Any = None) -> httpx.Response:
            response = client.request(method, path, json=body)
            if response.status_code >= 500:
                errors.append(f"{method} {path}: {response.status_code}")
            return response

        names = scenarios or [
            s["name"] for s in call("GET", "/api/scenarios").json()["scenarios"]
        ]
        for name in names:  # warm-up: each model built once
            call("POST", "/api/scenario", {"name": name})
        call("POST", "/api/scenario", {"name": "standing"})
        # and the analysis worker up (it starts in the background with the
        # server, and is part of the server's memory from then on)
        call("POST", "/api/analysis/equilibrium", STANCE)
        time.sleep(1.0)
        rss = [lab.rss()]
        last_time = call("GET", "/api/state").json()["time"]
        start = time.monotonic()
        scenario_period = min(seconds / 4, SOAK_SCENARIO_PERIOD)
        next_scenario = start + scenario_period
        while time.monotonic() - start < seconds:
            r = rng.random()
            if time.monotonic() >= next_scenario:
                action = "scenario"
                call("POST", "/api/scenario", {"name": rng.choice(names)})
                next_scenario += scenario_period
                rss.append(lab.rss())
            elif r < 0.45:
                action = "push"
                body = rng.choice(["torso", "pelvis", "left_hand", "right_hand"])
                force = [rng.uniform(-400, 400), rng.uniform(-400, 400), 0.0]
                call(
                    "POST",
                    "/api/forces",
                    {"body": body, "force": force, "duration": rng.uniform(0.05, 0.4)},
                )
            elif r < 0.65:
                action = "switch"
                contacts = call("GET", "/api/contacts").json()
                options = [
                    c["configuration"]
                    for c in contacts.get("configurations", [])
                    if c.get("reachable")
                ]
                if options:
                    config = rng.choice(options)
                    call("POST", "/api/contacts/switch", {"configuration": config})
            elif r < 0.75:
                action = "mode"
                mode = rng.choice(["giwc", "com_compliance"])
                call("POST", "/api/controller", {"mode": mode})
            elif r < 0.80:
                action = "reset"
                call("POST", "/api/reset", {})
            else:
                action = "watch"
            actions[action] = actions.get(action, 0) + 1
            t = call("GET", "/api/state").json()["time"]
            sim_seconds += t - last_time if t >= last_time else t
            last_time = t
            time.sleep(rng.uniform(0.02, 0.1))
        final = call("GET", "/api/state").json()
        health = call("GET", "/api/health").json()
        rss.append(lab.rss())
        client.close()
        alive = lab.alive()
        log = lab.stop()
    return {
        "seconds": seconds,
        "simulated_seconds": sim_seconds,
        "actions": actions,
        "http_5xx": len(errors),
        "errors": errors[:10],
        "server_alive": alive,
        "health": health.get("status"),
        "final_status": final["status"],
        "faults": final.get("faults", {}),
        "finite": all(
            math.isfinite(x) for x in [*final["com"], *final["base"]["position"]]
        ),
        "rss_start_mib": rss[0] / MIB,
        "rss_end_mib": rss[-1] / MIB,
        "rss_max_mib": max(rss) / MIB,
        "rss_growth_pct": 100.0 * (rss[-1] - rss[0]) / rss[0],
        "server_log_tracebacks": log.count("Traceback"),
    }


def load_table_row(result: dict[str, Any]) -> str:
    """One markdown row of a :func:`measure_load` result."""
    r = result
    verdict = (
        "ok"
        if r["rtf_median"] >= 1.0 * 0.98  # the lab's own 0.5 s window: ±2 %
        and r["viewers_dropped"] == 0
        and r["http_5xx_or_failed"] == 0
        and r.get("rss_growth_pct", 0) < 10
        else "NOT MET"
    )
    return (
        f"| {r['viewers']} | {r['rate_achieved']:.1f} | {r['rtf_median']:.3f} | "
        f"{r['rtf_p10']:.3f} | {r['rtf_min']:.3f} | "
        f"{r['viewers_connected']}/{r['viewers']} | {r['viewers_dropped']} | "
        f"{r['http_5xx_or_failed']} | {r['latency_median_ms']:.1f} | "
        f"{r['latency_p99_ms']:.1f} | {r['rss_start_mib']:.0f} → "
        f"{r['rss_end_mib']:.0f} ({r['rss_growth_pct']:+.1f} %) | {verdict} |"
    )


LOAD_TABLE_HEADER = (
    "| viewers | API req/s | RTF median | RTF p10 | RTF min | connected | dropped | "
    "5xx/failed | latency median [ms] | p99 [ms] | server RSS [MiB] | verdict |\n"
    "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_load", description=__doc__)
    parser.add_argument("--viewers", type=int, default=20)
    parser.add_argument("--rate", type=float, default=50.0, help="API requests/s")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument(
        "--soak", type=float, default=None, metavar="SECONDS", help="run a soak"
    )
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before.\n")
    if args.soak is not None:
        r = soak(args.soak)
        for key, value in r.items():
            print(f"- {key}: {value}")
        return
    r = measure_load(args.viewers, args.rate, args.seconds)
    print(LOAD_TABLE_HEADER)
    print(load_table_row(r), flush=True)
    if r["drop_reasons"] or r["failures"]:
        print(f"\ndrops: {r['drop_reasons']}\nfailures: {r['failures']}")


if __name__ == "__main__":
    main()
