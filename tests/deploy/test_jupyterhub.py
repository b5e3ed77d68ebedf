"""A class on JupyterHub (issue 12, point 4), for real: JupyterHub with
configurable-http-proxy, a local spawner and a test authenticator, two students.
Each logs in through the hub's form, starts their Jupyter server, and opens their
*Balance lab* (the jupyter-server-proxy entry point of pyproject.toml) through
the hub: the API, a raw viser websocket and headless Chromium, all by the hub's
URLs; neither can reach the other's lab.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from urllib.parse import quote

import httpx
import pytest

from tests.browser import chromium_browser, record_failures
from tests.deploy.hub import PASSWORD, Hub, hub_proxy_binary
from tests.deploy.processes import viser_stream

USERS = ("alice", "bob")
LAB = "balance-lab"


@dataclass
class Student:
    name: str
    client: httpx.Client
    view_path: str
    """The 3-D view's path through the hub, /user/<name>/proxy/<port>/."""


@dataclass
class Class:
    hub: Hub
    students: dict[str, Student]


def open_lab(hub: Hub, client: httpx.Client, user: str) -> str:
    """Open the lab's landing page through the hub (this starts the lab) and
    return the 3-D view's path its link names."""
    deadline = time.monotonic() + 150.0
    while True:
        page = client.get(f"/user/{user}/{LAB}/", timeout=200.0)
        if page.status_code == 200 and "Open the 3-D view" in page.text:
            break
        assert time.monotonic() < deadline, (page.status_code, page.text[-500:])
        time.sleep(1.0)
    link = re.search(r'a\.href = "([^"]+)"', page.text)
    assert link, page.text[-800:]
    relative = link.group(1)
    match = re.fullmatch(r"\.\./proxy/(\d+)/", relative)
    assert match, relative
    return f"/user/{user}/proxy/{match.group(1)}/"


@pytest.fixture(scope="module")
def classroom(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Class]:
    if hub_proxy_binary() is None:
        pytest.fail("configurable-http-proxy is missing: run `make test` (npm)")
    hub = Hub(tmp_path_factory.mktemp("hub"), USERS).start()
    clients: list[httpx.Client] = []
    try:
        students = {}
        for user in USERS:
            client = hub.login(user)
            clients.append(client)
            hub.start_server(client, user, timeout=120.0)
        for user, client in zip(USERS, clients, strict=True):
            students[user] = Student(user, client, open_lab(hub, client, user))
        yield Class(hub, students)
    except BaseException:
        print(hub.log()[-6000:])
        raise
    finally:
        for client in clients:
            client.close()
        hub.stop()


def test_the_launcher_lists_the_balance_lab(classroom: Class) -> None:
    """jupyter-server-proxy serves the entry point's launcher settings."""
    alice = classroom.students["alice"].client
    servers = alice.get("/user/alice/server-proxy/servers-info").json()[
        "server_processes"
    ]
    (lab,) = [s for s in servers if s["name"] == LAB]
    assert lab["launcher_entry"]["title"] == "Balance lab"
    assert lab["launcher_entry"]["enabled"]
    icon = alice.get(lab["launcher_entry"]["icon_url"])
    assert icon.status_code == 200 and b"<svg" in icon.content


def test_each_student_has_their_own_running_lab(classroom: Class) -> None:
    times = {}
    for name, student in classroom.students.items():
        client = student.client
        state = client.get(f"/user/{name}/{LAB}/api/state").json()
        assert state["status"] == "standing", state
        times[name] = state["time"]
        # a change through the hub: the student's own lab only
        pushed = client.post(
            f"/user/{name}/{LAB}/api/forces",
            json={
                "body": "torso",
                "force": [0.0, 10.0 * len(name), 0.0],
                "duration": 60,
            },
        )
        assert pushed.status_code == 200, pushed.text
    for name, student in classroom.students.items():
        forces = student.client.get(f"/user/{name}/{LAB}/api/forces").json()["forces"]
        assert len(forces) == 1 and forces[0]["force"][1] == 10.0 * len(name)
        cleared = student.client.delete(
            f"/user/{name}/{LAB}/api/forces", headers={"X-Requested-With": "test"}
        )
        assert cleared.status_code == 200
    docs = classroom.students["alice"].client.get(f"/user/alice/{LAB}/openapi.json")
    assert docs.status_code == 200 and "/api/state" in docs.json()["paths"]


def _cookie_header(client: httpx.Client) -> str:
    return "; ".join(f"{c.name}={c.value}" for c in client.cookies.jar)


def test_view_websocket_streams_through_the_hub(classroom: Class) -> None:
    base = classroom.hub.url.replace("http://", "ws://")
    for student in classroom.students.values():
        messages = viser_stream(
            base + student.view_path.rstrip("/"),
            seconds=5.0,
            headers={"Cookie": _cookie_header(student.client)},
        )
        # the scene backlog, then the live stream
        assert sum(len(m) for _, m in messages) > 100_000, len(messages)
        assert len([t for t, _ in messages if t > 2.0]) >= 3, student.name


def test_a_student_cannot_reach_another_students_lab(classroom: Class) -> None:
    alice = classroom.students["alice"].client
    bob = classroom.students["bob"]
    for path in (f"/user/bob/{LAB}/api/state", bob.view_path):
        answer = alice.get(path)
        assert answer.status_code == 403, (path, answer.status_code)
        assert '"joints"' not in answer.text
    bob_state = f"/user/bob/{LAB}/api/state"
    before = bob.client.get(bob_state).json()["time"]
    refused = alice.post(f"/user/bob/{LAB}/api/reset", json={})
    assert refused.status_code == 403, refused.status_code
    assert bob.client.get(bob_state).json()["time"] >= before  # not reset
    # bob's websocket with alice's cookies: the hub refuses the handshake
    base = classroom.hub.url.replace("http://", "ws://")
    with pytest.raises(Exception, match="403|302|rejected|InvalidStatus"):
        viser_stream(
            base + bob.view_path.rstrip("/"),
            seconds=2.0,
            headers={"Cookie": _cookie_header(alice)},
        )
    # and without logging in, neither lab answers
    anonymous = httpx.get(
        f"{classroom.hub.url}/user/alice/{LAB}/api/state", follow_redirects=True
    )
    assert "/hub/login" in str(anonymous.url) and '"joints"' not in anonymous.text


@pytest.mark.browser
def test_view_loads_in_chromium_through_the_hub(classroom: Class) -> None:
    hub = classroom.hub
    view = classroom.students["bob"].view_path
    with chromium_browser() as browser:
        page = browser.new_page(viewport={"width": 800, "height": 600})
        failed = record_failures(page)
        # the hub's login form, then straight on to the 3-D view (?next=)
        login = f"{hub.url}/hub/login?next={quote(view)}"
        page.goto(login, wait_until="load", timeout=60_000)
        page.fill("input[name=username]", "bob")
        page.fill("input[name=password]", PASSWORD)
        page.click("input[type=submit], button[type=submit]")
        page.wait_for_url(f"{hub.url}{view}*", timeout=90_000)
        page.locator("canvas").first.wait_for(state="attached", timeout=90_000)
        page.get_by_text("STANDING").first.wait_for(timeout=120_000)  # websocket
        page.close()
    assert not failed, failed


@pytest.mark.browser
def test_jupyterlab_shows_the_balance_lab_launcher(classroom: Class) -> None:
    """The student's JupyterLab (the hub's default URL here) shows the tile."""
    hub = classroom.hub
    with chromium_browser() as browser:
        page = browser.new_page(viewport={"width": 1024, "height": 768})
        page.goto(f"{hub.url}/hub/login?next={quote('/user/alice/lab')}")
        page.fill("input[name=username]", "alice")
        page.fill("input[name=password]", PASSWORD)
        page.click("input[type=submit], button[type=submit]")
        page.wait_for_url(f"{hub.url}/user/alice/lab*", timeout=90_000)
        tile = page.locator(".jp-LauncherCard", has_text="Balance lab")
        tile.first.wait_for(timeout=120_000)
        page.close()
