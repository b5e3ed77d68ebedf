"""The lab as a separate server process (``python -m server``), as deployed.

Load, soak and capacity measurements drive a real server process over HTTP and
websockets, so their clients' cost stays out of its GIL and its memory (RSS, from
/proc) is the server's alone.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
MALLOC_ARENAS = "2"
"""glibc malloc arenas, as the README's container settings set them: with the
default (8 per core) each API worker thread may get its own arena and the RSS
climbs by steps for many minutes (measured: +19 % over 9 rounds of all scenarios
with the default, +12 % with 2, same live Python objects)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` and its threads [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_bytes(pid: int) -> int:
    """Resident set size of process ``pid`` [bytes] (Linux /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


def process_tree(pid: int) -> list[int]:
    """``pid`` and its descendants (the simulation runs in a child of the server)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for task in Path(f"/proc/{p}/task").glob("*/children"):
            try:
                todo.extend(int(c) for c in task.read_text().split())
            except OSError:  # the task ended meanwhile
                pass
    return out


def _alive_sum(measure: Callable[[int], float], pid: int) -> float:
    total = 0.0
    for p in process_tree(pid):
        try:
            total += measure(p)
        except (OSError, RuntimeError):  # ended meanwhile
            pass
    return total


def stop_process(proc: subprocess.Popen | None, timeout: float = 15.0) -> None:
    """SIGTERM ``proc``; after ``timeout`` SIGKILL it and the children it left
    (a simulation process of a killed server)."""
    if proc is None or proc.poll() is not None:
        return
    children = process_tree(proc.pid)[1:]
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


class LabProcess:
    """``python -m server`` on free ports; a context manager that stops it.

    ``host``: the ``--host`` to bind (default: the server's, 127.0.0.1);
    ``stdin_text``: written to its standard input (``--token-stdin``). Its
    environment is this one without ``LAB_TOKEN`` (a lab gets a token only when
    given one), plus ``env``. Standard output and error go to files, never a pipe
    a chatty server could fill. ``root``: the checkout whose server runs (another
    one, e.g. a ``git worktree`` of an older commit, compares layouts in one run).
    """

    def __init__(
        self,
        *args: str,
        log_level: str = "warning",
        env: dict[str, str] | None = None,
        host: str | None = None,
        stdin_text: str | None = None,
        root: Path = ROOT,
    ) -> None:
        self.api_port = free_port()
        self.viser_port = free_port()
        reach = "127.0.0.1" if host in (None, "0.0.0.0") else host
        self.api_url = f"http://{reach}:{self.api_port}"
        self.viser_url = f"ws://{reach}:{self.viser_port}"
        self.args = [
            sys.executable,
            "-m",
            "server",
            "--api-port",
            str(self.api_port),
            "--viser-port",
            str(self.viser_port),
            "--log-level",
            log_level,
            *(("--host", host) if host is not None else ()),
            *args,
        ]
        self.env = dict(env or {})
        """Extra environment variables (e.g. ``LAB_TOKEN``)."""
        self.stdin_text = stdin_text
        self.root = Path(root)
        self.proc: subprocess.Popen | None = None
        self._log = tempfile.TemporaryFile()
        self._out = tempfile.TemporaryFile()

    def start(self, timeout: float = 90.0) -> LabProcess:
        inherited = {k: v for k, v in os.environ.items() if k != "LAB_TOKEN"}
        if self.root != ROOT:  # its own code first
            path = os.pathsep.join(
                filter(None, (str(self.root), os.environ.get("PYTHONPATH")))
            )
            inherited["PYTHONPATH"] = path
        self.proc = subprocess.Popen(
            self.args,
            cwd=self.root,
            stdout=self._out,
            stderr=self._log,
            stdin=subprocess.PIPE if self.stdin_text is not None else None,
            env={
                **inherited,
                "PYTHONUNBUFFERED": "1",
                "MALLOC_ARENA_MAX": os.environ.get("MALLOC_ARENA_MAX", MALLOC_ARENAS),
                **self.env,
            },
        )
        if self.stdin_text is not None:
            assert self.proc.stdin is not None
            self.proc.stdin.write(self.stdin_text.encode())
            self.proc.stdin.close()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(
                    f"server exited ({self.proc.returncode}): {self.log()[-2000:]}"
                )
            try:
                if httpx.get(f"{self.api_url}/api/health", timeout=1.0).is_success:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"server did not come up within {timeout:.0f} s")

    @property
    def pid(self) -> int:
        assert self.proc is not None
        return self.proc.pid

    def rss(self) -> int:
        """RSS of the server and its simulation process [bytes]."""
        return int(_alive_sum(rss_bytes, self.pid))

    def cpu(self) -> float:
        """CPU time of the server and its simulation process [s]."""
        return _alive_sum(cpu_seconds, self.pid)

    def cpu_by_pid(self) -> dict[int, tuple[str, float]]:
        """Role and CPU time [s] of each process of the lab's tree alive now: the
        server (``server``), its simulation process (``simulation``, comm
        lab-simulation) and the rest (``other``: analysis workers)."""
        out: dict[int, tuple[str, float]] = {}
        for pid in process_tree(self.pid):
            try:
                comm = Path(f"/proc/{pid}/comm").read_text().strip()
                cpu = cpu_seconds(pid)
            except OSError:  # ended meanwhile
                continue
            role = (
                "server"
                if pid == self.pid
                else "simulation"
                if comm == "lab-simulation"
                else "other"
            )
            out[pid] = (role, cpu)
        return out

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log(self) -> str:
        """The server's stderr so far (its log)."""
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def output(self) -> str:
        """Everything the server wrote so far: standard output, then its log."""
        self._out.seek(0)
        return self._out.read().decode(errors="replace") + self.log()

    def stop(self, timeout: float = 15.0) -> str:
        """SIGTERM, wait, kill if needed; the server's log."""
        stop_process(self.proc, timeout)
        return self.log()

    def __enter__(self) -> LabProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def cpu_by_role(
    before: dict[int, tuple[str, float]], after: dict[int, tuple[str, float]]
) -> dict[str, float]:
    """CPU time [s] each role took between two :meth:`LabProcess.cpu_by_pid`
    readings, process by process: a process that ended in between is left out
    (it cannot make a role's time negative), one that started counts in full."""
    out = {"server": 0.0, "simulation": 0.0, "other": 0.0}
    for pid, (role, cpu) in after.items():
        out[role] += cpu - before.get(pid, (role, 0.0))[1]
    return out
