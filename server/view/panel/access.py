"""The lecture-token gate of the control panel: who may change the simulation.

Without a token (the default) every viewer may use every control. With a token
(``python -m server --token …``, the same one that protects the state-changing API
endpoints), the controls that change the simulation — run/pause/reset, speed,
controller, forces, shift-drag, scenario loading, contact switches, and the
shared view choices (overlay toggles, arrow scales, the lesson shown) — are
disabled for every viewer until that viewer types the token into its own *Lecture
token* field; viewers without it still watch (their own camera, the status, the
plots, the overlays and lesson the teacher chose).

Disabling a control in the browser is only what a viewer sees: the server-side
check is server/view/gui_guard.py, which asks :meth:`AccessGate.is_gated` and
:meth:`AccessGate.allowed` before viser applies or broadcasts a client's update.

Why per viewer, and how: viser's panel is shared by all viewers, so a shared text
field would broadcast the typed token to every browser. The token field is
therefore a per-client element (``client.gui``) nested in the shared status folder,
its value never leaves that client's connection. The shared controls are created
disabled; an authorised viewer gets per-client "enabled" updates for them. A
modified browser that enables a control itself is refused by the guard (the value
never reaches the shared handle); callbacks check :meth:`AccessGate.allowed` with
the viewer's id as well.

Tokens are compared by :func:`server.core.access_token.token_matches`, the one
comparison the API uses too (constant-time, surrounding whitespace ignored).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

import viser

from server.core.access_token import token_matches

log = logging.getLogger(__name__)

TOKEN_LABEL = "Lecture token"
LOCKED_NOTE = (
    "**Watching only.** Type the lecture token to use the controls "
    "(the teacher has it)."
)
UNLOCKED_NOTE = "**Controls unlocked** for this browser."


class AccessGate:
    """Tracks which viewers typed the token and enables their gated controls.

    ``get_token`` returns the configured token or None (no gate); it is read at
    every check, so a lab started later with a token is honoured.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        get_token: Callable[[], str | None],
    ) -> None:
        self.server = server
        self._get_token = get_token
        self._lock = threading.Lock()
        self._authorised: set[int] = set()
        self._gated: list[viser.GuiInputHandle] = []
        self._enabled: dict[str, bool] = {}
        """GUI uuid -> whether the control is usable in itself (e.g. a switch that
        is reachable), independent of who is looking."""
        self._fields: dict[int, tuple[viser.GuiInputHandle, viser.GuiInputHandle]] = {}
        self._was_active = False
        self._reserved: set[int] = set()
        self.container: viser.GuiFolderHandle | None = None
        """Where each viewer's token field goes (set by the panel)."""
        server.on_client_disconnect(self._forget)

    @property
    def active(self) -> bool:
        """Whether a token is configured (the controls are gated)."""
        return bool(self._get_token())

    def token_ok(self, text: str) -> bool:
        token = self._get_token()
        if not token:
            return True
        return token_matches(text, token)

    def allowed(self, client_id: int | None) -> bool:
        """Whether the viewer ``client_id`` may change the simulation."""
        if not self.active:
            return True
        with self._lock:
            return client_id in self._authorised

    def is_gated(self, uuid: str) -> bool:
        """Whether the shared control ``uuid`` needs the token (when one is set)."""
        return any(h._impl.uuid == uuid for h in list(self._gated))

    # -- gated controls --

    def gate(self, *handles: viser.GuiInputHandle) -> None:
        """Register state-changing controls (disabled for locked viewers)."""
        for handle in handles:
            self._gated.append(handle)
            self._enabled.setdefault(handle._impl.uuid, not handle.disabled)
            self._show(handle)

    def forget_handle(self, handle: viser.GuiInputHandle) -> None:
        """A gated control was removed (e.g. a contact-switch button)."""
        self._gated = [h for h in self._gated if h is not handle]
        self._enabled.pop(handle._impl.uuid, None)

    def set_enabled(self, handle: viser.GuiInputHandle, enabled: bool) -> None:
        """Whether the control is usable in itself; locked viewers never use it."""
        uuid = handle._impl.uuid
        if self._enabled.get(uuid) == enabled and uuid in self._enabled:
            return
        self._enabled[uuid] = enabled
        self._show(handle)

    def _show(self, handle: viser.GuiInputHandle) -> None:
        enabled = self._enabled.get(handle._impl.uuid, True)
        if not self.active:
            handle.disabled = not enabled
            return
        # the shared state stays "disabled" (set once: the broadcast and the
        # per-viewer queues are not ordered against each other); authorised
        # viewers get their own state
        if not handle.disabled:
            handle.disabled = True
        for client in self._authorised_clients():
            _send_disabled(client, handle, not enabled)

    def _authorised_clients(self) -> list[viser.ClientHandle]:
        with self._lock:
            ids = set(self._authorised)
        return [c for cid, c in self.server.get_clients().items() if cid in ids]

    def _unlock(self, client: viser.ClientHandle) -> None:
        for handle in list(self._gated):
            _send_disabled(
                client, handle, not self._enabled.get(handle._impl.uuid, True)
            )

    def refresh(self) -> None:
        """Follow the token and repair per-viewer state (called every poll, 1 Hz).

        Resends the authorised viewers' states (a per-viewer update may overtake
        the creation of a new control); gives viewers that joined before a token
        was set their field; reopens the controls when the token is removed.
        """
        active = self.active
        if active != self._was_active:
            self._was_active = active
            if not active:
                with self._lock:
                    self._authorised.clear()
                for field, note in self._fields.values():
                    field.remove()
                    note.remove()
                self._fields.clear()
                self._reserved.clear()
            for handle in list(self._gated):
                self._show(handle)
        if not active:
            return
        for client in self.server.get_clients().values():
            self.add_token_field(client)
        for client in self._authorised_clients():
            self._unlock(client)

    # -- per-viewer token fields --

    def add_token_field(self, client: viser.ClientHandle) -> None:
        """The viewer's own token field and note (only when a token is set)."""
        if not self.active or self.container is None:
            return
        with self._lock:  # on_connect and refresh() may race
            if client.client_id in self._reserved:
                return
            self._reserved.add(client.client_id)
        with self.container:
            field = client.gui.add_text(
                TOKEN_LABEL,
                "",
                hint="Only this browser sees what you type here.",
            )
            note = client.gui.add_markdown(LOCKED_NOTE)
        self._fields[client.client_id] = (field, note)

        @field.on_update
        def _(event: viser.GuiEvent) -> None:
            ok = self.token_ok(str(event.target.value))
            with self._lock:
                was = client.client_id in self._authorised
                if ok:
                    self._authorised.add(client.client_id)
                else:
                    self._authorised.discard(client.client_id)
            note.content = UNLOCKED_NOTE if ok else LOCKED_NOTE
            if ok and not was:
                log.info("Viewer %d unlocked the controls", client.client_id)
                self._unlock(client)
            elif was and not ok:
                for handle in list(self._gated):
                    _send_disabled(client, handle, True)

    def _forget(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self._authorised.discard(client.client_id)
            self._reserved.discard(client.client_id)
        self._fields.pop(client.client_id, None)


def _send_disabled(
    client: viser.ClientHandle, handle: viser.GuiInputHandle, disabled: bool
) -> None:
    """Set one shared control's ``disabled`` for one viewer only."""
    from viser import _messages

    try:
        client.gui._websock_interface.queue_message(
            _messages.GuiUpdateMessage(handle._impl.uuid, {"disabled": disabled})
        )
    except AttributeError:  # viser internals changed: the gate stays closed
        log.warning("cannot enable controls per viewer with this viser version")
