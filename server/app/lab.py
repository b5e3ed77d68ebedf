"""Wire the parts together: the simulation (in a child process by default), the
viser view, the FastAPI app.

:class:`BalanceLab` is what ``python -m server`` runs and what the tests start on
free ports: it owns the simulation, the viser server and its streaming thread; the
caller runs uvicorn on :attr:`BalanceLab.app`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from server.api.routes import create_app
from server.core.access_token import validate_token
from server.core.idle import IdleSuspend
from server.sim.handle import SimulationHandle
from server.sim.process import SimulationProcess
from server.view.origin_check import OriginPolicy, normalise_allowed_origin, start_viser
from server.view.scene_view import SceneView

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LabConfig:
    """How to start the lab (the command-line flags)."""

    host: str = "127.0.0.1"
    """Interface both servers bind to; 127.0.0.1 keeps the demo private."""
    api_port: int = 8000
    viser_port: int = 8080
    realtime_factor: float = 1.0
    """Simulated seconds per wall second; 0 = as fast as possible."""
    scenario: str = "standing"
    variant: str = "talos"
    auto_reset: float | None = None
    """Reset this many simulated seconds after a fall [s]; None = never."""
    root_path: str = ""
    """URL prefix a reverse proxy serves the API under (e.g. ``/s01``), so that
    ``/docs`` finds its schema; the proxy strips it before forwarding."""
    view_url: str | None = None
    """Where the landing page links the 3-D view (``view/`` behind a proxy);
    None = this host at ``viser_port``."""
    sim_process: bool = True
    """Run the simulation in a child process (server/sim/process.py), off
    the GIL of the views and the API; False keeps it in this process (tests that
    inject faults into it, debugging)."""
    allowed_hosts: tuple[str, ...] = ()
    """Host names the API answers to besides loopback and ``host`` (a reverse
    proxy's public name; server/api/request_guard.py): others get 400."""
    token: str | None = field(default=None, repr=False)
    """Shared lecture token protecting the state-changing endpoints and GUI
    controls (server/core/access_token.py); None = open to whoever reaches the ports."""

    allowed_origins: tuple[str, ...] = ()
    """Extra browser origins the 3-D view's websocket accepts besides this machine's
    (server/view/origin_check.py): host names (``lab.example.org``) or full origins
    (``https://lab.example.org``), e.g. a reverse proxy's."""

    idle_suspend: float = 0.0
    """Suspend the lab after this many seconds without a viewer or an API request
    (server/core/idle.py); 0 = never (the command line's default is 300)."""

    def __post_init__(self) -> None:
        if self.token is not None:
            validate_token(self.token)
        for origin in self.allowed_origins:
            normalise_allowed_origin(origin)


class BalanceLab:
    """The running lab: simulation + viser + the FastAPI app (served by the caller)."""

    def __init__(self, config: LabConfig) -> None:
        self.config = config
        self.sim: SimulationHandle = _simulation(config)
        self.viser = start_viser(
            config.host,
            config.viser_port,
            OriginPolicy(config.host, config.allowed_origins),
        )
        self.view = SceneView(self.viser, self.sim, token=config.token)
        self.idle = self._idle(config)
        self.app = create_app(
            self.sim,
            viser_port=config.viser_port,
            token=config.token,
            view_url=config.view_url,
            host=config.host,
            extra_hosts=config.allowed_hosts,
            idle=self.idle,
        )

    def _idle(self, config: LabConfig) -> IdleSuspend | None:
        """The idle suspension, woken by viewers and requests (None: never)."""
        if not config.idle_suspend > 0:
            return None
        idle = IdleSuspend(
            config.idle_suspend,
            self._suspend,
            self._resume,
            lambda: len(self.viser.get_clients()),
        )
        self.viser.on_client_connect(lambda _: idle.use("a viewer connecting"))
        return idle

    def _suspend(self) -> None:
        self.view.suspend()
        self.sim.suspend()

    def _resume(self, what: str, slept: float) -> None:
        self.sim.resume()
        self.view.resume(wake_note(slept, self.sim.snapshot.time))

    def start(self) -> None:
        self.sim.start()
        self.view.start()
        if self.idle is not None:
            self.idle.start()
        log.info(
            "Balance lab up: 3-D view http://%s:%d  API http://%s:%d/docs (%s)",
            self.config.host,
            self.config.viser_port,
            self.config.host,
            self.config.api_port,
            "lecture token required to change the simulation"
            if self.config.token
            else "no authentication",
        )

    def stop(self) -> None:
        if self.idle is not None:
            self.idle.stop()
        self.view.stop()
        self.sim.stop()
        self.viser.stop()
        log.info("Balance lab stopped")


def wake_note(slept: float, sim_time: float) -> str:
    """What the status panel tells a viewer arriving at a lab that slept."""
    minutes = slept / 60.0
    took = f"{minutes:.0f} min" if minutes >= 1.5 else f"{slept:.0f} s"
    return (
        f"Welcome back: this lab slept for {took} while nobody used it, to save "
        f"the computer's power. It woke up when you came; the robot goes on "
        f"exactly where it stopped (simulated time {sim_time:.1f} s)."
    )


def _simulation(config: LabConfig) -> SimulationHandle:
    """The simulation in a child process, or (``sim_process=False``) here."""
    variant = None if config.variant == "talos" else config.variant
    if config.sim_process:
        return SimulationProcess(
            config.scenario, config.realtime_factor, config.auto_reset, variant
        )
    # in this process: MuJoCo and Pinocchio are imported here, and only here
    from server.robot.model_loading import load_models
    from server.scenarios.loading import load_scenario
    from server.sim.loop import Simulation

    scenario = load_scenario(config.scenario)
    models = load_models(variant or scenario.variant, scenario.objects)
    return Simulation(
        models, config.realtime_factor, scenario, auto_reset=config.auto_reset
    )
