"""The 3-D view's GUI holds against any websocket client (server/view/gui_guard.py,
server/view/origin_check.py).

A real lab runs as a process (``python -m server`` in lecture mode); raw websocket
clients send viser's own messages, as a script or a modified browser could: values
for locked controls, properties other than ``value``, out-of-range and ill-typed
values, clicks; browsers' ``Origin`` headers. What the other viewers receive, what
a late joiner is sent as the current state, and what acts in the simulation
(``GET /api/state``) show what the server accepted.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import httpx
import pytest
from viser._messages import ShareUrlRequest
from websockets.exceptions import InvalidStatus

from benchmarks.lab_process import LabProcess
from tests.view.raw_viewer import RawViewer, open_socket

TOKEN = "guard-test-token-42"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PROXY_HOST = "lab.example.org"
QUIET = 2.0
"""How long [s] a viewer is watched for a change that must not come (the server
broadcasts within 50 ms; generous for a loaded machine)."""


@pytest.fixture(scope="module")
def lab() -> Iterator[LabProcess]:
    with LabProcess(
        "--allowed-origin", PROXY_HOST, env={"LAB_TOKEN": TOKEN}
    ) as running:
        yield running


@pytest.fixture
def viewers(lab: LabProcess) -> Iterator[tuple[RawViewer, RawViewer, RawViewer]]:
    """(holder, stranger, watcher): the holder typed the token into its own
    field, the stranger did not, the watcher only watches. The lab is reset and
    the forces cleared afterwards."""
    holder, stranger, watcher = (RawViewer(lab.viser_port) for _ in range(3))
    field = holder.uuid("Lecture token")
    mark = holder.mark()
    holder.update(field, value=TOKEN)
    holder.wait_for(  # the gate unlocked it: its own "enabled" updates
        lambda m: (
            m.get("type") == "GuiUpdateMessage"
            and m["updates"].get("disabled") is False
        ),
        after=mark,
    )
    yield holder, stranger, watcher
    for viewer in (holder, stranger, watcher):
        viewer.close()
    httpx.delete(f"{lab.api_url}/api/forces", headers=AUTH, timeout=10)
    httpx.post(f"{lab.api_url}/api/reset", headers=AUTH, timeout=10)
    # the next test starts from rest: the sliders followed the reset
    wait_until(lambda: late_value(lab, "Fx [N]") == 0.0)


def is_value_update(message: dict, uuid: str) -> bool:
    """A value update of ``uuid`` (the gate also sends an authorised viewer its
    own "enabled" updates, every second)."""
    return (
        message.get("type") == "GuiUpdateMessage"
        and message.get("uuid") == uuid
        and "value" in message["updates"]
    )


def state(lab: LabProcess) -> dict:
    return httpx.get(f"{lab.api_url}/api/state", timeout=10).json()


def gui_forces(lab: LabProcess) -> list[dict]:
    return [f for f in state(lab)["forces"] if f["source"].startswith("gui:")]


def late_value(lab: LabProcess, label: str) -> object:
    """The value a viewer connecting now is shown: the server-side value."""
    late = RawViewer(lab.viser_port)
    try:
        return late.value_of(late.uuid(label))
    finally:
        late.close()


def late_props(lab: LabProcess, uuids: tuple[str, ...]) -> dict[str, dict]:
    """The properties (all but the value) a viewer connecting now is shown for
    each element of ``uuids``: their creation, then every update, merged."""
    late = RawViewer(lab.viser_port)
    try:
        props: dict[str, dict] = {uuid: {} for uuid in uuids}
        for message in late.snapshot():
            uuid = message.get("uuid")
            if uuid in props:
                props[uuid].update(message.get("props") or {})
                props[uuid].update(message.get("updates") or {})
                props[uuid].pop("value", None)
        return props
    finally:
        late.close()


def wait_until(check, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        time.sleep(0.1)


def test_locked_viewer_value_is_refused_before_anyone_sees_it(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    holder, stranger, watcher = viewers
    fx = stranger.uuid("Fx [N]")
    before = stranger.value_of(fx)
    mark, seen = stranger.mark(), watcher.mark()
    stranger.update(fx, value=444.0)
    # the sender alone is sent the value back, and told why
    revert = stranger.wait_for(
        lambda m: is_value_update(m, fx),
        after=mark,
    )
    assert revert["updates"] == {"value": before}
    assert any("locked" in n["title"] for n in stranger.notices(mark))
    time.sleep(QUIET)
    assert all(u.get("value") != 444.0 for u in watcher.updates_of(fx, seen))
    assert late_value(lab, "Fx [N]") == before
    # the token holder's next Apply uses the server-side value, not 444
    holder.update(holder.uuid("Apply force"), value=True)
    time.sleep(1.0)
    assert all(f["force"][0] != 444.0 for f in state(lab)["forces"])


def test_update_before_hello_is_dropped(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    """A connection that never sent its camera message: viser would set the value
    and broadcast it without running any callback."""
    holder, _, watcher = viewers
    fx = watcher.uuid("Fx [N]")
    seen = watcher.mark()
    import msgspec
    from viser._messages import GuiUpdateMessage

    with open_socket(lab.viser_port) as silent:
        silent.send(
            msgspec.msgpack.encode(
                GuiUpdateMessage(fx, {"value": 333.0}).as_serializable_dict()
            )
        )
        time.sleep(QUIET)
    assert watcher.updates_of(fx, seen) == []
    assert late_value(lab, "Fx [N]") != 333.0


def test_locked_viewer_clicks_are_refused(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    _, stranger, _ = viewers
    t0 = state(lab)["time"]
    mark = stranger.mark()
    stranger.update(stranger.uuid("25 kg box in the hands"), value=True)
    stranger.update(stranger.uuid("Reset"), value=True)
    stranger.update(stranger.uuid("Pause"), value=True)
    time.sleep(QUIET)
    after = state(lab)
    assert not any(f["source"] == "preset:hands" for f in after["forces"])
    assert after["status"] != "paused"
    assert after["time"] > t0  # not reset (time would start over from 0)
    assert len([n for n in stranger.notices(mark) if "locked" in n["title"]]) >= 3


def test_only_values_reach_the_controls(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    holder, stranger, watcher = viewers
    fx, apply = holder.uuid("Fx [N]"), holder.uuid("Apply force")
    props_before = late_props(lab, (fx, apply))
    seen = watcher.mark()
    # the token holder may change values, but nothing else, of shared controls
    holder.update(apply, disabled=True)
    holder.update(fx, update_cb="nothing")
    holder.update(fx, label="hacked", value=20.0)
    stranger.update(fx, label="hacked too")
    stranger.update(apply, disabled=True, visible=False)
    time.sleep(QUIET)
    updates = watcher.updates_of(fx, seen) + watcher.updates_of(apply, seen)
    assert updates == [{"value": 20.0}]
    # a viewer connecting now is shown the same controls as before, bar the value
    assert late_props(lab, (fx, apply)) == props_before
    # the callbacks are intact: the value applied (Apply while sliding), the
    # Apply button still applies
    wait_until(lambda: [f["force"] for f in gui_forces(lab)] == [[20.0, 0.0, 0.0]])
    holder.update(holder.uuid("Apply while sliding"), value=False)
    holder.update(holder.uuid("Fy [N]"), value=10.0)
    time.sleep(1.0)
    assert [f["force"] for f in gui_forces(lab)] == [[20.0, 0.0, 0.0]]
    holder.update(apply, value=True)
    wait_until(lambda: [f["force"] for f in gui_forces(lab)] == [[20.0, 10.0, 0.0]])
    holder.update(holder.uuid("Apply while sliding"), value=True)


def test_token_holder_changes_a_control_for_everyone(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    holder, _, watcher = viewers
    fx = holder.uuid("Fx [N]")
    seen = watcher.mark()
    holder.update(fx, value=30.0)
    watcher.wait_for_value(fx, 30.0, after=seen)
    wait_until(lambda: [f["force"] for f in gui_forces(lab)] == [[30.0, 0.0, 0.0]])
    assert late_value(lab, "Fx [N]") == 30.0


@pytest.mark.parametrize(
    ("label", "bad", "named"),
    [
        ("Fx [N]", 99999.0, "[-500, 500]"),
        ("Fx [N]", -501, "[-500, 500]"),
        ("Fx [N]", math.nan, "[-500, 500]"),
        ("Fx [N]", math.inf, "[-500, 500]"),
        ("Fx [N]", "12", "[-500, 500]"),
        ("Fx [N]", True, "[-500, 500]"),
        ("Speed (real-time factor)", 1000.0, "[0, 4]"),
        ("Duration [s]", -1.0, "[0, 60]"),
        ("Body", "nowhere", "right_hand"),
        ("Mode", "fly", "com_compliance"),
        ("Apply while sliding", 1, "true or false"),
    ],
)
def test_bad_values_are_refused_for_everyone(
    lab: LabProcess,
    viewers: tuple[RawViewer, RawViewer, RawViewer],
    label: str,
    bad: object,
    named: str,
) -> None:
    holder, _, watcher = viewers
    uuid = holder.uuid(label)
    before = holder.value_of(uuid)
    first = state(lab)
    mark, seen = holder.mark(), watcher.mark()
    holder.update(uuid, value=bad)
    revert = holder.wait_for(
        lambda m: is_value_update(m, uuid),
        after=mark,
    )
    assert revert["updates"] == {"value": before}
    notice = holder.wait_for(
        lambda m: m.get("type") == "NotificationShowMessage", after=mark
    )["props"]
    assert label in notice["title"] and named in notice["body"]
    time.sleep(1.0)
    assert watcher.updates_of(uuid, seen) == []
    assert late_value(lab, label) == before
    now = state(lab)
    assert now["controller"]["mode"] == first["controller"]["mode"]
    assert now["target_realtime_factor"] == first["target_realtime_factor"]
    assert now["forces"] == first["forces"]


def test_sliders_show_the_forces_that_act_after_reset_and_load(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    holder, _, watcher = viewers
    fx = holder.uuid("Fx [N]")
    for undo in (
        lambda: httpx.post(f"{lab.api_url}/api/reset", headers=AUTH, timeout=10),
        lambda: httpx.post(
            f"{lab.api_url}/api/scenario",
            headers=AUTH,
            json={"name": "standing"},
            timeout=90,
        ),
        lambda: holder.update(holder.uuid("Reset"), value=True),
    ):
        holder.update(fx, value=-50.0)
        wait_until(lambda: [f["force"] for f in gui_forces(lab)] == [[-50.0, 0, 0]])
        wait_until(lambda: watcher.value_of(fx) == -50.0)
        seen = watcher.mark()
        response = undo()
        if response is not None:
            response.raise_for_status()
        wait_until(lambda: gui_forces(lab) == [])
        # the sliders follow what acts: nothing
        watcher.wait_for_value(fx, 0.0, after=seen)
        assert late_value(lab, "Fx [N]") == 0.0


def test_speed_slider_shows_a_speed_set_by_the_api(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    _, _, watcher = viewers
    speed = watcher.uuid("Speed (real-time factor)")
    seen = watcher.mark()
    simulation = f"{lab.api_url}/api/simulation"
    try:
        httpx.post(simulation, headers=AUTH, json={"realtime_factor": 10}, timeout=10)
        watcher.wait_for_value(speed, 10.0, after=seen)
        assert late_props(lab, (speed,))[speed]["max"] == 10.0
    finally:
        httpx.post(simulation, headers=AUTH, json={"realtime_factor": 1}, timeout=10)
    wait_until(lambda: late_props(lab, (speed,))[speed]["max"] == 4.0)
    assert late_value(lab, "Speed (real-time factor)") == 1.0


def test_a_force_that_ends_by_itself_zeroes_the_sliders(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    holder, _, watcher = viewers
    fx = holder.uuid("Fx [N]")
    holder.update(holder.uuid("Duration [s]"), value=0.5)
    seen = watcher.mark()
    holder.update(fx, value=25.0)
    watcher.wait_for_value(fx, 25.0, after=seen)
    watcher.wait_for_value(fx, 0.0, after=seen)
    assert gui_forces(lab) == []
    holder.update(holder.uuid("Duration [s]"), value=0.0)


def test_token_field_takes_text_only(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    _, stranger, _ = viewers
    field = stranger.uuid("Lecture token")
    mark = stranger.mark()
    stranger.update(field, value=["not", "text"])
    stranger.wait_for(lambda m: m.get("type") == "NotificationShowMessage", after=mark)
    stranger.update(field, value="wrong-token-000")
    stranger.update(field, disabled=True)  # its own field: still value-only
    stranger.update(stranger.uuid("Fx [N]"), value=5.0)
    stranger.wait_for(
        lambda m: (
            m.get("type") == "NotificationShowMessage"
            and "locked" in m["props"]["title"]
        ),
        after=mark,
    )
    assert gui_forces(lab) == []


def test_share_link_requests_are_dropped(
    lab: LabProcess, viewers: tuple[RawViewer, RawViewer, RawViewer]
) -> None:
    _, stranger, _ = viewers
    stranger.send(ShareUrlRequest())
    wait_until(lambda: "ShareUrlRequest: dropped" in lab.log())


@pytest.mark.parametrize(
    ("origin", "accepted"),
    [
        (None, True),
        ("http://127.0.0.1:{api}", True),
        ("http://localhost:{api}", True),
        ("http://[::1]:9999", True),
        (f"https://{PROXY_HOST}", True),
        (f"http://{PROXY_HOST}:8443", True),
        ("http://evil.example", False),
        (f"http://{PROXY_HOST}.evil.example", False),
        ("http://127.0.0.1.evil.example:{api}", False),
        ("http://10.1.2.3", False),
        ("null", False),
        ("file://", False),
    ],
)
def test_websocket_origin_is_checked(
    lab: LabProcess, origin: str | None, accepted: bool
) -> None:
    header = None if origin is None else origin.format(api=lab.api_port)
    if accepted:
        with open_socket(lab.viser_port, origin=header) as ws:
            assert isinstance(ws.recv(timeout=20), bytes)  # the scene arrives
    else:
        with pytest.raises(InvalidStatus) as refused:
            open_socket(lab.viser_port, origin=header)
        assert refused.value.response.status_code == 403
        assert b"not allowed" in refused.value.response.body


@pytest.mark.parametrize(
    "bad", ["http://lab.example.org/path", "lab example", "ftp://lab.example.org", ""]
)
def test_command_line_refuses_a_bad_allowed_origin(bad: str) -> None:
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "server", "--allowed-origin", bad],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert "--allowed-origin" in done.stderr and "host name" in done.stderr
