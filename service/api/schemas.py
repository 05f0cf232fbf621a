"""The API's response bodies (pydantic), and how a stored job becomes one.

Times are RFC 3339 strings in UTC with milliseconds (``2026-12-12T03:48:54.046Z``), as HTTP
clients and BIM tools read them; the store keeps epoch seconds.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from analysis.compare.params import MIN_PATCH_M2, THRESHOLD_M
from service.api.params_model import JobParams, params_model
from service.store import STATUSES, Job

Status = Literal[STATUSES]  # type: ignore[valid-type]
Timestamp = Annotated[str, Field(json_schema_extra={"format": "date-time"}, examples=["2026-12-12T03:48:54.046Z"])]


def rfc3339(epoch_s: float | None) -> str | None:
    """``2026-12-12T03:48:54.046Z`` for epoch seconds (None stays None)."""
    if epoch_s is None:
        return None
    return datetime.fromtimestamp(epoch_s, tz=timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class JobError(BaseModel):
    code: str
    message: str


class JobWarning(BaseModel):
    """A warning of the job's report (spec 20): something to know about a result."""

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
    warnings: list[JobWarning] = Field(
        default_factory=list, description="the report's warnings, once the job succeeded"
    )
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
    auth: Literal["keys", "open"] = Field(
        description="'keys' when requests need an API key (what a 401 would say anyway), 'open' when they do not"
    )


class ReadyOut(BaseModel):
    status: Literal["ready"]
    store: bool
    queue: bool


def _run_fields(job: Job) -> dict:
    """The _RunOut fields of a stored run, with its error and artifacts."""
    err = JobError(code=job.error_code, message=job.error_message or "") if job.error_code else None
    times = {k: rfc3339(getattr(job, k)) for k in ("created_at", "started_at", "finished_at")}
    same = {k: getattr(job, k) for k in ("id", "status", "progress", "stage", "attempts", "artifacts")}
    return {**same, **times, "error": err}


def job_out(job: Job) -> JobOut:
    same = {k: getattr(job, k) for k in ("filename", "input_size", "input_sha256", "input_format", "peak_rss_mb")}
    return JobOut(
        **_run_fields(job),
        **same,
        params=params_model(job.params),
        warnings=[JobWarning(**w) for w in job.warnings],
    )


# --- comparisons --------------------------------------------------------------------------
JobRef = Annotated[
    str,
    Field(
        pattern="^[0-9a-f]{32}$",
        description="a finished analysis job's id",
        examples=["6f0c2d9a4b1e4c7f8a3d5e6f7a8b9c0d"],
    ),
]
# the cloud-to-cloud truncation (spec 15): the default, and a range that keeps it a distance
# between surfaces of one tower (a metre is already a different wall)
THRESHOLD_MAX_M = 1.0
MIN_PATCH_MAX_M2 = 1000.0  # a whole wall of a large tower: beyond it no patch could be reported


class ComparisonIn(BaseModel):
    """Two finished analyses of the caller's to compare (spec 15): differences B - A."""

    model_config = ConfigDict(extra="forbid")
    a: JobRef
    b: JobRef
    threshold_m: float = Field(
        THRESHOLD_M, gt=0, le=THRESHOLD_MAX_M, description="cloud-to-cloud distances are truncated here (m)"
    )
    min_patch_m2: float = Field(
        MIN_PATCH_M2,
        gt=0,
        le=MIN_PATCH_MAX_M2,
        description="a significant M3C2 patch of at least this area (m^2) becomes a BCF topic in changes.bcfzip",
    )


class ComparisonOut(_RunOut):
    a: str = Field(description="the analysis A (the reference)")
    b: str = Field(description="the analysis B (B - A is reported)")
    threshold_m: float
    min_patch_m2: float
    error: JobError | None = None
    artifacts: list[str]


class ComparisonList(BaseModel):
    items: list[ComparisonOut]
    total: int
    limit: int
    offset: int


def comparison_out(job: Job) -> ComparisonOut:
    return ComparisonOut(
        **_run_fields(job),
        a=job.ref_a or "",
        b=job.ref_b or "",
        threshold_m=job.params.get("threshold_m", THRESHOLD_M),
        min_patch_m2=job.params.get("min_patch_m2", MIN_PATCH_M2),
    )


# --- a tower's history ----------------------------------------------------------------------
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
    flagged: list[str] = Field(
        description="'<job> <level> <segment> [<wall label>] <quantity>' of each change beyond 2 sigma"
    )


def _copied(obj, names: tuple[str, ...]) -> dict:
    """The attributes ``names`` of ``obj`` (a dataclass of analysis.compare.history)."""
    return {n: getattr(obj, n) for n in names}


_POINT_FIELDS = ("value", "sigma", "change", "change_sigma", "significant")
_SERIES_FIELDS = ("level", "unit", "segment", "wall", "label")


def history_out(tower_id: str, trend, jobs: dict[str, Job]) -> HistoryOut:
    """The typed :class:`analysis.compare.history.Trend` of the caller's jobs ``{id: Job}``."""
    from analysis.compare.history import SIGNIFICANCE

    epochs = [
        HistoryEpochOut(
            job=e.name, date=rfc3339(e.date_s), filename=jobs[e.name].filename, comparable=e.comparable, reason=e.reason
        )
        for e in trend.epochs
    ]
    series = []
    for s in trend.series:
        points = [HistoryPointOut(job=p.epoch, **_copied(p, _POINT_FIELDS)) for p in s.points]
        series.append(HistorySeriesOut(quantity=s.key, points=points, **_copied(s, _SERIES_FIELDS)))
    flagged = [
        " ".join(str(x) for x in (p.epoch, s.level, s.segment, s.label, s.key) if x is not None)
        for s, p in trend.flagged()
    ]
    return HistoryOut(
        tower_id=tower_id, significance_sigmas=SIGNIFICANCE, epochs=epochs, series=series, flagged=flagged
    )


# --- the front page's helpers -----------------------------------------------------------------
class ParameterOut(BaseModel):
    """One parameter of the table (service.params): what a form needs to ask for it."""

    name: str
    kind: str = Field(description="int, number, text, choice, heights, xy or object")
    default: Any = Field(description="the default's JSON form (null: none; 'auto' for heights)")
    unit: str
    help: str
    accepts: str = Field(description="what the parameter accepts, in words")
    choices: list[str] = []
    low: float | None = None
    high: float | None = None
    nullable: bool
    none_means: str = ""
    group: str = Field(description="analysis or export")
    members: list["ParameterOut"] = []

    @classmethod
    def of(cls, p) -> "ParameterOut":
        return cls(
            name=p.name,
            kind=p.kind,
            default=p.to_json(p.default) if p.default is not None else None,
            unit=p.unit,
            help=p.help,
            accepts=p.range_words(),
            choices=[str(c) for c in p.choices],
            low=p.low,
            high=p.high,
            nullable=p.nullable,
            none_means=p.none_means,
            group=p.group,
            members=[cls.of(m) for m in p.members],
        )


class AccessOut(BaseModel):
    token: str = Field(description="send as ?access=TOKEN on a GET where a header cannot go (a link)")
    expires_at: int = Field(description="epoch seconds")
    ttl_s: int
