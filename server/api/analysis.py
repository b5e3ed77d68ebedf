"""Analysis API: static-equilibrium analysis of a stance, independent of the simulation.

``POST /api/analysis/equilibrium`` takes contacts, the robot mass, its CoM and the
interaction wrenches (acting ON the robot) and returns:

* ``feasible`` / ``exact_feasible`` — **exact** static feasibility: an LP over the
  per-contact wrenches (each in its contact's set, eq. 6) balancing gravity
  (g = 9.81 m/s², z up) and the interaction wrenches (eq. 9). It does not use the
  GIWC, so it is exact even where the GIWC below is an approximation.
* ``giwc_feasible``, ``margin`` (min_i d_i [N]), ``potential`` (H [1/N], null
  outside), ``gradient`` (∇H [1/(N·m)], null outside), ``optimal_com_xy``,
  ``optimal_potential``, ``num_faces``, ``static_com_polygon`` — from the GIWC
  (``method``: ``"fast"`` conservative inner approximation, the controller's; or
  ``"exact"``, at most 2 contacts), in the normalized wrench space of
  :mod:`server.stability.giwc` (``reference_point``, ``characteristic_length``).

Bodies are strict: unknown fields, non-finite numbers, wrong shapes and values out
of range are refused with 422 naming the field and the valid range; so is a contact
the contact model rejects (e.g. a non-orthonormal rotation). The handler never
answers 500: a failure of the GIWC computation degrades to ``giwc_error`` with the
exact LP answer still given.

**Limits** (in the OpenAPI schema too; over them: 422 naming the limit). They
were chosen from the cost of each step, measured on the 2-core VM (CPU seconds,
contacts around a circle, each yawed, 2026-12-17, quiet machine):

========  ======  =========================  ==================================
contacts  LP      whole request, no caps     whole request, all with max_normal_force
========  ======  =========================  ==================================
1         3 ms    0.01 s                     0.01 s
2         3 ms    0.01 s                     0.01 s
3         3 ms    0.03 s                     0.04 s
4         3 ms    0.07 s                     0.18 s
5         6 ms    0.15 s                     1.5 s
6         3 ms    0.27 s                     6.6 s
7         4 ms    0.31 s                     18 s
8         4 ms    0.52 s                     70 s
========  ======  =========================  ==================================

The exact LP stays in milliseconds; the GIWC's fast route sums one 5-vertex
polytope per contact with ``max_normal_force``, so its cost grows about fivefold
per such contact (4 in random 3-D orientations: 0.4 s). Hence at most
:data:`MAX_CONTACTS` contacts, of which at most :data:`MAX_BOUNDED_CONTACTS` with
``max_normal_force`` (``LAB_ANALYSIS_MAX_BOUNDED_CONTACTS`` changes it, up to 8),
``method="exact"`` for at most :data:`MAX_EXACT_CONTACTS`, at most
:data:`MAX_INTERACTIONS` interaction wrenches; each contact is a rectangle (4
corners). What the counts cannot foresee (a stance whose geometry makes qhull
slow) the time limit stops: the analysis runs in a worker process
(:mod:`server.api.analysis_pool`) and is answered 504 after
``LAB_ANALYSIS_TIMEOUT`` (10 s); when the workers are busy and the queue is full,
429 with ``Retry-After``.

Public API: ``router`` (a FastAPI ``APIRouter``); request/response models;
:func:`analyse` (what a worker runs).
"""

from __future__ import annotations

import logging
import math
import os
import threading
from collections.abc import Callable, Coroutine
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.api.analysis_pool import (
    AnalysisPool,
    AnalysisTimeout,
    PoolBusy,
    WorkerFailed,
    pool_settings,
)
from server.core.errors import BalanceLabError, ContactError
from server.sim.commands import RunningStance
from server.stability.actuation import LimbActuation, actuation_rows_local
from server.stability.balance_potential import (
    BalancePotential,
    interaction_wrench_at_origin,
)
from server.stability.contact_model import Contact
from server.stability.equilibrium_lp import static_equilibrium_lp
from server.stability.feasible_region import com_feasible_region
from server.stability.giwc import compute_giwc
from server.stability.support_areas import static_com_polygon

log = logging.getLogger(__name__)

MAX_CONTACTS = 8
"""Most contacts in one request (8 without force caps: ≈ 0.5 s)."""


def _bounded_limit() -> int:
    text = os.environ.get("LAB_ANALYSIS_MAX_BOUNDED_CONTACTS", "")
    if not text:
        return 4
    if not text.isdigit() or not 1 <= int(text) <= MAX_CONTACTS:
        raise BalanceLabError(
            f"LAB_ANALYSIS_MAX_BOUNDED_CONTACTS must be in [1, {MAX_CONTACTS}], "
            f"got {text!r}"
        )
    return int(text)


MAX_BOUNDED_CONTACTS = _bounded_limit()
"""Most contacts with ``max_normal_force`` (4: ≤ 0.4 s; 5 took 1.5–2.5 s, 8 took
70 s); ``LAB_ANALYSIS_MAX_BOUNDED_CONTACTS`` overrides it."""
MAX_EXACT_CONTACTS = 2
"""The exact GIWC takes ~0.1–0.5 s for 2 contacts and seconds for 3: refused."""
MAX_INTERACTIONS = 16

Coordinate = Annotated[
    float, Field(ge=-100.0, le=100.0, strict=True, description="[m]")
]
RotationEntry = Annotated[float, Field(ge=-1.001, le=1.001, strict=True)]
Extent = Annotated[float, Field(ge=0.0, le=2.0, strict=True, description="[m]")]
ForceComponent = Annotated[
    float, Field(ge=-1e5, le=1e5, strict=True, description="[N]")
]
TorqueComponent = Annotated[
    float, Field(ge=-1e5, le=1e5, strict=True, description="[N·m]")
]
Vector3 = tuple[Coordinate, Coordinate, Coordinate]
RotationRow = tuple[RotationEntry, RotationEntry, RotationEntry]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ContactIn(_Strict):
    """One balancing contact (see :class:`server.stability.contact_model.Contact`)."""

    name: str = Field(min_length=1, max_length=64)
    position: Vector3
    rotation: tuple[RotationRow, RotationRow, RotationRow] = Field(
        description="world-from-contact, z = normal into the robot (orthonormal)"
    )
    half_extents: tuple[Extent, Extent]
    friction: float = Field(gt=0.0, le=5.0, strict=True)
    min_normal_force: float = Field(
        default=0.0, ge=0.0, le=1e5, strict=True, description="[N]"
    )
    max_normal_force: float | None = Field(
        default=None,
        gt=0.0,
        strict=True,
        le=1e5,
        description=(
            f"[N]; null = unbounded. At most {MAX_BOUNDED_CONTACTS} contacts of a "
            "request may have one: each multiplies the cost of the GIWC by about 5"
        ),
    )
    torsion: Literal["exact", "paper"] = "exact"
    actuation: ActuationIn | None = Field(
        default=None,
        description=(
            "the contact's limb at its posture: its set is intersected with "
            "{w : |g − Jᵀw| ≤ τ_max} (w at the contact point, world axes)"
        ),
    )


JointTorque = Annotated[float, Field(ge=-1e4, le=1e4, description="[N·m]")]
JacobianEntry = Annotated[float, Field(ge=-100.0, le=100.0)]
MAX_LIMB_JOINTS = 12


class ActuationIn(_Strict):
    """One limb's joints at one posture (server/stability/actuation.py, eq. A1)."""

    jacobian: list[list[JacobianEntry]] = Field(
        min_length=6,
        max_length=6,
        description=(
            "6 rows (linear; angular velocity, world axes) × n joint columns: the "
            f"contact point's twist per joint velocity, 1 ≤ n ≤ {MAX_LIMB_JOINTS}"
        ),
    )
    gravity_torque: list[JointTorque] = Field(
        min_length=1,
        max_length=MAX_LIMB_JOINTS,
        description="[N·m] the limb joints' torque with no contact wrench",
    )
    effort_limit: list[Annotated[float, Field(gt=0.0, le=1e4, description="[N·m]")]] = (
        Field(min_length=1, max_length=MAX_LIMB_JOINTS)
    )

    @model_validator(mode="after")
    def _shapes(self) -> ActuationIn:
        n = len(self.gravity_torque)
        if len(self.effort_limit) != n or any(len(r) != n for r in self.jacobian):
            raise ValueError(
                "actuation: jacobian rows, gravity_torque and effort_limit must "
                f"all have the limb's n joints (gravity_torque has {n})"
            )
        return self


ContactIn.model_rebuild()


class InteractionIn(_Strict):
    """A wrench acting ON the robot: force at a point plus a pure torque."""

    point: Vector3
    force: tuple[ForceComponent, ForceComponent, ForceComponent]
    torque: tuple[TorqueComponent, TorqueComponent, TorqueComponent] = (0.0, 0.0, 0.0)


class EquilibriumRequest(_Strict):
    """A stance to analyse. Limits: 1 to MAX_CONTACTS contacts, at most
    MAX_BOUNDED_CONTACTS of them with ``max_normal_force``, ``method="exact"``
    for at most MAX_EXACT_CONTACTS, at most MAX_INTERACTIONS interaction
    wrenches; the analysis runs at most the pool's timeout (504 after it)."""

    model_config = ConfigDict(
        json_schema_extra={
            "x-limits": {
                "contacts": MAX_CONTACTS,
                "contacts_with_max_normal_force": MAX_BOUNDED_CONTACTS,
                "exact_contacts": MAX_EXACT_CONTACTS,
                "interaction_wrenches": MAX_INTERACTIONS,
            }
        }
    )

    contacts: list[ContactIn] = Field(
        default_factory=list,
        max_length=MAX_CONTACTS,
        description=(
            f"1 to {MAX_CONTACTS} rectangular contacts (4 corners each), at most "
            f"{MAX_BOUNDED_CONTACTS} of them with max_normal_force, at most "
            f"{MAX_EXACT_CONTACTS} with method 'exact'"
        ),
    )
    mass: float | None = Field(
        default=None,
        gt=0.0,
        le=1000.0,
        strict=True,
        description="[kg]; required with contacts",
    )
    com: Vector3 | None = Field(default=None, description="required with contacts")
    interaction_wrenches: list[InteractionIn] = Field(
        default_factory=list,
        max_length=MAX_INTERACTIONS,
        description=f"at most {MAX_INTERACTIONS} wrenches acting on the robot",
    )
    method: Literal["fast", "exact"] = Field(
        default="fast",
        description=(
            "fast: the controller's conservative GIWC; exact: the exact Minkowski "
            f"sum, at most {MAX_EXACT_CONTACTS} contacts, none with actuation"
        ),
    )
    feasible_region: bool = Field(
        default=False,
        description=(
            "also the CoM region of static equilibrium by LP projection, with "
            "each contact's actuation set where given (the feasible region)"
        ),
    )
    running_robot: bool = Field(
        default=False,
        description=(
            "analyse the running lab's robot instead: its balancing contacts "
            "with their limbs' actuation sets at the current posture, its mass, "
            "CoM and interaction wrench (then give no contacts, mass, com or "
            "interaction_wrenches)"
        ),
    )

    @model_validator(mode="after")
    def _check(self) -> EquilibriumRequest:
        if self.running_robot:
            given = [
                name
                for name, value in (
                    ("contacts", self.contacts),
                    ("mass", self.mass),
                    ("com", self.com),
                    ("interaction_wrenches", self.interaction_wrenches),
                )
                if value
            ]
            if given:
                raise ValueError(
                    f"running_robot takes the running lab's stance: give no {given}"
                )
            return self
        if not self.contacts or self.mass is None or self.com is None:
            raise ValueError(
                "give contacts (at least 1), mass and com, or running_robot: true"
            )
        names = [c.name for c in self.contacts]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"contact names must be distinct; repeated: {repeated}")
        bounded = sum(
            c.max_normal_force is not None
            or (c.actuation is not None and c.half_extents == (0.0, 0.0))
            for c in self.contacts
        )
        if bounded > MAX_BOUNDED_CONTACTS:
            raise ValueError(
                f"at most {MAX_BOUNDED_CONTACTS} contacts may have max_normal_force "
                f"(got {bounded}): each multiplies the cost of the GIWC by about 5"
            )
        if self.method == "exact" and len(self.contacts) > MAX_EXACT_CONTACTS:
            raise ValueError(
                f"method 'exact' accepts at most {MAX_EXACT_CONTACTS} contacts, "
                f"got {len(self.contacts)}; use method 'fast'"
            )
        if self.method == "exact" and any(c.actuation for c in self.contacts):
            raise ValueError(
                "method 'exact' takes no actuation sets (the exact sum of two "
                "legs' sets, ~300 vertices each, is out of reach); the LP answers "
                "(feasible, feasible_region) are exact with them"
            )
        return self


class EquilibriumResponse(BaseModel):
    feasible: bool
    """Exact static feasibility (LP over per-contact wrenches)."""
    exact_feasible: bool
    giwc_feasible: bool | None
    """CoM strictly inside the GIWC used for H (null if it could not be computed)."""
    margin: float | None
    potential: float | None
    gradient: list[float] | None
    optimal_com_xy: list[float] | None
    optimal_potential: float | None
    num_faces: int
    method: str
    reference_point: list[float] | None
    characteristic_length: float | None
    static_com_polygon: list[list[float]]
    giwc_error: str | None = None
    feasible_region: list[list[float]] | None = None
    """CoM region of static equilibrium (LP projection, with the actuation sets
    given), counter-clockwise [m]; null unless asked for."""
    feasible_region_lps: int | None = None
    normal_force_caps: dict[str, float | None] = Field(default_factory=dict)
    """Each contact's normal-force bound in the fast GIWC [N] (null: none); a
    point contact with actuation gets its limb's cap."""
    stance: EquilibriumRequest | None = None
    """With ``running_robot``: the stance analysed (contacts with actuation,
    mass, CoM, interaction wrench)."""


class _AnalysisRoute(APIRoute):
    """Answers body validation errors itself, so the router works in any app.

    FastAPI's default handler echoes the offending input, and a NaN there makes the
    JSON encoder fail with a 500; here the 422 carries location and message only.
    """

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def checked(request: Request) -> Response:
            try:
                return await handler(request)
            except RequestValidationError as exc:
                errors = [
                    {
                        "loc": [str(p) for p in e.get("loc", ())],
                        "msg": str(e.get("msg", "invalid")),
                    }
                    for e in exc.errors()
                ]
                message = "; ".join(
                    f"{'.'.join(x for x in e['loc'] if x != 'body') or 'body'}: "
                    f"{e['msg']}"
                    for e in errors
                )
                return JSONResponse(
                    status_code=422, content={"detail": message, "errors": errors}
                )

        return checked


router = APIRouter(
    prefix="/api/analysis", tags=["analysis"], route_class=_AnalysisRoute
)


def _refuse(message: str) -> JSONResponse:
    return JSONResponse(status_code=422, content={"detail": message})


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _contacts(body: EquilibriumRequest) -> list[Contact]:
    out = []
    for i, c in enumerate(body.contacts):
        try:
            out.append(
                Contact(
                    c.name,
                    c.position,
                    np.array(c.rotation),
                    c.half_extents,
                    c.friction,
                    c.min_normal_force,
                    c.max_normal_force,
                    c.torsion,
                    _actuation_rows(c),
                )
            )
        except ContactError as exc:
            raise ContactError(f"contacts[{i}]: {exc}") from None
    return out


def _actuation_rows(c: ContactIn) -> tuple | None:
    if c.actuation is None:
        return None
    limb = LimbActuation(
        np.array(c.actuation.jacobian),
        np.array(c.actuation.gravity_torque),
        np.array(c.actuation.effort_limit),
    )
    return actuation_rows_local(limb, np.array(c.rotation))


def analyse(body: EquilibriumRequest) -> EquilibriumResponse:
    """The analysis itself (what a worker process of the pool runs)."""
    assert body.mass is not None and body.com is not None
    contacts = _contacts(body)
    triples = [(w.point, w.force, w.torque) for w in body.interaction_wrenches]
    w_int = interaction_wrench_at_origin(triples)
    com = np.array(body.com)
    exact = static_equilibrium_lp(contacts, body.mass, com, w_int).feasible
    result = EquilibriumResponse(
        feasible=exact,
        exact_feasible=exact,
        giwc_feasible=None,
        margin=None,
        potential=None,
        gradient=None,
        optimal_com_xy=None,
        optimal_potential=None,
        num_faces=0,
        method=body.method,
        reference_point=None,
        characteristic_length=None,
        static_com_polygon=[],
    )
    if body.feasible_region:
        region = com_feasible_region(contacts, body.mass, w_int)
        result.feasible_region = [[float(x), float(y)] for x, y in region.polygon]
        result.feasible_region_lps = region.lps
    try:
        result.normal_force_caps = {c.name: c.giwc_max_normal_force for c in contacts}
        giwc = compute_giwc(contacts, body.method)
        pot = BalancePotential(giwc, body.mass)
        pot.update_interaction_wrench_at_origin(w_int)
        value, grad, inside = pot.evaluate(com[:2])
        opt = pot.argmin()
        polygon = static_com_polygon(pot)
    except BalanceLabError as exc:
        result.giwc_error = str(exc)
        return result
    result.giwc_feasible = bool(inside)
    result.margin = _finite(pot.margin(com[:2]))
    result.potential = _finite(value) if inside else None
    result.gradient = [float(g) for g in grad] if inside else None
    if opt.feasible and opt.com_xy is not None:
        result.optimal_com_xy = [float(v) for v in opt.com_xy]
        result.optimal_potential = _finite(opt.potential)
    result.num_faces = giwc.num_faces
    result.reference_point = [float(v) for v in giwc.reference_point]
    result.characteristic_length = float(giwc.characteristic_length)
    result.static_com_polygon = [[float(x), float(y)] for x, y in polygon]
    return result


def _running_stance(request: Request) -> EquilibriumRequest:
    """The running lab's stance as a request (its limbs' sets at this posture)."""
    sim = getattr(request.app.state, "sim", None)
    if sim is None:
        raise BalanceLabError("running_robot: this app serves no running lab")
    stance = sim.run(RunningStance())
    return EquilibriumRequest(
        contacts=[ContactIn(**c) for c in stance["contacts"]],
        mass=stance["mass"],
        com=stance["com"],
        interaction_wrenches=[InteractionIn(**w) for w in stance["interactions"]],
        feasible_region=True,
    )


ANALYSIS_TARGET = "server.api.analysis:analyse"
"""What the workers run (imported by name in each worker process)."""
_default: AnalysisPool | None = None
_default_lock = threading.Lock()


def make_pool(target: str = ANALYSIS_TARGET) -> AnalysisPool:
    """A pool sized by ``LAB_ANALYSIS_WORKERS`` / ``_QUEUE`` / ``_TIMEOUT``."""
    workers, waiting, timeout = pool_settings()
    return AnalysisPool(target, workers, waiting, timeout)


def _pool(request: Request) -> AnalysisPool:
    """The app's pool (``app.state.analysis_pool``), else one for this process
    (an app that only includes the router)."""
    pool = getattr(request.app.state, "analysis_pool", None)
    if pool is not None:
        return pool
    global _default
    with _default_lock:
        if _default is None:
            _default = make_pool()
        return _default


_RESPONSES: dict[int | str, dict[str, Any]] = {
    422: {"description": "invalid stance, or over a limit (the message names it)"},
    429: {
        "description": "every analysis worker busy and the queue full; see Retry-After"
    },
    504: {"description": "the analysis ran out of time (its worker was killed)"},
}


@router.post("/equilibrium", response_model=EquilibriumResponse, responses=_RESPONSES)
def equilibrium(
    body: EquilibriumRequest, request: Request
) -> EquilibriumResponse | JSONResponse:
    """Static equilibrium of a stance: exact feasibility, GIWC margin, H, argmin H.

    Runs in a worker process with a time limit (504 after it); 429 with
    ``Retry-After`` when every worker is busy and the queue is full. Limits of
    the body: see its schema (``x-limits``)."""
    pool = _pool(request)
    try:
        if body.running_robot:
            body = _running_stance(request)
            result = pool.run(body)
            result.stance = body
            return result
        return pool.run(body)
    except PoolBusy as exc:
        return JSONResponse(
            status_code=429,
            content={"detail": str(exc)},
            headers={"Retry-After": str(exc.retry_after)},
        )
    except AnalysisTimeout as exc:
        return JSONResponse(status_code=504, content={"detail": str(exc)})
    except WorkerFailed as exc:
        log.error("analysis failed: %s", exc)
        return JSONResponse(status_code=500, content={"detail": str(exc)})
    except BalanceLabError as exc:  # the stance is refused (a client error)
        return _refuse(str(exc))
    # anything else is a server bug: FastAPI answers 500 and logs the traceback
