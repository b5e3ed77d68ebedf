"""The JSON API (FastAPI): read the state, drive the simulation from scripts.

Every state-changing route validates its input completely before it submits a
command to the simulation thread, so a refused request (422 with a message saying
what is valid) changes nothing. OpenAPI docs are served at ``/docs``.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import AsyncIterator, Sequence
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import asdict
from html import escape as html_escape
from typing import Any

from fastapi import APIRouter, Body, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

from server.api.analysis import make_pool
from server.api.analysis import router as analysis_router
from server.api.body_limit import MAX_BODY_BYTES, BodySizeLimit
from server.api.idle_use import IdleUse
from server.api.models import (
    ControllerSettings,
    EmptyBody,
    ForceRequest,
    MoveRequest,
    ScenarioRequest,
    SimulationSettings,
    SwitchRequest,
)
from server.api.request_guard import HostGuard, SimpleRequestGuard, allowed_hosts
from server.api.state_json import (
    ContactsCache,
    jsonable,
    snapshot_json,
)
from server.control.config import MODES
from server.core.access_token import TokenMiddleware
from server.core.errors import (
    BalanceLabError,
    LoadInProgress,
    SimulationUnavailable,
)
from server.core.hosts import WILDCARD_HOSTS
from server.core.idle import IdleSuspend
from server.core.paths import WEB_DIR
from server.scenarios.lessons import lessons_html
from server.scenarios.loading import load_scenario, scenario_names
from server.sim.commands import (
    AddForce,
    ClearForces,
    Command,
    ConfigureController,
    LoadScenario,
    MoveEndEffector,
    Reset,
    SetPaused,
    SetRealtimeFactor,
    SwitchContacts,
)
from server.sim.handle import SimulationHandle

log = logging.getLogger(__name__)


def _validation_message(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()) if p != "body")
        parts.append(f"{loc or 'body'}: {err.get('msg', 'invalid')}")
    return "; ".join(parts)


def create_app(
    sim: SimulationHandle,
    viser_port: int | None = None,
    token: str | None = None,
    view_url: str | None = None,
    host: str = "127.0.0.1",
    extra_hosts: Sequence[str] = (),
    idle: IdleSuspend | None = None,
) -> FastAPI:
    """The FastAPI app bound to one running simulation.

    ``token``: the shared lecture token (server/core/access_token.py); None = open.
    ``view_url``: where the landing page links the 3-D view (e.g. ``view/``
    behind a reverse proxy); None = this host at ``viser_port``.
    ``host``, ``extra_hosts``: the bind host and the ``--allowed-host`` names, the
    Host headers accepted besides loopback (server/api/request_guard.py).
    ``idle``: the lab's idle suspension (server/core/idle.py); requests but
    ``GET /api/health`` count as use; None = the lab never suspends.
    """
    # the docs' Swagger UI and ReDoc from the package, not a CDN: a lecture hall
    # without internet still gets /docs (and behind a proxy, under its prefix)
    pool = make_pool()  # its workers start with the server (or on first use)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        pool.prestart()  # in the background: the first analysis need not wait
        yield
        pool.close()  # the server stops: its analysis workers go too

    app = FastAPIOffline(
        lifespan=lifespan,
        title="Humanoid balance lab",
        description=(
            "Drive the TALOS balance simulation (GIWC torque-based balancing, "
            "Abi-Farraj et al., RA-L 2019). Units: m, rad, s, N, N·m."
        ),
        version="0.1.0",
        # one docs page, Swagger UI at /docs, whole from the package; ReDoc's bundle
        # fetches its footer logo from its CDN, which a hall without internet lacks
        redoc_url=None,
    )
    app.state.sim = sim
    app.state.viser_port = viser_port
    app.state.view_url = view_url

    _add_error_handlers(app)
    cache = ContactsCache(sim)
    app.include_router(_simulation_router(sim, cache, idle))
    app.include_router(_controller_router(sim, cache))
    app.include_router(_scenario_router(sim, cache))
    app.include_router(analysis_router)
    app.state.analysis_pool = pool
    _mount_web(app)
    # the last added runs first: the Host, then the token (401 says how to send
    # it), then the cross-site rule, then the body size; no body is read before
    app.add_middleware(BodySizeLimit, limit=MAX_BODY_BYTES)
    app.add_middleware(SimpleRequestGuard)
    app.add_middleware(TokenMiddleware, get_token=lambda: token)
    if idle is not None:  # after the Host check: a refused request is no use
        app.add_middleware(IdleUse, idle=idle)
    app.add_middleware(
        HostGuard,
        names=allowed_hosts(host, extra_hosts),
        any_ip=host in WILDCARD_HOSTS,
    )
    return app


def _add_error_handlers(app: FastAPI) -> None:
    """Refusals are 4xx with a message saying what is valid; a retry is a 503; a
    server bug is a 500 with its traceback logged."""

    @app.exception_handler(RequestValidationError)
    async def _on_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(
            status_code=422,
            content={
                "detail": _validation_message(exc),
                "errors": jsonable(_errors(exc)),
            },
        )

    @app.exception_handler(BalanceLabError)
    async def _on_refused(_: Request, exc: BalanceLabError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": str(exc)})

    @app.exception_handler(LoadInProgress)
    async def _on_loading(_: Request, exc: LoadInProgress) -> JSONResponse:
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    @app.exception_handler(SimulationUnavailable)
    async def _on_down(_: Request, exc: SimulationUnavailable) -> JSONResponse:
        return JSONResponse(status_code=503, content={"detail": str(exc)})

    @app.exception_handler(Exception)
    async def _on_bug(request: Request, exc: Exception) -> JSONResponse:
        # a server bug: logged with its traceback, answered 500 (never a 422)
        log.error("%s %s failed", request.method, request.url.path, exc_info=exc)
        return JSONResponse(status_code=500, content={"detail": "internal error"})

    @app.exception_handler(FutureTimeout)
    async def _on_timeout(_: Request, exc: FutureTimeout) -> JSONResponse:
        return JSONResponse(
            status_code=503, content={"detail": "simulation busy, retry"}
        )


def _errors(exc: RequestValidationError) -> list[dict[str, Any]]:
    return [
        {"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")}
        for e in exc.errors()
    ]


def idle_json(idle: IdleSuspend | None) -> dict[str, Any]:
    """The idle suspension's part of ``/api/state`` and ``/api/health``."""
    if idle is None:
        return {
            "suspended": False,
            "suspended_reason": None,
            "idle": {"idle_suspend_after": None},
        }
    status = idle.status()
    return {
        "suspended": status.pop("suspended"),
        "suspended_reason": status.pop("suspended_reason"),
        "idle": status,
    }


def _simulation_router(
    sim: SimulationHandle, cache: ContactsCache, idle: IdleSuspend | None = None
) -> APIRouter:
    router = APIRouter(prefix="/api", tags=["simulation"])

    submit = _submitter(sim, cache)

    def run(command: Command[Any]) -> dict[str, Any]:
        submit(command)
        return snapshot_json(sim.snapshot, sim.running)

    @router.get("/health", response_model=None)
    def health() -> dict[str, Any] | JSONResponse:
        """Liveness: ``{"status": "ok"}`` while the simulation runs, else 503
        ``{"status": "stopped"}`` (e.g. its process is being restarted), so a
        container health check or a load balancer sees it. ``suspended``: the
        lab sleeps for lack of use (ok all the same); this request does not
        count as use, so it never wakes the lab. ``time``: simulated time [s]
        (it stands still while the lab is suspended or paused)."""
        answer = {"time": sim.snapshot.time, **idle_json(idle)}
        if sim.running:
            return {"status": "ok", **answer}
        return JSONResponse(status_code=503, content={"status": "stopped", **answer})

    @router.get("/state")
    def state() -> dict[str, Any]:
        """The newest simulation state. A request counts as use: it wakes a
        suspended lab first, so the answer says ``suspended: false`` and
        ``idle.last_wake`` tells what woke it after how long."""
        return {**snapshot_json(sim.snapshot, sim.running), **idle_json(idle)}

    @router.post("/reset")
    def reset(body: EmptyBody | None = Body(default=None)) -> dict[str, Any]:
        """Back to the start pose at t = 0."""
        return run(Reset())

    @router.post("/pause")
    def pause(body: EmptyBody | None = Body(default=None)) -> dict[str, Any]:
        """Freeze simulated time (viewers keep streaming)."""
        return run(SetPaused(True))

    @router.post("/resume")
    def resume(body: EmptyBody | None = Body(default=None)) -> dict[str, Any]:
        """Continue after a pause."""
        return run(SetPaused(False))

    @router.post("/simulation")
    def settings(body: SimulationSettings) -> dict[str, Any]:
        """``realtime_factor`` in [0, 100]; 0 = as fast as possible."""
        return run(SetRealtimeFactor(body.realtime_factor))

    return router


def _submitter(sim: SimulationHandle, cache: ContactsCache) -> Any:
    """``submit(command)``: run it; the cached contact state is stale after."""

    def submit(command: Command[Any]) -> Any:
        try:
            return sim.run(command)
        finally:
            cache.invalidate()

    return submit


def _controller_router(sim: SimulationHandle, cache: ContactsCache) -> APIRouter:
    router = APIRouter(prefix="/api", tags=["simulation"])
    submit = _submitter(sim, cache)

    @router.get("/controller")
    def controller() -> dict[str, Any]:
        """Controller mode, the valid modes and the current gains (with names)."""
        ctrl = sim.controller_view()
        return {
            "mode": ctrl.mode,
            "modes": list(MODES),
            "active": ctrl.active,
            "gains": asdict(ctrl.gains),
            "k_b": ctrl.k_b,
            "actuation_aware": ctrl.actuation_aware,
            "auto_contacts": ctrl.auto_contacts,
        }

    @router.post("/controller")
    def set_controller(body: ControllerSettings) -> dict[str, Any]:
        """Switch mode (no reset) and/or change gains; all-or-nothing."""
        sim.controller_view().gains.updated(body.gains)  # validate first
        submit(
            ConfigureController(
                body.mode,
                tuple(body.gains.items()),
                body.actuation_aware,
                body.auto_contacts,
            )
        )
        return controller()

    @router.get("/bodies")
    def bodies() -> dict[str, Any]:
        """Names accepted by POST /api/forces."""
        scene = sim.scene_description
        return {"aliases": scene.body_aliases, "links": list(scene.robot_bodies)}

    @router.get("/forces")
    def forces() -> dict[str, Any]:
        """Active external forces."""
        return {"forces": [f.as_json() for f in sim.snapshot.forces]}

    @router.post("/forces")
    def add_force(body: ForceRequest) -> dict[str, Any]:
        """Apply a force to a robot link; a refused request changes nothing."""
        submit(
            AddForce(
                body.body,
                tuple(body.force),
                tuple(body.point) if body.point is not None else None,
                body.duration,
            )
        )
        return {"forces": [f.as_json() for f in sim.snapshot.forces]}

    @router.delete("/forces")
    def clear_forces(body: EmptyBody | None = Body(default=None)) -> dict[str, Any]:
        """Remove all external forces. (The optional empty JSON body lets the docs'
        "Try it out" send the JSON content type every change must carry.)"""
        submit(ClearForces())
        return {"forces": []}

    return router


def _scenario_router(sim: SimulationHandle, cache: ContactsCache) -> APIRouter:
    router = APIRouter(prefix="/api", tags=["contacts and scenarios"])

    @router.get("/contacts")
    def contacts() -> dict[str, Any]:
        """End-effectors in contact, the active configuration, and every candidate
        configuration with whether it is reachable now (and why not)."""
        return cache.get()

    @router.post("/contacts/switch")
    def switch(body: SwitchRequest) -> dict[str, Any]:
        """Start a contact switch (Algorithm 1); refused with a reason if impossible."""
        try:
            return jsonable(sim.run(SwitchContacts(tuple(body.configuration))))
        finally:
            cache.invalidate()

    @router.post("/end_effectors/move")
    def move(body: MoveRequest) -> dict[str, Any]:
        """Move an interaction end-effector's compliance target along a line."""
        try:
            sim.run(
                MoveEndEffector(body.end_effector, tuple(body.target), body.duration)
            )
        finally:
            cache.invalidate()
        return {"ok": True}

    @router.get("/scenarios")
    def scenarios() -> dict[str, Any]:
        """The scenario names (files in scenarios/) and their descriptions."""
        out = []
        for name in scenario_names():
            try:
                spec = load_scenario(name)
                out.append(
                    {
                        "name": name,
                        "description": spec.description,
                        "variant": spec.variant,
                        "duration": spec.duration,
                    }
                )
            except BalanceLabError as exc:
                out.append({"name": name, "error": str(exc)})
        return {"current": sim.snapshot.scenario, "scenarios": out}

    @router.post(
        "/scenario",
        responses={409: {"description": "another scenario load is under way"}},
    )
    def set_scenario(body: ScenarioRequest) -> dict[str, Any]:
        """Load a scenario by name (never a path); resets the simulation. One load
        at a time, from the API and the viewers alike: while one runs (seconds)
        the others are answered 409 at once."""
        load_scenario(body.name)  # validate before touching anything
        try:
            sim.run(LoadScenario(body.name), timeout=60.0)
        finally:
            cache.invalidate()
        return snapshot_json(sim.snapshot, sim.running)

    return router


def _mount_web(app: FastAPI) -> None:
    index = WEB_DIR / "index.html"

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def landing(request: Request) -> HTMLResponse:
        port = request.app.state.viser_port
        # a JS string literal: escape quotes, and "<" so it cannot end the script
        view_url = json.dumps(request.app.state.view_url or "")[1:-1]
        # behind a proxy at a prefix the page's own links keep the prefix, and the
        # curl examples name the address the reader used (the Host header passed
        # the host check; escaped all the same)
        root = html_escape(request.scope.get("root_path", "").rstrip("/"))
        api_base = html_escape(str(request.base_url).rstrip("/"))
        html = (
            index.read_text()
            .replace("{{VISER_PORT}}", str(port or 8080))
            .replace("{{VIEW_URL}}", view_url.replace("<", "\\u003c"))
            .replace("{{ROOT}}", root)
            .replace("{{API_BASE}}", api_base)
        )
        return HTMLResponse(html.replace("{{LESSONS}}", lessons_html()))

    if WEB_DIR.is_dir():
        app.mount("/web", StaticFiles(directory=WEB_DIR), name="web")
