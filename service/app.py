"""The HTTP API (FastAPI), versioned under /v1, errors as RFC 9457 problem+json.

Routes are thin: check the caller, stream the upload to disk, store the job, queue it,
answer. The analysis runs in worker processes (service.workers or Celery) that receive only
a job id.
"""

from __future__ import annotations

import asyncio
import json
import logging
import shutil
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException

from analysis import __version__
from service.jobs import artifacts_dir, upload_dir
from service.settings import Settings
from service.store import FINAL, Job, Store, new_id
from service.uploads import UploadError, receive
from service.viewer import viewer_router

logger = logging.getLogger("hbim.api")
PROBLEM = "application/problem+json"
MEDIA = {
    "report.json": "application/json",
    "model.ifc": "application/x-step",
    "scene.usda": "model/vnd.usda",
    "scene.usdz": "model/vnd.usdz+zip",
    "viewer.html": "text/html; charset=utf-8",
}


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

    model_config = ConfigDict(extra="forbid")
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
                  params=job.params, error=err, artifacts=job.artifacts)


ERRORS = {s: {"model": ProblemOut, "content": {PROBLEM: {}}} for s in (400, 401, 404, 413, 415, 422)}


def _validate_params(raw: str | None) -> dict:
    from analysis.errors import ParameterError
    from service.jobs import options_from

    try:
        data = json.loads(raw) if raw else {}
    except json.JSONDecodeError as exc:
        raise Problem(400, "bad_params", f"params is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise Problem(400, "bad_params", "params must be a JSON object")
    try:
        p = JobParams(**data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        raise Problem(422, "bad_params", f"params.{where}: {first['msg']}") from exc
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
    """The API key's name for the bearer secret; 401 when keys are configured and it is unknown."""
    who = request.app.state.settings.owner_of(cred.credentials if cred else None)
    if who is None:
        raise Problem(401, "unauthorized", "send an API key as 'Authorization: Bearer <secret>'",
                      headers={"WWW-Authenticate": "Bearer"})
    return who


Owner = Annotated[str, Depends(get_owner)]
St = Annotated[Store, Depends(get_store)]


# --- app -----------------------------------------------------------------------------------
def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    settings.DATA_DIR.mkdir(parents=True, exist_ok=True)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.store = Store(settings.database_url)
        app.state.pool = None
        app.state.reaper = None
        if settings.QUEUE == "local":
            from service.workers import LocalPool

            app.state.pool = LocalPool(settings)
            app.state.pool.start()
        else:
            app.state.reaper = asyncio.create_task(_celery_reaper(app))
        if not settings.api_keys:
            logger.warning("HBIM_API_KEYS is empty: the service is open, serving on loopback %s only", settings.HOST)
        yield
        if app.state.pool is not None:
            app.state.pool.shutdown()
        if app.state.reaper is not None:
            app.state.reaper.cancel()

    app = FastAPI(title="HBIM Symmetry", version=__version__, lifespan=lifespan,
                  description="Symmetry analysis of polygonal towers from point clouds: upload a cloud, follow the job, "
                              "download report.json, model.ifc, scene.usda and scene.usdz.")
    app.state.settings = settings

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
            from starlette.routing import Match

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
        job = st.get(job_id, who) if len(job_id) == 32 and job_id.isalnum() else None
        if job is None:
            raise Problem(404, "not_found", f"no job {job_id}")
        return job


    @app.post("/v1/jobs", status_code=202, response_model=JobOut, responses=ERRORS,
              openapi_extra={"requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
                  "type": "object", "required": ["file"],
                  "properties": {"file": {"type": "string", "format": "binary", "description": "the point cloud"},
                                 "params": {"type": "string", "description": "JSON object of JobParams"}}}}}}})
    async def submit(request: Request, who: Owner, st: St, response: Response) -> JobOut:
        """Upload a cloud and queue its analysis. The upload is streamed to disk, size-limited,
        hashed and its format sniffed; the job exists (durably) before this answers 202."""
        from analysis.errors import EmptyCloudError, UnsupportedFormatError
        from analysis.readers import sniff_format

        job_id = new_id()
        folder = upload_dir(settings, job_id)
        folder.mkdir(parents=True, exist_ok=True)
        dest = folder / "input"
        try:
            parts = await receive(request, dest, settings.MAX_UPLOAD_MB * 1024 * 1024)
            params = _validate_params(parts.fields.get("params"))
            try:
                fmt = sniff_format(dest)
            except EmptyCloudError as exc:
                raise Problem(422, exc.code, exc.message) from exc
            except UnsupportedFormatError as exc:
                raise Problem(415, exc.code, exc.message) from exc
        except UploadError as exc:
            shutil.rmtree(folder, ignore_errors=True)
            raise Problem(exc.status, exc.code, exc.message) from exc
        except BaseException:
            shutil.rmtree(folder, ignore_errors=True)
            raise
        name = Path(parts.filename).name[:200] or "upload"
        job = st.create(Job(id=job_id, owner=who, status="queued", params=params, filename=name,
                            input_path=str(dest.resolve()), input_size=parts.size,
                            input_sha256=parts.sha.hexdigest(), input_format=fmt))
        if settings.QUEUE == "celery":
            from service.celery_app import enqueue

            enqueue(job_id)
        response.headers["Location"] = f"/v1/jobs/{job_id}"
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
        """The job's status as server-sent events (event: status), until it ends."""
        the_job(job_id, who, st)

        async def stream():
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
                await asyncio.sleep(0.5)

        return StreamingResponse(stream(), media_type="text/event-stream", headers={"Cache-Control": "no-cache"})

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

    @app.get("/v1/jobs/{job_id}/artifacts", response_model=ArtifactList, responses=ERRORS)
    def artifacts(job_id: str, who: Owner, st: St) -> ArtifactList:
        job = the_job(job_id, who, st)
        folder = artifacts_dir(settings, job_id)
        items = []
        for name in job.artifacts:
            p = folder / name
            if p.is_file():
                items.append(ArtifactOut(name=name, size=p.stat().st_size, media_type=_media(name),
                                         url=f"/v1/jobs/{job_id}/artifacts/{name}"))
        return ArtifactList(items=items)

    @app.get("/v1/jobs/{job_id}/artifacts/{name}", responses={**ERRORS, 200: {"content": {"application/octet-stream": {}}},
                                                              206: {"description": "Partial Content"},
                                                              304: {"description": "Not Modified"},
                                                              416: {"description": "Range Not Satisfiable"}})
    def artifact(job_id: str, name: str, who: Owner, st: St, request: Request):
        """One artifact; ETag (If-None-Match gives 304) and Range requests supported."""
        job = the_job(job_id, who, st)
        if name not in job.artifacts:
            raise Problem(404, "not_found", f"job {job_id} has no artifact {name!r}" +
                          ("" if job.status == "succeeded" else f" (the job is {job.status})"))
        path = artifacts_dir(settings, job_id) / name
        if not path.is_file():
            raise Problem(404, "not_found", f"artifact {name!r} is gone")
        resp = FileResponse(path, media_type=_media(name), filename=name, stat_result=path.stat())
        etag = resp.headers.get("etag")
        inm = request.headers.get("if-none-match")
        if etag and inm and etag in [t.strip() for t in inm.split(",")]:
            return Response(status_code=304, headers={"etag": etag})
        return resp

    app.include_router(viewer_router())

    @app.get("/v1/health", responses={200: {"content": {"application/json": {}}}})
    def health() -> dict:
        return {"status": "ok", "version": __version__}

    @app.get("/v1/ready", responses={200: {"content": {"application/json": {}}}, 503: {"model": ProblemOut}})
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
                from service.celery_app import broker_ok

                checks["queue"] = broker_ok()
            except Exception:
                checks["queue"] = False
        else:
            pool = getattr(request.app.state, "pool", None)
            checks["queue"] = bool(pool and any(p.is_alive() for p in pool.procs.values()))
        if all(checks.values()):
            return {"status": "ready", **checks}
        return problem_response(503, "not_ready", f"not ready: {', '.join(k for k, v in checks.items() if not v)}")

    @app.get("/metrics", response_class=PlainTextResponse)
    def metrics(st: St) -> PlainTextResponse:
        """Prometheus text: jobs by status, queue depth, job durations."""
        from service.metrics import render

        return PlainTextResponse(render(st), media_type="text/plain; version=0.0.4")

    return app


def _media(name: str) -> str:
    if name.endswith(".ids"):
        return "application/xml"
    return MEDIA.get(name, "application/octet-stream")


async def _celery_reaper(app: FastAPI) -> None:
    """Celery mode: requeue (and re-send) jobs whose worker died; fail those out of attempts."""
    from service.celery_app import enqueue

    settings: Settings = app.state.settings
    st = Store(settings.database_url)
    while True:
        try:
            requeued, _ = await asyncio.to_thread(st.reap, settings.MAX_ATTEMPTS)
            for job_id in requeued:
                enqueue(job_id)
        except Exception:
            logger.exception("reaper failed")
        await asyncio.sleep(2.0)
