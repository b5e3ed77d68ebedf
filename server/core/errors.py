"""The project's one exception hierarchy.

Every error raised on purpose by the lab derives from :class:`BalanceLabError`, so
callers (the API, the GUI, scripts) catch one type. Messages name the bad value and
what would be valid.
"""


class BalanceLabError(Exception):
    """Base class of all errors raised by the balance lab."""


class ModelError(BalanceLabError):
    """The robot or scene model could not be built or a name is unknown."""


class ContactError(BalanceLabError):
    """A contact was given invalid parameters (named in the message)."""


class GeometryError(BalanceLabError):
    """A polyhedron computation failed or its result is inconsistent."""


class CommandError(BalanceLabError):
    """A command to the simulation was refused; nothing was changed."""


class ControlError(BalanceLabError):
    """A controller request (mode, gains, contact configuration, switch) was
    refused; nothing was changed."""


class SimulationUnavailable(BalanceLabError):
    """The simulation process is down (being restarted): retry (HTTP 503)."""


class LoadInProgress(CommandError):
    """Another scenario load is under way: one at a time (HTTP 409); retry when it
    is done."""
