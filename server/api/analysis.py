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

Public API: ``router`` (a FastAPI ``APIRouter``); request/response models.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Coroutine
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from pydantic import BaseModel, ConfigDict, Field, model_validator

from server.core.errors import BalanceLabError, ContactError
from server.stability.balance_potential import (
    BalancePotential,
    interaction_wrench_at_origin,
)
from server.stability.contact_model import Contact
from server.stability.equilibrium_lp import static_equilibrium_lp
from server.stability.giwc import compute_giwc
from server.stability.support_areas import static_com_polygon

log = logging.getLogger(__name__)

MAX_CONTACTS = 8
MAX_EXACT_CONTACTS = 2
"""The exact GIWC takes ~0.1–0.5 s for 2 contacts and seconds for 3: refused."""
MAX_INTERACTIONS = 16

Coordinate = Annotated[float, Field(ge=-100.0, le=100.0, description="[m]")]
RotationEntry = Annotated[float, Field(ge=-1.001, le=1.001)]
Extent = Annotated[float, Field(ge=0.0, le=2.0, description="[m]")]
ForceComponent = Annotated[float, Field(ge=-1e5, le=1e5, description="[N]")]
TorqueComponent = Annotated[float, Field(ge=-1e5, le=1e5, description="[N·m]")]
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
    friction: float = Field(gt=0.0, le=5.0)
    min_normal_force: float = Field(default=0.0, ge=0.0, le=1e5, description="[N]")
    max_normal_force: float | None = Field(
        default=None, gt=0.0, le=1e5, description="[N]; null = unbounded"
    )
    torsion: Literal["exact", "paper"] = "exact"


class InteractionIn(_Strict):
    """A wrench acting ON the robot: force at a point plus a pure torque."""

    point: Vector3
    force: tuple[ForceComponent, ForceComponent, ForceComponent]
    torque: tuple[TorqueComponent, TorqueComponent, TorqueComponent] = (0.0, 0.0, 0.0)


class EquilibriumRequest(_Strict):
    contacts: list[ContactIn] = Field(min_length=1, max_length=MAX_CONTACTS)
    mass: float = Field(gt=0.0, le=1000.0, description="[kg]")
    com: Vector3
    interaction_wrenches: list[InteractionIn] = Field(
        default_factory=list, max_length=MAX_INTERACTIONS
    )
    method: Literal["fast", "exact"] = "fast"

    @model_validator(mode="after")
    def _check(self) -> EquilibriumRequest:
        names = [c.name for c in self.contacts]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"contact names must be distinct; repeated: {repeated}")
        if self.method == "exact" and len(self.contacts) > MAX_EXACT_CONTACTS:
            raise ValueError(
                f"method 'exact' accepts at most {MAX_EXACT_CONTACTS} contacts, "
                f"got {len(self.contacts)}; use method 'fast'"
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
                )
            )
        except ContactError as exc:
            raise ContactError(f"contacts[{i}]: {exc}") from None
    return out


def _analyse(body: EquilibriumRequest) -> EquilibriumResponse:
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
    try:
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


@router.post("/equilibrium", response_model=EquilibriumResponse)
def equilibrium(body: EquilibriumRequest) -> EquilibriumResponse | JSONResponse:
    """Static equilibrium of a stance: exact feasibility, GIWC margin, H, argmin H."""
    try:
        return _analyse(body)
    except BalanceLabError as exc:  # the stance is refused (a client error)
        return _refuse(str(exc))
    # anything else is a server bug: FastAPI answers 500 and logs the traceback
