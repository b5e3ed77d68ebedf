"""What the 3-D view accepts from its websocket clients: the guard in front of viser.

viser's panel is shared: when a browser changes a control, viser's server sets the
handle's value and broadcasts it to every other viewer *before* any callback of
ours runs, and it accepts updates of any attribute of a handle (``disabled``,
``label``, even ``update_cb``). A checked callback is then too late. This module
puts a filter in front of viser's own message handlers, so that:

* only ``value`` reaches a GUI handle; any other property in a client's
  ``GuiUpdateMessage`` is dropped (logged once per viewer);
* in lecture mode a viewer that has not typed the token cannot change a gated
  control nor click a gated button (server/view/panel/access.py) — nor any other
  shared element: the update is refused before viser applies or broadcasts it,
  and that viewer alone is sent the current value back, so its widget reverts and
  nobody else sees anything;
* a value that is out of range or ill-typed (a number beyond a slider's or a
  number field's bounds, NaN or infinite, a string into a number, an option not in
  a dropdown) is refused for everyone, token or not: the sender's widget is
  reverted and the sender gets a notice naming what is valid;
* an update from a connection that has not finished viser's hello (its first
  camera message) is dropped: viser would apply it without running a callback;
* button holds, form submits and "dirty" marks, file uploads and command-palette
  triggers are gated the same way (the lab uses none of the last three, so they
  are accepted only where a matching element exists), and the share-link
  requests (which would open a public tunnel to the lab) are always dropped.

The per-viewer elements (``client.gui``: the token field) get the same value-only
and type checks but no gate (locked viewers must be able to type the token).

viser internals relied on (viser 1.1.1), all checked at :meth:`GuiGuard.install`:
``ViserServer._websock_server`` and ``ClientHandle._websock_connection`` (the
websocket interfaces, with ``register_handler`` / ``unregister_handler`` of
viser/infra/_infra.py), ``GuiApi._gui_input_handle_from_uuid``,
``GuiApi._container_handle_from_uuid``, ``GuiApi._command_handle_from_uuid`` and
the handler methods ``GuiApi._handle_gui_updates``, ``_handle_gui_button_hold``,
``_handle_gui_form_submit``, ``_handle_gui_form_dirty``,
``_handle_file_transfer_start``, ``_handle_command_trigger`` (viser/_gui_api.py),
and a handle's ``_impl`` (``uuid``, ``value``, ``is_button``, ``removed``,
``props.label``). If any of them is missing the guard fails closed: every client
message of that kind is refused and an error is logged; if handlers cannot be
replaced at all, the lab refuses to start.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

import viser
from viser import _messages

from server.core.errors import BalanceLabError

log = logging.getLogger(__name__)

MAX_TEXT = 1024
"""Longest text a client may put into a text field [characters]."""
NOTICE_SECONDS = 8.0
"""How long a refusal notice stays on the sender's screen [s]."""

Handler = Callable[[int, Any], Awaitable[None] | None]


class Gate(Protocol):
    """What the guard needs from the lecture-token gate (panel/access.py)."""

    @property
    def active(self) -> bool: ...

    def allowed(self, client_id: int | None) -> bool: ...

    def is_gated(self, uuid: str) -> bool: ...


class GuardUnavailable(BalanceLabError):
    """viser's websocket handlers could not be replaced: the view would be open."""


def check_value(handle: Any, value: Any) -> str | None:
    """Why ``value`` is not acceptable for ``handle`` (None: it is).

    The message names the valid range or options, for the sender's notice.
    """
    impl = handle._impl
    current = impl.value
    if isinstance(handle, viser.GuiUploadButtonHandle):
        return "uploads arrive as file transfers, not as values"
    if impl.is_button:
        return None if isinstance(value, bool) else "a click carries true or false"
    if isinstance(handle, (viser.GuiSliderHandle, viser.GuiNumberHandle)):
        return _check_number(value, handle.min, handle.max)
    if isinstance(handle, viser.GuiDropdownHandle):
        options = tuple(handle.options)
        if isinstance(value, str) and value in options:
            return None
        return "valid options: " + ", ".join(options)
    if isinstance(current, bool):
        return None if isinstance(value, bool) else "must be true or false"
    if isinstance(current, str):
        if not isinstance(value, str):
            return "must be text"
        return None if len(value) <= MAX_TEXT else f"at most {MAX_TEXT} characters"
    if isinstance(current, (int, float)):
        return _check_number(value, None, None)
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)) or len(value) != len(current):
            return f"must be {len(current)} values"
        for old, new in zip(current, value, strict=True):
            if isinstance(old, (int, float)) and not isinstance(old, bool):
                problem = _check_number(new, None, None)
                if problem:
                    return problem
            elif type(new) is not type(old):
                return f"must be {len(current)} values like {current!r}"
        return None
    return f"this control does not take {type(value).__name__} values"


def _check_number(value: Any, lo: float | None, hi: float | None) -> str | None:
    """A finite number (not a boolean) within [lo, hi] (either bound may be None)."""
    bounds = (
        f"valid range [{_num(lo)}, {_num(hi)}]"
        if lo is not None and hi is not None
        else f"at least {_num(lo)}"
        if lo is not None
        else f"at most {_num(hi)}"
        if hi is not None
        else "a finite number"
    )
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"not a number; {bounds}"
    try:
        number = float(value)
    except OverflowError:
        return f"too large; {bounds}"
    if not math.isfinite(number):
        return f"not finite; {bounds}"
    if (lo is not None and number < lo) or (hi is not None and number > hi):
        return f"{number:g} is outside the {bounds}"
    return None


def _num(x: float | None) -> str:
    return "−∞" if x is None else f"{x:g}"


class GuiGuard:
    """Replaces viser's handlers of client messages by filtering wrappers.

    ``gate`` decides who may change what (the lecture token); the wrappers call
    viser's own handlers with what they let through.
    """

    def __init__(self, server: viser.ViserServer, gate: Gate) -> None:
        self.server = server
        self.gate = gate
        self._lock = threading.Lock()
        self._warned: set[tuple[int, str]] = set()
        """(client id, what) already logged: one warning per viewer and kind."""

    # -- installation --

    def install(self) -> None:
        """Guard the shared GUI now and each viewer's own GUI when it connects."""
        interface = getattr(self.server, "_websock_server", None)
        if interface is None or not hasattr(interface, "unregister_handler"):
            raise GuardUnavailable(
                "viser's websocket server has no replaceable handlers (viser "
                f"{viser.__version__}): refusing to serve an unguarded 3-D view"
            )
        self._guard_api(interface, self.server.gui, shared=True)
        for cls_name in ("ShareUrlRequest", "ShareUrlDisconnect"):
            cls = getattr(_messages, cls_name, None)
            if cls is not None:
                self._replace(interface, cls, None, self._drop_share(cls_name))
        self.server.on_client_connect(self._guard_client)

    async def _guard_client(self, client: viser.ClientHandle) -> None:
        """A viewer's own GUI (its token field): value-only, checked, not gated.

        A coroutine, so viser runs it on its event loop, between two client
        messages, not in a thread while messages are dispatched."""
        interface = getattr(client, "_websock_connection", None)
        if interface is None or not hasattr(interface, "unregister_handler"):
            log.error(
                "cannot guard viewer %d's own GUI (viser internals changed)",
                client.client_id,
            )
            return
        try:
            self._guard_api(interface, client.gui, shared=False)
        except GuardUnavailable:
            log.exception("cannot guard viewer %d's own GUI", client.client_id)

    def _guard_api(self, interface: Any, gui: Any, shared: bool) -> None:
        """Wrap the handlers one GuiApi registered on ``interface``."""
        wrappers: list[tuple[str, str, Callable[[Handler], Handler]]] = [
            (
                "GuiUpdateMessage",
                "_handle_gui_updates",
                lambda orig: self._on_update(orig, gui, shared),
            ),
            (
                "GuiButtonHoldMessage",
                "_handle_gui_button_hold",
                lambda orig: self._on_hold(orig, gui, shared),
            ),
            (
                "GuiFormSubmitMessage",
                "_handle_gui_form_submit",
                lambda orig: self._on_form(orig, gui, shared),
            ),
            (
                "GuiFormDirtyMessage",
                "_handle_gui_form_dirty",
                lambda orig: self._on_form(orig, gui, shared),
            ),
            (
                "FileTransferStartUpload",
                "_handle_file_transfer_start",
                lambda orig: self._on_upload(orig, gui, shared),
            ),
            (
                "CommandTriggerMessage",
                "_handle_command_trigger",
                lambda orig: self._on_command(orig, gui, shared),
            ),
        ]
        for cls_name, method, wrap in wrappers:
            cls = getattr(_messages, cls_name, None)
            if cls is None:  # viser no longer has this message: nothing to guard
                continue
            original = getattr(gui, method, None)
            needed = (
                "_gui_input_handle_from_uuid",
                "_container_handle_from_uuid",
                "_command_handle_from_uuid",
            )
            if original is None or not all(hasattr(gui, n) for n in needed):
                log.error(
                    "viser %s changed (%s.%s missing): every %s from clients is "
                    "refused",
                    viser.__version__,
                    type(gui).__name__,
                    method,
                    cls_name,
                )
                self._replace(interface, cls, None, self._refuse_all(cls_name))
                continue
            self._replace(interface, cls, original, wrap(original))

    def _replace(
        self, interface: Any, cls: type, original: Handler | None, new: Handler
    ) -> None:
        """Swap viser's handler of ``cls`` for ``new`` (all of them if ``original``
        is None or not registered: nothing unguarded stays)."""
        try:
            if original is not None:
                try:
                    interface.unregister_handler(cls, original)
                except (ValueError, AssertionError):
                    log.error(
                        "viser's %s handler was not where expected: all "
                        "handlers of it are replaced",
                        cls.__name__,
                    )
                    original = None
            if original is None:
                try:
                    interface.unregister_handler(cls)
                except AssertionError:  # none registered
                    pass
            interface.register_handler(cls, new)
        except Exception as exc:
            raise GuardUnavailable(
                f"cannot replace viser's {cls.__name__} handler: {exc!r}"
            ) from exc

    # -- the wrappers --

    def _on_update(self, original: Handler, gui: Any, shared: bool) -> Handler:
        async def on_update(client_id: int, message: Any) -> None:
            uuid, updates = (
                getattr(message, "uuid", None),
                getattr(message, "updates", None),
            )
            if not isinstance(uuid, str) or not isinstance(updates, dict):
                self._warn(client_id, "malformed", "sent a malformed GUI update")
                return
            handle = gui._gui_input_handle_from_uuid.get(uuid)
            if handle is None or handle._impl.removed:
                return
            other = sorted(str(k) for k in updates if k != "value")
            if other:
                self._warn(
                    client_id,
                    "properties",
                    f"tried to set {', '.join(other)} of a GUI control: ignored "
                    "(clients may only set values)",
                )
            if "value" not in updates:
                return
            value = updates["value"]
            client = self._client(client_id)
            if client is None:  # no hello yet: viser would apply without callbacks
                return
            label = str(getattr(handle._impl.props, "label", "control"))
            if self._locked(client_id, uuid, shared):
                self._revert(client, handle)
                _notify(client, f"{label}: locked", "Type the lecture token first.")
                return
            problem = check_value(handle, value)
            if problem is not None:
                self._revert(client, handle)
                _notify(client, f"{label}: {_short(value)} refused", problem)
                log.debug(
                    "viewer %d: %s = %r refused (%s)", client_id, label, value, problem
                )
                return
            await _call(
                original, client_id, _messages.GuiUpdateMessage(uuid, {"value": value})
            )

        return on_update

    def _on_hold(self, original: Handler, gui: Any, shared: bool) -> Handler:
        async def on_hold(client_id: int, message: Any) -> None:
            uuid = getattr(message, "uuid", None)
            if not isinstance(uuid, str) or not self._may(client_id, uuid, shared):
                return
            await _call(original, client_id, message)

        return on_hold

    def _on_form(self, original: Handler, gui: Any, shared: bool) -> Handler:
        async def on_form(client_id: int, message: Any) -> None:
            uuid = getattr(message, "uuid", None)
            form = (
                gui._container_handle_from_uuid.get(uuid)
                if isinstance(uuid, str)
                else None
            )
            locked = shared and self.gate.active and not self.gate.allowed(client_id)
            if not isinstance(form, viser.GuiFormHandle) or locked:
                return  # no such form (the lab has none), or locked
            await _call(original, client_id, message)

        return on_form

    def _on_upload(self, original: Handler, gui: Any, shared: bool) -> Handler:
        async def on_upload(client_id: int, message: Any) -> None:
            uuid = getattr(message, "source_component_uuid", None)
            handle = (
                gui._gui_input_handle_from_uuid.get(uuid)
                if isinstance(uuid, str)
                else None
            )
            if not isinstance(handle, viser.GuiUploadButtonHandle) or not self._may(
                client_id, uuid, shared
            ):
                # viser would store an upload into any input (a slider's value
                # would become a file): only upload buttons take files
                self._warn(client_id, "upload", "sent a file to a non-upload control")
                return
            await _call(original, client_id, message)

        return on_upload

    def _on_command(self, original: Handler, gui: Any, shared: bool) -> Handler:
        async def on_command(client_id: int, message: Any) -> None:
            uuid = getattr(message, "uuid", None)
            if not isinstance(uuid, str) or uuid not in gui._command_handle_from_uuid:
                return
            if shared and self.gate.active and not self.gate.allowed(client_id):
                return
            await _call(original, client_id, message)

        return on_command

    def _drop_share(self, cls_name: str) -> Handler:
        def drop(client_id: int, message: Any) -> None:
            self._warn(
                client_id,
                cls_name,
                f"sent {cls_name}: dropped (the lab never opens a public share link)",
            )

        return drop

    def _refuse_all(self, cls_name: str) -> Handler:
        def refuse(client_id: int, message: Any) -> None:
            self._warn(
                client_id,
                f"closed:{cls_name}",
                f"sent {cls_name}: refused "
                "(the GUI guard could not hook this viser version)",
            )

        return refuse

    # -- helpers --

    def _may(self, client_id: int, uuid: str, shared: bool) -> bool:
        """Whether the viewer may act on the element ``uuid`` (the gate)."""
        if self._client(client_id) is None:
            return False
        return not self._locked(client_id, uuid, shared)

    def _locked(self, client_id: int, uuid: str, shared: bool) -> bool:
        """Whether a locked viewer tries to change the shared element ``uuid``.

        Every shared element is refused to a viewer without the token, gated or
        not (what one viewer changes there, every viewer sees): a control someone
        forgot to gate stays closed, with a warning naming it.
        """
        if not shared or not self.gate.active or self.gate.allowed(client_id):
            return False
        if not self.gate.is_gated(uuid):
            self._warn(
                client_id,
                f"ungated:{uuid}",
                f"changed the ungated shared element {uuid}: refused in lecture "
                "mode (gate it in the panel)",
            )
        return True

    def _client(self, client_id: int) -> viser.ClientHandle | None:
        return self.server.get_clients().get(client_id)

    def _revert(self, client: viser.ClientHandle, handle: Any) -> None:
        """Send ``client`` alone the control's current value (its widget reverts)."""
        impl = handle._impl
        if impl.is_button:
            return
        try:
            client._websock_connection.queue_message(
                _messages.GuiUpdateMessage(impl.uuid, {"value": impl.value})
            )
        except AttributeError:
            log.error("cannot revert a viewer's control (viser internals changed)")

    def _warn(self, client_id: int, kind: str, text: str) -> None:
        """Log ``text`` as a warning once per viewer and kind (later: debug)."""
        with self._lock:
            first = (client_id, kind) not in self._warned
            self._warned.add((client_id, kind))
            if len(self._warned) > 10_000:  # a long-running lab forgets old ones
                self._warned.clear()
        log.log(
            logging.WARNING if first else logging.DEBUG, "viewer %d %s", client_id, text
        )


async def _call(handler: Handler, client_id: int, message: Any) -> None:
    """Call one of viser's handlers (a coroutine function or a plain one)."""
    out = handler(client_id, message)
    if out is not None:
        await out


def _notify(client: viser.ClientHandle, title: str, body: str) -> None:
    client.add_notification(title, body, color="red", auto_close_seconds=NOTICE_SECONDS)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "…"
