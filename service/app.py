"""The HTTP API (FastAPI), versioned under /v1, errors as RFC 9457 problem+json.

Routes are thin: check the caller, stream the upload to disk, store the job, queue it,
answer. The analysis runs in worker processes (service.workers or Celery) that receive only
a job id. Every input has a bound before any work: the JSON parser (service.edge), the
multipart parser (service.uploads), the readers (analysis.readers, run by the workers; the
upload route only sniffs a 4 KiB prefix, in a thread), and each key's rate, uploads in
flight and active jobs.
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import logging
import re
import shutil
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from starlette.background import BackgroundTask
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.routing import Match

from analysis import __version__
from analysis.errors import EmptyCloudError, ParameterError, UnsupportedFormatError
from analysis.readers import sniff_head
from service.edge import EdgeMiddleware, JSONLimitError, RateLimiter, Slots, etag_matches, load_json, parse_range
from service.jobs import artifacts_dir, options_from, run_dir, upload_dir
from service.metrics import render
from service.settings import Settings
from service.store import FINAL, Job, Store, new_id
from service.sweep import sweep
from service.uploads import UploadError, receive
from service.viewer import viewer_router
from service.workers import LocalPool

logger = logging.getLogger("hbim.api")
PROBLEM = "application/problem+json"
MEDIA = {
    "report.json": "application/json",
    "model.ifc": "application/x-step",
    "scene.usda": "model/vnd.usda",
    "scene.usdz": "model/vnd.usdz+zip",
    "viewer.html": "text/html; charset=utf-8",
}
# A finished run's artifacts never change (a new run is a new job): caches may keep them.
ARTIFACT_CACHE = "private, max-age=86400, immutable"
# Retry-After when a key is at its active-job cap: about one short analysis.
ACTIVE_RETRY_S = 30
# Retry-After when a key has its uploads in flight: about one upload.
UPLOAD_RETRY_S = 5
# An event stream looks at its job this often.
EVENTS_EVERY_S = 0.5
# The celery reaper's period.
REAPER_S = 2.0
# The sweep runs at start-up and then at this period.
SWEEP_EVERY_S = 3600.0


class Problem(Exception):
    def __init__(self, status: int, code: str, detail: str, headers: dict | None = None):
        super().__init__(detail)
        self.status, self.code, self.detail, self.headers = status, code, detail, headers or {}


def problem_response(status: int, code: str, detail: str, instance: str | None = None, headers=None, **extra) -> JSONResponse:
    body = {"type": f"https://hbim-symmetry.example/problems/{code}", "title": code.replace("_", " "),
            "status": status, "detail": detail, "code": code, **extra}
    if instance:
        body["instance"] = instance
    return JSONResponse(body, status_code=status, media_type=PROBLEM, headers=headers)


# --- schemas -------------------------------------------------------------------------------
class JobParams(BaseModel):
    """Analysis and export parameters of a job (spec section 1, issue 3)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    n_sides: int = Field(8, ge=3, le=64)
    segment_bounds: Literal["auto"] | list[float] = "auto"
    cardinal_shift: int = Field(0, ge=0, le=63)
    reference_radius: float | None = Field(None, gt=0, le=1000)
    voxel_size: float = Field(0.01, ge=0, le=1)
    ransac_threshold: float | None = Field(None, ge=0.001, le=0.5)
    seed: int = Field(0, ge=0, le=2**31 - 1)
    crs: str | None = Field(None, pattern=r"^(EPSG:)?\d{1,6}$")
    pset_name: str = Field("Pset_HBIMSymmetry", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    wall_thickness: float = Field(0.5, ge=0.01, le=10)
    sensor: str | None = Field(None, max_length=64)
    tower_id: str | None = Field(None, min_length=1, max_length=64, description="identity of the tower across analyses "
                                 "(IFC GlobalIds, spec 16); default '<N>-gon-E<x>-N<y>' from the base point")

    @field_validator("segment_bounds")
    @classmethod
    def _bounds(cls, v):
        if isinstance(v, list) and (len(v) < 2 or any(b <= a for a, b in zip(v, v[1:]))):
            raise ValueError("segment_bounds must be 'auto' or at least two strictly increasing heights")
        return v


class JobError(BaseModel):
    code: str
    message: str


class JobOut(BaseModel):
    id: str
    status: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    progress: float
    stage: str | None = None
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    attempts: int
    filename: str
    input_size: int
    input_sha256: str
    input_format: str
    params: dict[str, Any]
    error: JobError | None = None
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


class ProblemOut(BaseModel):
    type: str
    title: str
    status: int
    detail: str
    code: str
    instance: str | None = None


def job_out(job: Job) -> JobOut:
    err = JobError(code=job.error_code, message=job.error_message or "") if job.error_code else None
    return JobOut(id=job.id, status=job.status, progress=job.progress, stage=job.stage, created_at=job.created_at,
                  started_at=job.started_at, finished_at=job.finished_at, attempts=job.attempts, filename=job.filename,
                  input_size=job.input_size, input_sha256=job.input_sha256, input_format=job.input_format,
                  params=job.params, error=err, artifacts=job.artifacts, peak_rss_mb=job.peak_rss_mb)


def _errors(*statuses: int) -> dict:
    ref = {"$ref": "#/components/schemas/ProblemOut"}
    return {s: {"model": ProblemOut, "content": {PROBLEM: {"schema": ref}}} for s in statuses}


RETRY = {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}
ERRORS = _errors(400, 401, 404, 422, 429)
ERRORS[429]["headers"] = RETRY
SUBMIT_ERRORS = {**ERRORS, **_errors(408, 413, 415, 507)}


def validate_params(raw: str | None) -> dict:
    """The job's parameters from the form's JSON text: parsed within limits, validated,
    cross-checked; Problem 400/422 naming the field otherwise."""
    try:
        data = load_json(raw) if raw else {}
    except JSONLimitError as exc:
        raise Problem(400, "bad_params", f"params: {exc}") from exc
    if not isinstance(data, dict):
        raise Problem(400, "bad_params", "params must be a JSON object")
    try:
        p = JobParams(**data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        raise Problem(422, "bad_params", f"params.{where}: {first['msg']}") from exc
    except TypeError as exc:  # keys that are not identifiers cannot be keyword arguments
        raise Problem(422, "bad_params", f"params: {exc}") from exc
    out = p.model_dump()
    try:
        options_from(out)
    except ParameterError as exc:
        raise Problem(422, "bad_params", exc.message) from exc
    return out


# --- dependencies (module level: annotations are resolved in this module's globals) ----------
def get_store(request: Request) -> Store:
    st = getattr(request.app.state, "store", None)
    if st is None:  # an app used without its lifespan (in-process tests): no workers, same store
        st = request.app.state.store = Store(request.app.state.settings.database_url)
        request.app.state.pool = None
    return st


_bearer = HTTPBearer(auto_error=False, description="API key from HBIM_API_KEYS (none when the server runs open)")


def get_owner(request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None) -> str:
    """The API key's name for the bearer secret; 401 when keys are configured and it is
    unknown; 429 when the key is over its request rate."""
    who = request.app.state.settings.owner_of(cred.credentials if cred else None)
    if who is None:
        raise Problem(401, "unauthorized", "send an API key as 'Authorization: Bearer <secret>'",
                      headers={"WWW-Authenticate": "Bearer"})
    wait = request.app.state.rate.retry_after(who)
    if wait is not None:
        raise Problem(429, "rate_limited", f"too many requests for this key; retry in {wait} s "
                                           "(HBIM_REQUESTS_PER_MINUTE_PER_KEY)", headers={"Retry-After": str(wait)})
    return who


Owner = Annotated[str, Depends(get_owner)]
St = Annotated[Store, Depends(get_store)]


def guard_docs(request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None) -> None:
    if not request.app.state.settings.PUBLIC_DOCS:
        get_owner(request, cred)


Docs = Annotated[None, Depends(guard_docs)]


def guard_metrics(request: Request, cred: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None) -> None:
    if not request.app.state.settings.PUBLIC_METRICS:
        get_owner(request, cred)


def known_query_only(request: Request) -> None:
    """400 for a query parameter the route does not declare (a typo should not be ignored)."""
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None or not request.query_params:
        return
    known, todo = set(), [dependant]
    while todo:  # the route's own query parameters and its dependencies'
        d = todo.pop()
        known |= {q.alias for q in d.query_params}
        todo += d.dependencies
    unknown = [k for k in request.query_params if k not in known]
    if unknown:
        raise Problem(400, "bad_request", f"unknown query parameter {unknown[0][:40]!r}"
                      + (f"; this route takes {', '.join(sorted(known))}" if known else "; this route takes none"))


# --- app -----------------------------------------------------------------------------------
def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    settings.check()  # SettingsError (a SystemExit with the reason) before anything starts
    settings.DATA_DIR.mkdir(parents=True, exist_ok=True)
    app = FastAPI(title="HBIM Symmetry", version=__version__, lifespan=_lifespan, redirect_slashes=False,
                  docs_url=None, redoc_url=None, openapi_url=None, dependencies=[Depends(known_query_only)],
                  description="Symmetry analysis of polygonal towers from point clouds: upload a cloud, follow the job, "
                              "download report.json, model.ifc, scene.usda and scene.usdz.")
    app.state.settings = settings
    app.state.rate = RateLimiter(settings.REQUESTS_PER_MINUTE_PER_KEY)
    app.state.uploads = Slots(settings.MAX_UPLOADS_PER_KEY)
    app.state.streams = Slots(settings.MAX_EVENT_STREAMS_PER_KEY)
    _handlers(app)
    _job_routes(app, settings)
    _artifact_routes(app, settings)
    app.include_router(viewer_router())
    _service_routes(app, settings)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST", "DELETE"],
                           allow_headers=["Authorization", "Content-Type", "Range", "If-None-Match", "If-Range"],
                           expose_headers=["Location", "ETag", "Content-Range", "Content-Disposition", "Retry-After"],
                           max_age=600)
    app.add_middleware(EdgeMiddleware, settings=settings,
                       refuse=lambda why: problem_response(403, "forbidden_host", why))
    return app


@asynccontextmanager
async def _lifespan(app: FastAPI):
    settings: Settings = app.state.settings
    app.state.store = Store(settings.database_url)
    app.state.pool = None
    tasks = []
    if settings.QUEUE == "local":
        app.state.pool = LocalPool(settings)
        await asyncio.to_thread(app.state.pool.start)  # kills orphan workers, retries their jobs
    else:
        tasks.append(asyncio.create_task(_celery_reaper(app)))
    tasks.append(asyncio.create_task(_sweeper(settings)))
    if settings.open_mode:
        logger.warning("HBIM_API_KEYS is empty: the service is open, serving on loopback %s only", settings.HOST)
    yield
    if app.state.pool is not None:
        app.state.pool.shutdown()
    for t in tasks:
        t.cancel()


def _handlers(app: FastAPI) -> None:
    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem):
        return problem_response(exc.status, exc.code, exc.detail, str(request.url.path), headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        first = exc.errors()[0] if exc.errors() else {"loc": [], "msg": "invalid request"}
        where = ".".join(str(x) for x in first["loc"])
        return problem_response(422, "bad_request", f"{where}: {first['msg']}", str(request.url.path))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        if exc.status_code == 405:
            # Allow must list every method of the path, across the routes that share it
            allowed = set()
            for route in request.app.routes:
                for m in getattr(route, "methods", None) or ():
                    if route.matches({**request.scope, "method": m})[0] == Match.FULL:
                        allowed.add(m)
            return problem_response(405, "method_not_allowed", f"{request.method} is not allowed here",
                                    str(request.url.path), headers={"Allow": ", ".join(sorted(allowed))})
        return problem_response(exc.status_code, {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error"),
                                str(exc.detail), str(request.url.path), headers=getattr(exc, "headers", None))

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception):
        logger.exception("unhandled error on %s", request.url.path)
        return problem_response(500, "internal_error", "internal error; the server log has the details", str(request.url.path))


def the_job(job_id: str, who: str, st: Store) -> Job:
    job = st.get(job_id, who) if len(job_id) == 32 and job_id.isascii() and job_id.isalnum() else None
    if job is None:
        raise Problem(404, "not_found", f"no job {job_id[:40]}")
    return job


def _job_routes(app: FastAPI, settings: Settings) -> None:
    @app.post("/v1/jobs", status_code=202, response_model=JobOut, responses=SUBMIT_ERRORS,
              openapi_extra={"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
                  "type": "object", "required": ["file"],
                  "properties": {"file": {"type": "string", "format": "binary", "description": "the point cloud"},
                                 "params": {"type": "string", "description": "JSON object of JobParams"}}}}}}})
    async def submit(request: Request, who: Owner, st: St, response: Response) -> JobOut:
        """Upload a cloud and queue its analysis. The upload is streamed to disk, size-limited,
        hashed and its format sniffed; the job exists (durably) before this answers 202.
        429 when the key has its uploads in flight or its active jobs already; 507 when the
        server's disk is nearly full."""
        if await asyncio.to_thread(st.active, who) >= settings.MAX_ACTIVE_JOBS_PER_KEY:
            raise _too_many_jobs(settings)
        if not request.app.state.uploads.take(who):
            raise Problem(429, "too_many_uploads", f"this key already has {settings.MAX_UPLOADS_PER_KEY} upload(s) in "
                          "flight (HBIM_MAX_UPLOADS_PER_KEY); wait for one to end",
                          headers={"Retry-After": str(UPLOAD_RETRY_S)})
        try:
            job = await _accept(request, settings, who, st)
        finally:
            request.app.state.uploads.give(who)
        if settings.QUEUE == "celery":
            from service.celery_app import enqueue  # Celery mode only: configures the broker client

            enqueue(job.id)
        response.headers["Location"] = f"/v1/jobs/{job.id}"
        return job_out(job)

    @app.get("/v1/jobs", response_model=JobList, responses=ERRORS)
    def list_jobs(who: Owner, st: St, limit: Annotated[int, Query(ge=1, le=200)] = 50,
                  offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
                  status: Literal["queued", "running", "succeeded", "failed", "cancelled"] | None = None) -> JobList:
        """The caller's jobs, newest first."""
        items, total = st.list(who, limit, offset, status)
        return JobList(items=[job_out(j) for j in items], total=total, limit=limit, offset=offset)

    @app.get("/v1/jobs/{job_id}", response_model=JobOut, responses=ERRORS)
    def get_job(job_id: str, who: Owner, st: St) -> JobOut:
        return job_out(the_job(job_id, who, st))

    @app.get("/v1/jobs/{job_id}/events", responses={**ERRORS, 200: {"content": {"text/event-stream": {}}}})
    async def events(job_id: str, who: Owner, st: St, request: Request):
        """The job's status as server-sent events (event: status), until it ends. 429 when the
        key already holds its streams open."""
        await asyncio.to_thread(the_job, job_id, who, st)
        if not request.app.state.streams.take(who):
            raise Problem(429, "too_many_streams", f"this key already has {settings.MAX_EVENT_STREAMS_PER_KEY} event "
                          "streams open (HBIM_MAX_EVENT_STREAMS_PER_KEY); close one or poll the job",
                          headers={"Retry-After": str(UPLOAD_RETRY_S)})
        # the slot goes back when the response ends, by completion or by the client leaving
        return StreamingResponse(_events(st, job_id, who, request), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-cache"},
                                 background=BackgroundTask(request.app.state.streams.give, who))

    @app.delete("/v1/jobs/{job_id}", status_code=204, responses=ERRORS)
    def delete_job(job_id: str, who: Owner, st: St, request: Request) -> Response:
        """Cancel the job (stopping its worker) and delete it with its files."""
        job = the_job(job_id, who, st)
        if job.status in ("queued", "running"):
            st.cancel(job_id, who)
            pool = getattr(request.app.state, "pool", None)
            if pool is not None and job.status == "running":
                pool.kill_worker_of(job.worker)
        shutil.rmtree(artifacts_dir(settings, job_id), ignore_errors=True)
        shutil.rmtree(upload_dir(settings, job_id), ignore_errors=True)
        st.delete(job_id, who)
        return Response(status_code=204)


def _too_many_jobs(settings: Settings) -> Problem:
    return Problem(429, "too_many_jobs", f"this key has {settings.MAX_ACTIVE_JOBS_PER_KEY} jobs queued or running "
                   "(HBIM_MAX_ACTIVE_JOBS_PER_KEY); wait for one to end or cancel one",
                   headers={"Retry-After": str(ACTIVE_RETRY_S)})


async def _accept(request: Request, settings: Settings, who: str, st: Store) -> Job:
    """Receive the upload into ``uploads/<id>/input``, validate, sniff (in a thread) and store
    the job; on any failure nothing is left on disk."""
    job_id = new_id()
    folder = upload_dir(settings, job_id)
    folder.mkdir(parents=True, exist_ok=True)
    dest = folder / "input"
    try:
        parts = await receive(request, dest, settings.MAX_UPLOAD_MB * 1024 * 1024, settings.MIN_FREE_DISK_MB * 1024 * 1024,
                              settings.UPLOAD_IDLE_S, check_params=validate_params, check_head=_sniff)
        params = parts.params if parts.params is not None else validate_params(None)
        fmt = parts.format
        name = Path(parts.filename).name[:200] or "upload"
        job = Job(id=job_id, owner=who, status="queued", params=params, filename=name, input_path=str(dest.resolve()),
                  input_size=parts.size, input_sha256=parts.sha.hexdigest(), input_format=fmt)
        created = await asyncio.to_thread(st.create, job, settings.MAX_ACTIVE_JOBS_PER_KEY)
        if created is None:
            raise _too_many_jobs(settings)
        return created
    except UploadError as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise Problem(exc.status, exc.code, exc.message) from exc
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise


def _sniff(head: bytes, filename: str, whole: bool) -> str:
    """The upload's format from its first bytes; 415 or 422 (empty) as a Problem."""
    try:
        return sniff_head(head, Path(filename).name[:200] or "upload", whole=whole)
    except EmptyCloudError as exc:
        raise Problem(422, exc.code, exc.message) from exc
    except UnsupportedFormatError as exc:
        raise Problem(415, exc.code, exc.message) from exc


async def _events(st: Store, job_id: str, who: str, request: Request):
    last = None
    while True:
        job = await asyncio.to_thread(st.get, job_id, who)
        if job is None:
            yield "event: deleted\ndata: {}\n\n"
            return
        body = job_out(job).model_dump_json()
        if body != last:
            yield f"event: status\ndata: {body}\n\n"
            last = body
        if job.status in FINAL or await request.is_disconnected():
            return
        await asyncio.sleep(EVENTS_EVERY_S)


class _RangedFile(FileResponse):
    """A FileResponse that serves exactly the ranges ``parse_range`` accepted (None: the
    whole file), whatever Range header the client sent."""

    ranges: list[tuple[int, int]] | None = None

    async def __call__(self, scope, receive, send):
        headers = [(k, v) for k, v in scope["headers"] if k != b"range"]
        if self.ranges:
            headers.append((b"range", ("bytes=" + ",".join(f"{a}-{b}" for a, b in self.ranges)).encode()))
        await super().__call__({**scope, "headers": headers}, receive, send)


def _artifact_routes(app: FastAPI, settings: Settings) -> None:
    @app.get("/v1/jobs/{job_id}/artifacts", response_model=ArtifactList, responses=ERRORS)
    def artifacts(job_id: str, who: Owner, st: St) -> ArtifactList:
        job = the_job(job_id, who, st)
        folder = run_dir(settings, job_id, job.lease_gen)
        items = []
        for name in job.artifacts if job.status == "succeeded" else ():
            p = folder / name
            if p.is_file():
                items.append(ArtifactOut(name=name, size=p.stat().st_size, media_type=_media(name),
                                         url=f"/v1/jobs/{job_id}/artifacts/{name}"))
        return ArtifactList(items=items)

    @app.get("/v1/jobs/{job_id}/artifacts/{name}",
             responses={**ERRORS, **_errors(416), 200: {"content": {"application/octet-stream": {}}},
                        206: {"description": "Partial Content"}, 304: {"description": "Not Modified"}})
    def artifact(job_id: str, name: str, who: Owner, st: St, request: Request):
        """One artifact: ETag and If-None-Match (weak comparison, ``*``: 304), Range (206; an
        invalid range is ignored, an unsatisfiable one is 416), cacheable (immutable)."""
        job = the_job(job_id, who, st)
        if job.status != "succeeded" or name not in job.artifacts:
            raise Problem(404, "not_found", f"job {job_id} has no artifact {name[:80]!r}" +
                          ("" if job.status == "succeeded" else f" (the job is {job.status})"))
        path = run_dir(settings, job_id, job.lease_gen) / name
        if not path.is_file():
            raise Problem(404, "not_found", f"artifact {name!r} is gone")
        stat = path.stat()
        resp = _RangedFile(path, media_type=_media(name), filename=name, stat_result=stat,
                           headers={"Cache-Control": ARTIFACT_CACHE})
        etag = resp.headers["etag"]
        inm = request.headers.get("if-none-match")
        if inm is not None and etag_matches(inm, etag):
            return Response(status_code=304, headers={"ETag": etag, "Cache-Control": ARTIFACT_CACHE})
        rng, if_range = request.headers.get("range"), request.headers.get("if-range")
        if rng is not None and (if_range is None or if_range in (etag, resp.headers["last-modified"])):
            resp.ranges = parse_range(rng, stat.st_size)
            if resp.ranges == "unsatisfiable":
                raise Problem(416, "range_not_satisfiable", f"{rng[:80]!r} asks for bytes beyond the artifact's "
                              f"{stat.st_size}", headers={"Content-Range": f"bytes */{stat.st_size}"})
        return resp


def _csp_for(html: str) -> str:
    """A CSP for one of our own HTML pages: its CDN, and its inline blocks by hash."""
    hashes = {kind: [f"'sha256-{base64.b64encode(hashlib.sha256(body.encode()).digest()).decode()}'"
                     for body in re.findall(rf"<{kind}>(.*?)</{kind}>", html, re.S)] for kind in ("script", "style")}
    return ("default-src 'none'; " f"script-src https://cdn.jsdelivr.net {' '.join(hashes['script'])}; "
            f"style-src https://cdn.jsdelivr.net https://fonts.googleapis.com {' '.join(hashes['style'])}; "
            "font-src https://fonts.gstatic.com; img-src https://fastapi.tiangolo.com https://cdn.redoc.ly data:; "
            "connect-src 'self'; worker-src blob:; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")


def _service_routes(app: FastAPI, settings: Settings) -> None:
    pages = {"/docs": get_swagger_ui_html(openapi_url="/openapi.json", title="HBIM Symmetry").body.decode(),
             "/redoc": get_redoc_html(openapi_url="/openapi.json", title="HBIM Symmetry").body.decode()}

    @app.get("/openapi.json", include_in_schema=False)
    def openapi_json(_: Docs) -> JSONResponse:
        return JSONResponse(app.openapi())

    for path, html in pages.items():
        app.add_api_route(path, _page(html), methods=["GET"], include_in_schema=False, response_class=HTMLResponse)

    @app.get("/v1/health", responses={200: {"content": {"application/json": {}}}})
    def health() -> dict:
        return {"status": "ok", "version": __version__}

    @app.get("/v1/ready", responses={200: {"content": {"application/json": {}}}, **_errors(503)})
    def ready(st: St, request: Request):
        """Ready when the job store and the queue answer."""
        checks = {}
        try:
            checks["store"] = st.ping()
        except Exception as exc:
            checks["store"] = False
            logger.warning("store not ready: %s", exc)
        if settings.QUEUE == "celery":
            try:
                from service.celery_app import broker_ok  # Celery mode only: configures the broker client

                checks["queue"] = broker_ok()
            except Exception:
                checks["queue"] = False
        else:
            pool = getattr(request.app.state, "pool", None)
            checks["queue"] = bool(pool and any(p.is_alive() for p in pool.procs.values()))
        if all(checks.values()):
            return {"status": "ready", **checks}
        return problem_response(503, "not_ready", f"not ready: {', '.join(k for k, v in checks.items() if not v)}")

    @app.get("/metrics", response_class=PlainTextResponse, responses=_errors(401, 429),
             dependencies=[Depends(guard_metrics)])
    def metrics(st: St) -> PlainTextResponse:
        """Prometheus text: jobs by status, queue depth, job durations (a key is needed unless
        HBIM_PUBLIC_METRICS is set)."""
        return PlainTextResponse(render(st), media_type="text/plain; version=0.0.4")


def _page(html: str):
    """The route of one documentation page, with its own CSP."""
    csp = _csp_for(html)

    def page(_: Docs) -> HTMLResponse:
        return HTMLResponse(html, headers={"Content-Security-Policy": csp, "Cache-Control": "no-cache"})

    return page


def _media(name: str) -> str:
    if name.endswith(".ids"):
        return "application/xml"
    return MEDIA.get(name, "application/octet-stream")


async def _celery_reaper(app: FastAPI) -> None:
    """Celery mode: requeue (and re-send) jobs whose worker died; fail those out of attempts."""
    from service.celery_app import enqueue  # Celery mode only: configures the broker client

    settings: Settings = app.state.settings
    st = Store(settings.database_url)
    while True:
        try:
            requeued, _ = await asyncio.to_thread(st.reap, settings.MAX_ATTEMPTS)
            for job_id in requeued:
                enqueue(job_id)
        except Exception:
            logger.exception("reaper failed")
        await asyncio.sleep(REAPER_S)


async def _sweeper(settings: Settings) -> None:
    """The start-up sweep (orphan uploads, dead runs' folders), then once an hour."""
    st = Store(settings.database_url)
    while True:
        try:
            await asyncio.to_thread(sweep, settings, st)
        except Exception:
            logger.exception("sweep failed")
        await asyncio.sleep(SWEEP_EVERY_S)
