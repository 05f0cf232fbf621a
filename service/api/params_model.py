"""The API's model of a job's parameters (pydantic), generated from the parameter table
(:data:`service.params.PARAMETERS`): the request schema of ``params`` in ``POST /v1/jobs``
and the parameters of every job in a response. Its validation is the table's own
(:func:`service.params.job_params`), so a bad field gets the same message as on the command
line, its name in the problem's ``field``."""

from __future__ import annotations

from typing import Any, Literal, Mapping, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, create_model, model_validator
from pydantic_core import PydanticCustomError

from analysis.params import ROI_MEMBERS, InvalidParameter, Param
from service.params import PARAMETER, PARAMETERS, job_params


# --- the API's model -----------------------------------------------------------------------
def _annotation(p: Param, roi_model):
    ann = {
        "int": int,
        "number": float,
        "text": str,
        "choice": Literal[p.choices] if p.choices else str,
        "heights": Union[list[float], Literal["auto"]],
        "xy": list[float],
        "object": roi_model,
    }[p.kind]
    return Optional[ann] if p.nullable else ann


def _constraints(p: Param) -> dict:
    """The JSON-schema keywords of the row's range (on the non-null branch)."""
    c: dict[str, Any] = {}
    if p.kind in ("int", "number"):
        if p.low is not None:
            c["exclusiveMinimum" if p.low_open else "minimum"] = p.low
        if p.high is not None:
            c["maximum"] = p.high
    if p.kind == "text":
        c["minLength"] = 1
        if p.pattern:
            c["pattern"] = f"^{p.pattern}$"
        if p.max_length:
            c["maxLength"] = p.max_length
    if p.kind == "xy":
        c["minItems"] = c["maxItems"] = 2
    return c


def _schema_extra(p: Param):
    def extra(schema: dict) -> None:
        branch = next((s for s in schema.get("anyOf", ()) if s.get("type") not in (None, "null")), schema)
        if p.kind == "heights":
            branch = next(s for s in schema["anyOf"] if s.get("type") == "array")
            branch["minItems"] = 2
        branch.update(_constraints(p))
        if p.unit:
            schema["x-unit"] = p.unit

    return extra


def _field(p: Param, roi_model=None):
    desc = f"{p.help}. Accepts {p.range_words()}."
    return (
        _annotation(p, roi_model),
        Field(p.to_json(p.default), description=desc, json_schema_extra=_schema_extra(p)),
    )


def _as_pydantic(exc: InvalidParameter) -> PydanticCustomError:
    """The table's message as a pydantic error, the field in its ctx."""
    return PydanticCustomError("invalid_parameter", "{message}", {"message": exc.message, "field": exc.field})


def _check_job(cls, data):
    """JobParams' validation is :func:`job_params` (the model then holds the JSON form)."""
    if not isinstance(data, Mapping):
        raise PydanticCustomError("invalid_parameters", "params must be a JSON object")
    try:
        return job_params(data)
    except InvalidParameter as exc:
        raise _as_pydantic(exc) from None


def _check_roi(cls, data):
    """RoiParams' validation (when the model is used on its own): the roi row's."""
    try:
        PARAMETER["roi"].check(data)
    except InvalidParameter as exc:
        raise _as_pydantic(exc) from None
    return data


RoiParams = create_model(
    "RoiParams",
    __config__=ConfigDict(extra="forbid", allow_inf_nan=False),
    __doc__=PARAMETER["roi"].help,
    __validators__={"check": model_validator(mode="before")(classmethod(_check_roi))},
    **{m.name.split(".")[-1]: _field(m) for m in ROI_MEMBERS},
)
JobParams = create_model(
    "JobParams",
    __config__=ConfigDict(extra="forbid", allow_inf_nan=False),
    __validators__={"check": model_validator(mode="before")(classmethod(_check_job))},
    __doc__="Analysis and export parameters of a job (spec section 1): one table, service.params.PARAMETERS.",
    **{p.name: _field(p, RoiParams) for p in PARAMETERS},
)


def params_model(stored: Mapping[str, Any]) -> BaseModel:
    """A stored job's parameters as the response model, without validating them again
    (older jobs lack later parameters: their defaults are shown)."""
    values = {p.name: stored.get(p.name, p.to_json(p.default)) for p in PARAMETERS}
    if isinstance(values["roi"], Mapping):
        values["roi"] = RoiParams.model_construct(**values["roi"])
    return JobParams.model_construct(**values)
