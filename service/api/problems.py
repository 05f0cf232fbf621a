"""RFC 9457 problem responses: the exception routes raise, the JSON they answer with, and the
error responses every operation documents."""

from __future__ import annotations

from fastapi.responses import JSONResponse
from pydantic import BaseModel

PROBLEM = "application/problem+json"
PROBLEM_TYPES = "https://hbim-symmetry.example/problems/"


class Problem(Exception):
    """An answer other than success: status, stable code, detail; ``extra`` members (e.g. the
    ``field`` a parameter error names) join the body."""

    def __init__(self, status: int, code: str, detail: str, headers: dict | None = None, **extra):
        super().__init__(detail)
        self.status, self.code, self.detail, self.headers = status, code, detail, headers or {}
        self.extra = {k: v for k, v in extra.items() if v is not None}


def problem_response(
    status: int, code: str, detail: str, instance: str | None = None, headers=None, **extra
) -> JSONResponse:
    body = {
        "type": PROBLEM_TYPES + code,
        "title": code.replace("_", " "),
        "status": status,
        "detail": detail,
        "code": code,
        **extra,
    }
    if instance:
        body["instance"] = instance
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


class ProblemOut(BaseModel):
    type: str
    title: str
    status: int
    detail: str
    code: str
    instance: str | None = None
    field: str | None = None


def errors(*statuses: int) -> dict:
    """OpenAPI ``responses`` for these problem statuses."""
    ref = {"$ref": "#/components/schemas/ProblemOut"}
    return {s: {"model": ProblemOut, "content": {PROBLEM: {"schema": ref}}} for s in statuses}


RETRY = {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}
# 503: the key's lanes stayed taken by its own requests (service.api.lanes)
ERRORS = errors(400, 401, 404, 422, 429, 503)
ERRORS[429]["headers"] = ERRORS[503]["headers"] = RETRY
SUBMIT_ERRORS = {**ERRORS, **errors(408, 413, 415, 507)}
