"""The server path keeps the headless speed: the unpaced real-time factor of
``python -m server`` beside the headless loop's, in short windows that alternate.

* headless: ``Simulation.step`` in this process (what bench_controller's "real-time
  factor headless" row measures: everything the simulation thread does but
  publishing), ``standing``, settled; one simulation kept warm for all windows;
* server: ``python -m server --realtime-factor 0`` (its simulation process, the
  view, the API; ``standing``; nobody watching unless ``--viewers``), started once
  and kept warm. A window is ``POST /api/resume`` … ``POST /api/pause``: each
  command's answer carries the simulated time of the state it made, so the window's
  factor is (t_pause − t_resume) / (wall time between the two answers).

While one side runs the other is idle (the headless loop not stepping, the server
paused, its loop asleep), so both meet the same machine. The windows alternate in
each round (headless first in odd rounds, the server first in even ones) and are
short (``--seconds``, default 3 s), so a host whose speed drifts over a minute — this
one's moves by up to 1.5 × — changes both sides of a round alike. The ratio
server / headless per round and its median are the issue's figure (target ≥ 0.85).
``--baseline DIR`` adds, in each round, a server of another checkout (a
``git worktree`` of an older commit), also kept warm and paused in between.

Run: ``python -m benchmarks bench_server_speed`` (``--rounds 12 --seconds 3
--baseline DIR``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from pathlib import Path

import httpx
import numpy as np

from benchmarks.bench_controller import two_contact_stance
from benchmarks.lab_process import ROOT, LabProcess
from benchmarks.viewer_clients import ViewerProcess

SETTLE = 3.0
"""Unpaced seconds each side runs before the first window [s]."""
CHUNK = 50
"""Ticks the headless loop steps between looks at the clock."""
JSON = {"Content-Type": "application/json"}


class HeadlessLoop:
    """The headless loop (``standing``, settled), stepped in windows."""

    def __init__(self) -> None:
        self.sim = two_contact_stance()

    def window(self, seconds: float) -> tuple[float, float]:
        """Step for ``seconds`` of wall time: (real-time factor, CPU of this
        thread over the window [cores]), as :meth:`UnpacedServer.window`."""
        sim = self.sim
        t0, start, cpu0 = sim.data.time, time.perf_counter(), time.thread_time()
        while time.perf_counter() - start < seconds:
            sim.step(CHUNK)
        wall = time.perf_counter() - start
        return (sim.data.time - t0) / wall, (time.thread_time() - cpu0) / wall


class UnpacedServer:
    """``python -m server --realtime-factor 0``, paused between windows."""

    def __init__(self, root: Path = ROOT, viewers: int = 0) -> None:
        self.lab = LabProcess(
            "--realtime-factor", "0", "--idle-suspend", "0", root=root
        )
        self.viewers = viewers
        self.clients: ViewerProcess | None = None
        self.http: httpx.Client | None = None

    def __enter__(self) -> UnpacedServer:
        self.lab.start()
        self.http = httpx.Client(base_url=self.lab.api_url, timeout=10.0)
        self._command("/api/pause")
        return self

    def __exit__(self, *exc: object) -> None:
        if self.clients is not None:
            with contextlib.suppress(Exception):
                self.clients.results(timeout=30.0)
        if self.http is not None:
            self.http.close()
        self.lab.stop()

    def watch(self, seconds: float) -> None:
        """Start ``viewers`` viewer clients for the next ``seconds`` [s]."""
        if self.viewers:
            self.clients = ViewerProcess(
                self.lab.viser_port, self.viewers, seconds, 2.0
            )
            self.clients.start()

    def _command(self, path: str) -> tuple[float, float]:
        """(simulated time of the state the command made, wall time of its answer)."""
        assert self.http is not None
        answer = self.http.post(path, headers=JSON, content=b"{}")
        answer.raise_for_status()
        return float(answer.json()["time"]), time.perf_counter()

    def window(self, seconds: float) -> tuple[float, float]:
        """Run unpaced for ``seconds`` [s]: (real-time factor, CPU of the lab's
        processes over the window [cores])."""
        cpu0 = self.lab.cpu()
        t0, wall0 = self._command("/api/resume")
        time.sleep(seconds)
        t1, wall1 = self._command("/api/pause")
        cpu = (self.lab.cpu() - cpu0) / (wall1 - wall0)
        return (t1 - t0) / (wall1 - wall0), cpu


def server_rtf(
    seconds: float, viewers: int = 0, root: Path = ROOT
) -> tuple[float, float]:
    """One warm window of one server: (real-time factor, CPU [cores])."""
    with UnpacedServer(root, viewers) as server:
        server.watch(SETTLE + seconds + 10.0)
        server.window(SETTLE)
        return server.window(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(prog="bench_server_speed", description=__doc__)
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--viewers", type=int, default=0)
    parser.add_argument("--baseline", type=Path, default=None)
    args = parser.parse_args()
    print(
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} before; "
        f"standing, unpaced, {args.viewers} viewer(s) on the server; "
        f"{args.rounds} rounds of {args.seconds:g} s windows.\n"
    )
    base = args.baseline.resolve() if args.baseline is not None else None
    print(
        "| round | headless RTF | server RTF | server / headless | "
        "server CPU [cores] |"
        + (" baseline server RTF | baseline / headless |" if base else "")
        + "\n|---:|---:|---:|---:|---:|"
        + ("---:|---:|" if base else "")
    )
    heads, servers, ratios, base_ratios = [], [], [], []
    with contextlib.ExitStack() as stack:
        sides: dict[str, HeadlessLoop | UnpacedServer] = {
            "headless": HeadlessLoop(),
            "server": stack.enter_context(UnpacedServer(ROOT, args.viewers)),
        }
        if base is not None:
            sides["baseline"] = stack.enter_context(UnpacedServer(base, args.viewers))
        total = (args.rounds * 3 + 3) * (args.seconds + 1.0) + 30.0
        for side in sides.values():  # warm, with the viewers for the whole run
            if isinstance(side, UnpacedServer):
                side.watch(total)
            side.window(SETTLE)
        servers_first = [name for name in sides if name != "headless"][::-1]
        for k in range(args.rounds):
            # odd rounds: headless first; even rounds: the servers first (and the
            # two servers in turn)
            order = list(sides) if k % 2 == 0 else [*servers_first, "headless"]
            got = {name: sides[name].window(args.seconds) for name in order}
            head = got["headless"][0]
            serv, cpu = got["server"]
            heads.append(head)
            servers.append(serv)
            ratios.append(serv / head)
            extra = ""
            if "baseline" in got:
                old_rtf = got["baseline"][0]
                base_ratios.append(old_rtf / head)
                extra = f" {old_rtf:.2f} × | {old_rtf / head:.2f} |"
            print(
                f"| {k + 1} | {head:.2f} × | {serv:.2f} × | {serv / head:.2f} | "
                f"{cpu:.2f} |" + extra,
                flush=True,
            )
    print(
        f"| median | {np.median(heads):.2f} × | {np.median(servers):.2f} × | "
        f"{np.median(ratios):.2f} | |"
        + (f" | {np.median(base_ratios):.2f} |" if base else "")
    )


if __name__ == "__main__":
    main()
