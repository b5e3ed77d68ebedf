"""A client cannot fill the lab's log: garbage websocket frames are logged a few
times a minute at most (server/core/log_limits.py), and the lab keeps running.

From outside: a real lab process; 200 websocket connections that each send one
byte viser cannot decode (each makes the websocket library log an error with a
traceback).
"""

from __future__ import annotations

import logging

import httpx

from benchmarks.lab_process import LabProcess
from server.core.log_limits import RateLimit
from tests.view.raw_viewer import open_socket

FRAMES = 200


def test_garbage_frames_do_not_flood_the_log() -> None:
    with LabProcess() as lab:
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
