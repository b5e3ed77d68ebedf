"""Request bodies of the JSON API (server/api/routes.py), as strict pydantic models.

Unknown fields are refused naming the allowed ones; numbers must be finite; sizes
and ranges are part of the schema, so FastAPI refuses a bad body with 422 before
any route code runs, and the OpenAPI docs (``/docs``) show every limit.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    field_validator,
    model_validator,
)

from server.sim.pacing import MAX_FACTOR, MIN_FACTOR, check_factor


class StrictModel(BaseModel):
    """Request body base: unknown fields are refused, naming the allowed ones."""

    model_config = ConfigDict(extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _known_fields_only(cls, data: Any) -> Any:
        if isinstance(data, dict):
            unknown = sorted(set(data) - set(cls.model_fields))
            if unknown:
                allowed = ", ".join(cls.model_fields) or "none"
                raise ValueError(
                    f"unknown field(s) {unknown}; allowed fields: {allowed}"
                )
        return data


class EmptyBody(StrictModel):
    """No fields; an empty JSON object or no body at all."""


FiniteFloat = Annotated[float, Field(allow_inf_nan=False, strict=True)]
"""A JSON number: strings ("2") and booleans (true) are refused, not converted."""
Vector3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class ControllerSettings(StrictModel):
    mode: Literal["giwc", "com_compliance"] | None = Field(
        default=None, description="giwc (the paper) or com_compliance (ref. [5])"
    )
    gains: dict[str, FiniteFloat] = Field(
        default_factory=dict,
        description="gain name -> value; names as in GET /api/controller",
    )
    actuation_aware: StrictBool | None = Field(
        default=None,
        description=(
            "true: every balancing contact's set includes its limb's actuation "
            "wrench set at the current posture (joint effort limits); false: the "
            "paper's contact sets (eq. 6) alone; null: unchanged"
        ),
    )
    auto_contacts: StrictBool | None = Field(
        default=None,
        description=(
            "true: the controller starts Algorithm 1 by itself towards a "
            "configuration of supported end-effectors (keeping every foot down) "
            "whose optimal H is 25 % lower than the active one's for 1 s; the "
            "reason shows in GET /api/contacts (auto_reason); null: unchanged"
        ),
    )


class ForceRequest(StrictModel):
    body: str = Field(
        description=(
            "robot link or alias (left_hand, right_hand, left_foot, right_foot, "
            "torso, pelvis)"
        )
    )
    force: Vector3 = Field(description="[N] world axes; |force| <= 2500 N")
    point: Vector3 | None = Field(
        default=None, description="[m] application point in the body frame"
    )
    duration: FiniteFloat | None = Field(
        default=None,
        gt=0,
        le=3600,
        description="[s] of simulated time; null = until cleared",
    )


class SwitchRequest(StrictModel):
    configuration: list[str] = Field(
        min_length=1,
        max_length=4,
        description='the new balancing end-effectors, e.g. ["left_foot", "right_hand"]',
    )


class MoveRequest(StrictModel):
    end_effector: str = Field(
        description="an interaction end-effector, e.g. right_hand"
    )
    target: Vector3 = Field(description="[m] world position of its compliance target")
    duration: FiniteFloat = Field(gt=0, le=600, description="[s] of simulated time")


class ScenarioRequest(StrictModel):
    name: str = Field(max_length=64, description="a name from GET /api/scenarios")


class SimulationSettings(StrictModel):
    realtime_factor: float = Field(
        ge=0.0,
        le=MAX_FACTOR,
        allow_inf_nan=False,
        strict=True,
        description=f"0 = as fast as possible, else in [{MIN_FACTOR:g}, "
        f"{MAX_FACTOR:g}] (simulated seconds per wall second)",
    )

    @field_validator("realtime_factor")
    @classmethod
    def _not_glacial(cls, value: float) -> float:
        return check_factor(value)
