"""The API's response bodies (pydantic), and how a stored job becomes one.

Times are RFC 3339 strings in UTC with milliseconds (``2026-12-12T03:48:54.046Z``), as HTTP
clients and BIM tools read them; the store keeps epoch seconds.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Annotated, Literal

from pydantic import BaseModel, Field

from service.params import JobParams, params_model
from service.store import STATUSES, Job

Status = Literal[STATUSES]  # type: ignore[valid-type]
Timestamp = Annotated[str, Field(json_schema_extra={"format": "date-time"},
                                 examples=["2026-12-12T03:48:54.046Z"])]


def rfc3339(epoch_s: float | None) -> str | None:
    """``2026-12-12T03:48:54.046Z`` for epoch seconds (None stays None)."""
    if epoch_s is None:
        return None
    return datetime.fromtimestamp(epoch_s, tz=timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JobError(BaseModel):
    code: str
    message: str


class JobWarning(BaseModel):
    """A warning of the job's report (spec 20, issue 5): something to know about a result."""

    code: str
    message: str
    segment: int | None = Field(None, description="1-based segment, or null")
    wall: int | None = Field(None, description="wall index eta, or null")


class JobOut(BaseModel):
    id: str = Field(description="32 hexadecimal digits")
    status: Status
    progress: float
    stage: str | None = None
    created_at: Timestamp
    started_at: Timestamp | None = None
    finished_at: Timestamp | None = None
    attempts: int
    filename: str
    input_size: int
    input_sha256: str
    input_format: str
    params: JobParams
    error: JobError | None = None
    warnings: list[JobWarning] = Field(default_factory=list, description="the report's warnings, once the job succeeded")
    artifacts: list[str]
    peak_rss_mb: float | None = Field(None, description="peak resident memory of the last run's analysis process (MB)")


class JobList(BaseModel):
    items: list[JobOut]
    total: int
    limit: int
    offset: int


class ArtifactOut(BaseModel):
    name: str
    size: int
    media_type: str
    url: str


class ArtifactList(BaseModel):
    items: list[ArtifactOut]


class HealthOut(BaseModel):
    status: Literal["ok"]
    version: str


class ReadyOut(BaseModel):
    status: Literal["ready"]
    store: bool
    queue: bool


def job_out(job: Job) -> JobOut:
    err = JobError(code=job.error_code, message=job.error_message or "") if job.error_code else None
    return JobOut(id=job.id, status=job.status, progress=job.progress, stage=job.stage,
                  created_at=rfc3339(job.created_at), started_at=rfc3339(job.started_at),
                  finished_at=rfc3339(job.finished_at), attempts=job.attempts, filename=job.filename,
                  input_size=job.input_size, input_sha256=job.input_sha256, input_format=job.input_format,
                  params=params_model(job.params), error=err, warnings=[JobWarning(**w) for w in job.warnings],
                  artifacts=job.artifacts, peak_rss_mb=job.peak_rss_mb)
