"""Where the lecture token comes from, the checks at start, and where it never goes.

Every test runs ``python -m server`` as a process. An empty token — from
``LAB_TOKEN=""``, ``--token ""``, an empty file or an empty line on standard input —
is refused with exit code 2 (a lab meant to be protected must not start open); a
lab listening beyond the loopback interface without a token warns loudly on
stderr; a token read from a file never shows in the processes' environments or
command lines, their logs, the API or the 3-D view's websocket stream; a token
given in LAB_TOKEN does not reach the simulation process.
"""

from __future__ import annotations

import secrets
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from benchmarks.lab_process import LabProcess, process_tree
from tests.deploy.processes import ROOT, clean_environment, viser_stream

WARNING_WORDS = ("WITHOUT a lecture token", "ANYONE ON THE NETWORK", "drive the robot")


def run_server(
    *args: str, env: dict[str, str] | None = None, stdin: str = ""
) -> subprocess.CompletedProcess[str]:
    """``python -m server ARGS`` to its end (a refusal ends it at once)."""
    return subprocess.run(
        [sys.executable, "-m", "server", "--api-port", "1", "--viser-port", "1", *args],
        cwd=ROOT,
        env=clean_environment(**(env or {})),
        input=stdin,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("case", "source"),
    [
        ("environment", "$LAB_TOKEN"),
        ("flag", "--token"),
        ("empty file", "--token-file"),
        ("file with an empty first line", "--token-file"),
        ("no line on stdin", "--token-stdin"),
        ("empty line on stdin", "--token-stdin"),
    ],
)
def test_an_empty_token_is_refused_at_start(
    case: str, source: str, tmp_path: Path
) -> None:
    token_file = tmp_path / "token"
    env: dict[str, str] = {}
    stdin = ""
    if case == "environment":
        env["LAB_TOKEN"], args = "", ()
    elif case == "flag":
        args = ("--token", "")
    elif case.endswith("file"):
        token_file.write_text("")
        args = ("--token-file", str(token_file))
    elif case == "file with an empty first line":
        token_file.write_text("\nlecture-token-on-line-2\n")
        args = ("--token-file", str(token_file))
    else:
        stdin = "" if case.startswith("no line") else "\n"
        args = ("--token-stdin",)
    done = run_server(*args, env=env, stdin=stdin)
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    last = done.stderr.strip().splitlines()[-1]
    assert source in last and "empty" in last and "8 to 256" in last, last
    assert "Balance lab up" not in done.stderr


def test_unreadable_and_conflicting_token_sources_are_refused(tmp_path: Path) -> None:
    missing = run_server("--token-file", str(tmp_path / "nowhere"))
    assert missing.returncode == 2 and "cannot read the token file" in missing.stderr
    short = tmp_path / "short"
    short.write_text("shrt7\n")
    too_short = run_server("--token-file", str(short))
    assert too_short.returncode == 2 and "8 to 256" in too_short.stderr
    assert "shrt7" not in too_short.stderr  # never quoted
    both = run_server("--token-file", str(short), "--token-stdin", stdin="x" * 12)
    assert both.returncode == 2 and "not allowed with" in both.stderr


def lan_address() -> str | None:
    """This machine's address on its network (the interface of the default route),
    or None if it has none but the loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.connect(("10.255.255.255", 1))  # UDP: picks a route, sends nothing
        except OSError:
            return None
        address = sock.getsockname()[0]
    return None if address.startswith("127.") else address


@pytest.mark.parametrize("host", ["0.0.0.0", "lan", "127.0.0.1"])
def test_listening_beyond_loopback_without_a_token_warns(host: str) -> None:
    if host == "lan":
        address = lan_address()
        if address is None:
            pytest.skip("this machine has no network address besides the loopback")
        host = address
    with LabProcess(log_level="info", host=host) as lab:
        assert httpx.get(f"{lab.api_url}/api/state", timeout=10).status_code == 200
        stderr = lab.log()
    if host == "127.0.0.1":
        assert not any(word in stderr for word in WARNING_WORDS), stderr[-2000:]
        return
    warning = [line for line in stderr.splitlines() if line.startswith("WARNING")]
    assert len(warning) >= 4, stderr[-2000:]
    text = "\n".join(warning)
    assert all(word in text for word in WARNING_WORDS), text
    assert host in text and str(lab.api_port) in text and str(lab.viser_port) in text


def process_texts(pid: int) -> dict[str, bytes]:
    """The environment and command line the kernel shows for ``pid`` and each of
    its descendants (what the same user and root can read in /proc)."""
    texts = {}
    for p in process_tree(pid):
        for what in ("environ", "cmdline"):
            texts[f"{p}/{what}"] = Path(f"/proc/{p}/{what}").read_bytes()
    return texts


def test_a_token_from_a_file_appears_nowhere(tmp_path: Path) -> None:
    token = secrets.token_urlsafe(18)
    token_file = tmp_path / "token"
    token_file.write_text(token + "\n")
    token_file.chmod(0o600)
    lab = LabProcess("--token-file", str(token_file), log_level="info", host="0.0.0.0")
    seen: dict[str, bytes] = {}
    with lab:
        api = lab.api_url
        # the token works (it was read), a wrong one and none are refused
        ok = httpx.post(f"{api}/api/pause", headers={"X-Lab-Token": token})
        assert ok.status_code == 200, ok.text
        assert httpx.post(f"{api}/api/resume").status_code == 401
        wrong = httpx.post(f"{api}/api/resume", headers={"X-Lab-Token": token[::-1]})
        assert wrong.status_code == 403
        resumed = httpx.post(
            f"{api}/api/resume", headers={"Authorization": f"Bearer {token}"}
        )
        assert resumed.status_code == 200
        for path in ("/api/state", "/api/controller", "/", "/docs", "/openapi.json"):
            response = httpx.get(f"{api}{path}", timeout=10)
            assert response.status_code == 200, path
            seen[f"GET {path}"] = response.content
        messages = viser_stream(lab.viser_url, seconds=5.0)
        assert sum(len(m) for _, m in messages) > 100_000  # GUI, scene, stream
        seen["viser stream"] = b"".join(m for _, m in messages)
        processes = process_texts(lab.pid)
        assert len(processes) >= 4, processes.keys()  # the server and its simulation
        seen.update(processes)
    logs = lab.output()
    assert "Balance lab up" in logs  # the log is the lab's (info level)
    assert not any(word in logs for word in WARNING_WORDS)  # 0.0.0.0, with a token
    seen["stdout + stderr"] = logs.encode()
    leaks = [where for where, text in seen.items() if token.encode() in text]
    assert not leaks, f"the token appears in {leaks}"


def test_a_token_in_the_environment_does_not_reach_the_simulation() -> None:
    token = secrets.token_urlsafe(18)
    with LabProcess(log_level="info", env={"LAB_TOKEN": token}) as lab:
        ok = httpx.post(f"{lab.api_url}/api/pause", headers={"X-Lab-Token": token})
        assert ok.status_code == 200, ok.text  # the token was taken from LAB_TOKEN
        children = process_tree(lab.pid)[1:]
        assert children, "no simulation process"
        for pid in children:
            environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            assert not any(e.startswith(b"LAB_TOKEN=") for e in environ), pid
            assert token.encode() not in b"\0".join(environ), pid
        # the server itself overwrote the value where the kernel shows it
        server = Path(f"/proc/{lab.pid}/environ").read_bytes()
        assert token.encode() not in server
