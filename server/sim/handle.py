"""The one interface to a running simulation, whichever process it runs in.

:class:`SimulationHandle` is what the view and the API hold. Two implementations:
the loop itself (:class:`server.sim.loop.Simulation`, in this process) and the
proxy of a simulation in a child process
(:class:`server.sim.process.SimulationProcess`). Readers use only values
(:mod:`server.sim.values`) and commands (:mod:`server.sim.commands`), never the
loop's internals.
"""

from __future__ import annotations

from typing import Protocol, TypeVar, runtime_checkable

from server.sim.commands import Command
from server.sim.values import ControllerView, SceneDescription, StateSnapshot

T = TypeVar("T")


@runtime_checkable
class SimulationHandle(Protocol):
    """A running simulation, seen from its readers."""

    @property
    def snapshot(self) -> StateSnapshot:
        """The newest published state (never blocks)."""
        ...

    def controller_view(self) -> ControllerView:
        """The balance controller as a value."""
        ...

    @property
    def scene_description(self) -> SceneDescription:
        """What the view draws; a new value (higher ``version``) after a load."""
        ...

    @property
    def running(self) -> bool:
        """The simulation loop runs (False while stopped or restarting)."""
        ...

    def run(self, command: Command[T], timeout: float = 5.0) -> T:
        """Run ``command`` in the simulation thread; its result or its error."""
        ...

    def start(self) -> None: ...

    @property
    def suspended(self) -> bool:
        """The loop is suspended (an idle lab): it neither steps nor publishes."""
        ...

    def suspend(self) -> None:
        """Stop stepping and publishing, keeping the state (server/core/idle.py)."""
        ...

    def resume(self) -> None:
        """Go on from the state :meth:`suspend` kept."""
        ...

    def set_watched(self, watched: bool) -> None:
        """Whether a viewer watches: without one the state is published and
        forwarded less often (:data:`server.sim.loop.UNWATCHED_PUBLISH_PERIOD`);
        a command's answer always carries the state it made."""
        ...

    def stop(self, timeout: float = 5.0) -> None: ...
