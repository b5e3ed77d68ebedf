"""A client cannot fill the lab's log or its memory through the 3-D view's door:
garbage websocket frames are logged a few times a minute at most
(server/core/log_limits.py), upgrades of another viser version are refused before
viser prints a line for each, a huge frame closes its connection, and the lab keeps
running.

From outside: one real lab process; 200 websocket connections that each send one
byte viser cannot decode (each makes the websocket library log an error with a
traceback), 200 that offer another viser version, and frames of 8 MiB.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import httpx
import pytest
import viser
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from benchmarks.lab_process import LabProcess
from server.core.log_limits import RateLimit
from server.view.origin_check import MAX_CLIENT_FRAME_BYTES
from tests.view.raw_viewer import RawViewer, open_socket

FRAMES = 200


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess() as lab:
        yield lab


def test_garbage_frames_do_not_flood_the_log(lab: LabProcess) -> None:
    before = lab.log()
    for _ in range(FRAMES):
        try:
            socket = open_socket(lab.viser_port)
            socket.send(b"\x00")
            socket.close(timeout=0.5)
        except Exception:  # noqa: BLE001 - the server may close first
            pass
    assert httpx.get(f"{lab.api_url}/api/health", timeout=10).status_code == 200
    log = lab.log()[len(before) :]
    failures = log.count("connection handler failed")
    assert 1 <= failures <= 6, failures  # seen, then limited (5 a minute)
    assert log.count("Traceback") <= 6
    assert len(log) < 20_000, len(log)


def test_the_rate_limit_passes_a_burst_then_reports_what_it_dropped() -> None:
    limit = RateLimit(burst=3, period=0.2)

    def record(message: str) -> logging.LogRecord:
        return logging.LogRecord("x", logging.ERROR, __file__, 1, message, (), None)

    passed = [limit.filter(record(f"m{i}")) for i in range(10)]
    assert passed == [True] * 3 + [False] * 7 and limit.dropped == 7
    import time

    time.sleep(0.25)
    later = record("again")
    assert limit.filter(later) and later.msg.startswith("[7 similar records dropped")


def test_other_viser_versions_are_refused_without_a_line_each(lab: LabProcess) -> None:
    """viser printed "Version mismatch" for every such upgrade (to standard output,
    outside the log limits): 800 lines a second from one script."""
    out_before, log_before = len(lab.output()), len(lab.log())
    for _ in range(FRAMES):
        with pytest.raises(InvalidStatus) as refused:
            connect(
                f"ws://127.0.0.1:{lab.viser_port}",
                subprotocols=["viser-v0.0.1"],  # type: ignore[list-item]
                open_timeout=10,
            )
        assert refused.value.response.status_code == 400
    assert f"viser-v{viser.__version__}" in refused.value.response.body.decode()
    assert "Version mismatch" not in lab.output()[out_before:]
    assert lab.log()[log_before:].count("another viser version") <= 5
    # this version still connects and is served
    viewer = RawViewer(lab.viser_port)  # waits for the scene's replay to end
    viewer.close()
    assert any(m.get("type") == "ReplayDoneMessage" for m in viewer.snapshot())


def test_a_huge_frame_closes_its_connection_and_costs_no_memory(
    lab: LabProcess,
) -> None:
    """viser takes frames up to 50 MiB; 24 of them had left the view process 2 GiB
    larger. A frame over MAX_CLIENT_FRAME_BYTES closes its connection (1009)."""
    blob = b"\xc1" * (8 * MAX_CLIENT_FRAME_BYTES)
    rss_before = lab.rss()
    for _ in range(12):
        socket = open_socket(lab.viser_port)
        with pytest.raises(ConnectionClosed) as closed:
            socket.send(blob)
            for _ in range(10_000):  # what the server sends until it closes
                socket.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
        socket.close()
    grown = lab.rss() - rss_before
    assert grown < 8 * MAX_CLIENT_FRAME_BYTES * 4, grown  # 12 × 8 MiB were sent
    assert httpx.get(f"{lab.api_url}/api/health", timeout=10).status_code == 200
