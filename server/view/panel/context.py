"""What the folders of the control panel need from the panel (a Protocol, so the
folders and the panel do not import each other)."""

from __future__ import annotations

from typing import Any, Protocol

import viser

from server.sim.commands import Command
from server.sim.handle import SimulationHandle
from server.view.panel.access import AccessGate


class PanelContext(Protocol):
    server: viser.ViserServer
    gate: AccessGate
    drag_settings: Any
    """The shift-drag spring (its stiffness slider lives in the forces folder)."""

    @property
    def sim(self) -> SimulationHandle: ...

    def run(self, event: viser.GuiEvent, what: str, command: Command[Any]) -> bool:
        """Run ``command`` for the viewer of ``event`` (gated, errors notified)."""
        ...

    def notify(self, event: viser.GuiEvent, title: str, body: str) -> None: ...
