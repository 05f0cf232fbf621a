"""The API's response bodies (pydantic), and how a stored job becomes one.

Times are RFC 3339 strings in UTC with milliseconds (``2026-12-12T03:48:54.046Z``), as HTTP
clients and BIM tools read them; the store keeps epoch seconds.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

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


class _RunOut(BaseModel):
    """What an analysis job and a comparison share: their run through the queue."""

    id: str = Field(description="32 hexadecimal digits")
    status: Status
    progress: float
    stage: str | None = None
    created_at: Timestamp
    started_at: Timestamp | None = None
    finished_at: Timestamp | None = None
    attempts: int


class JobOut(_RunOut):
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


def _run_fields(job: Job) -> dict:
    """The _RunOut fields of a stored run, with its error and artifacts."""
    err = JobError(code=job.error_code, message=job.error_message or "") if job.error_code else None
    return dict(id=job.id, status=job.status, progress=job.progress, stage=job.stage,
                created_at=rfc3339(job.created_at), started_at=rfc3339(job.started_at),
                finished_at=rfc3339(job.finished_at), attempts=job.attempts, error=err, artifacts=job.artifacts)


def job_out(job: Job) -> JobOut:
    return JobOut(**_run_fields(job), filename=job.filename, input_size=job.input_size,
                  input_sha256=job.input_sha256, input_format=job.input_format, params=params_model(job.params),
                  warnings=[JobWarning(**w) for w in job.warnings], peak_rss_mb=job.peak_rss_mb)


# --- comparisons (issue 11) ----------------------------------------------------------------
JobRef = Annotated[str, Field(pattern="^[0-9a-f]{32}$", description="a finished analysis job's id",
                              examples=["6f0c2d9a4b1e4c7f8a3d5e6f7a8b9c0d"])]
# the cloud-to-cloud truncation (spec 15): the default, and a range that keeps it a distance
# between surfaces of one tower (a metre is already a different wall)
THRESHOLD_M, THRESHOLD_MAX_M = 0.05, 1.0


class ComparisonIn(BaseModel):
    """Two finished analyses of the caller's to compare (spec 15): differences B - A."""

    model_config = ConfigDict(extra="forbid")
    a: JobRef
    b: JobRef
    threshold_m: float = Field(THRESHOLD_M, gt=0, le=THRESHOLD_MAX_M,
                               description="cloud-to-cloud distances are truncated here (m)")


class ComparisonOut(_RunOut):
    a: str = Field(description="the analysis A (the reference)")
    b: str = Field(description="the analysis B (B - A is reported)")
    threshold_m: float
    error: JobError | None = None
    artifacts: list[str]


class ComparisonList(BaseModel):
    items: list[ComparisonOut]
    total: int
    limit: int
    offset: int


def comparison_out(job: Job) -> ComparisonOut:
    return ComparisonOut(**_run_fields(job), a=job.ref_a or "", b=job.ref_b or "",
                         threshold_m=job.params.get("threshold_m", THRESHOLD_M))


# --- a tower's history (issue 11) ------------------------------------------------------------
class HistoryEpochOut(BaseModel):
    job: str
    date: Timestamp = Field(description="the analysis's survey_date, else when it was submitted (UTC)")
    filename: str
    comparable: bool = Field(description="the same N and number of segments as the first epoch")
    reason: str | None = None


class HistoryPointOut(BaseModel):
    job: str
    value: float | None
    sigma: float | None
    change: float | None = Field(None, description="change from the previous comparable epoch")
    change_sigma: float | None = None
    significant: bool | None = Field(None, description="|change| > 2 sigma")


class HistorySeriesOut(BaseModel):
    level: Literal["axis", "wall", "transition"]
    quantity: str = Field(description="the report key (a transition's components as t_mm[0..2])")
    unit: str
    segment: int = Field(description="1-based segment (a transition's lower one)")
    wall: int | None = None
    label: str | None = None
    points: list[HistoryPointOut]


class HistoryOut(BaseModel):
    tower_id: str
    significance_sigmas: float
    epochs: list[HistoryEpochOut]
    series: list[HistorySeriesOut]
    flagged: list[str] = Field(description="'<job> <level> <segment> [<wall label>] <quantity>' of each change "
                                           "beyond 2 sigma")


def history_out(tower_id: str, trend, jobs: dict[str, Job]) -> HistoryOut:
    """The typed :class:`analysis.history.Trend` of the caller's jobs ``{id: Job}``."""
    from analysis.history import SIGNIFICANCE

    epochs = [HistoryEpochOut(job=e.name, date=rfc3339(e.date_s), filename=jobs[e.name].filename,
                              comparable=e.comparable, reason=e.reason) for e in trend.epochs]
    series = [HistorySeriesOut(level=s.level, quantity=s.key, unit=s.unit, segment=s.segment, wall=s.wall,
                               label=s.label, points=[HistoryPointOut(job=p.epoch, value=p.value, sigma=p.sigma,
                                                                      change=p.change, change_sigma=p.change_sigma,
                                                                      significant=p.significant) for p in s.points])
              for s in trend.series]
    flagged = [" ".join(str(x) for x in (p.epoch, s.level, s.segment, s.label, s.key) if x is not None)
               for s, p in trend.flagged()]
    return HistoryOut(tower_id=tower_id, significance_sigmas=SIGNIFICANCE, epochs=epochs, series=series,
                      flagged=flagged)
