"""``/v1/jobs``: submit, list, get, follow (server-sent events) and delete jobs.

Routes are thin: check the caller, stream the upload to disk (service.api.uploads), store the
job, queue it, answer. The analysis runs in worker processes that receive only a job id.
"""

from __future__ import annotations

import asyncio
import shutil
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import StreamingResponse
from pydantic import ValidationError
from starlette.background import BackgroundTask

from analysis.errors import EmptyCloudError, UnsupportedFormatError
from analysis.io import sniff_head
from service.api.deps import Cfg, Owner, Q, St, TheJob
from service.api.edge import JSONLimitError, load_json
from service.api.params_model import JobParams
from service.api.problems import ERRORS, SUBMIT_ERRORS, Problem, errors
from service.api.schemas import JobList, JobOut, Status, job_out
from service.api.uploads import UploadError, receive
from service.runs.layout import artifacts_dir, mark_upload, upload_dir
from service.settings import Settings
from service.store import ACTIVE, FINAL, Job, JobId, Store

# Retry-After when a key is at its active-job cap: about one short analysis.
ACTIVE_RETRY_S = 30
# Retry-After when a key has its uploads (or event streams) in flight: about one upload.
UPLOAD_RETRY_S = 5
# An event stream looks at its job this often.
EVENTS_EVERY_S = 0.5
# A list page: this many jobs by default, at most MAX_PAGE.
PAGE, MAX_PAGE = 50, 200
Limit = Annotated[int, Query(ge=1, le=MAX_PAGE)]  # a list's page size
Offset = Annotated[int, Query(ge=0, le=10**9)]
# what an /events route answers: server-sent events, or the errors of every route
EVENT_RESPONSES = {**ERRORS, 200: {"content": {"text/event-stream": {}}}}
# The stored upload's name: the client's, without folders, cut to this length.
FILENAME_MAX = 200

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])

# The multipart form of a submission: the cloud, and its parameters as a JSON part whose
# schema is the parameter model (a generated client sends a typed object).
SUBMIT_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    "file": {
                        "type": "string",
                        "format": "binary",
                        "description": "the point cloud (LAS/LAZ, E57, PLY, PCD, XYZ/TXT/CSV/PTS)",
                    },
                    "params": {"$ref": "#/components/schemas/JobParams"},
                },
            },
            "encoding": {"params": {"contentType": "application/json"}},
        }
    },
}


def validate_params(raw: str | None) -> dict:
    """The job's parameters from the form's JSON text: parsed within limits, then the
    parameter table's one validation (service.params), in their JSON form; Problem 400/422
    naming the field otherwise."""
    try:
        data = load_json(raw) if raw else {}
    except JSONLimitError as exc:
        raise Problem(400, "bad_params", f"params: {exc}") from exc
    if not isinstance(data, dict):
        raise Problem(400, "bad_params", "params must be a JSON object")
    try:
        return JobParams.model_validate(data).model_dump()
    except ValidationError as exc:
        first = exc.errors()[0]
        ctx = first.get("ctx") or {}
        raise Problem(422, "bad_params", f"params.{ctx.get('message', first['msg'])}", field=ctx.get("field")) from exc


@router.post(
    "",
    status_code=202,
    response_model=JobOut,
    responses=SUBMIT_ERRORS,
    operation_id="submitJob",
    openapi_extra={"requestBody": SUBMIT_BODY},
)
async def submit(request: Request, who: Owner, st: St, queue: Q, settings: Cfg, response: Response) -> JobOut:
    """Upload a cloud and queue its analysis. The upload is streamed to disk, size-limited,
    hashed and its format sniffed; the job exists (durably) before this answers 202.
    429 when the key has its uploads in flight or its active jobs already; 507 when the
    server's disk is nearly full."""
    if await asyncio.to_thread(st.active, who) >= settings.MAX_ACTIVE_JOBS_PER_KEY:
        raise _too_many_jobs(settings)
    if not request.app.state.uploads.take(who):
        raise busy(
            "too_many_uploads",
            f"{settings.MAX_UPLOADS_PER_KEY} upload(s) in flight (HBIM_MAX_UPLOADS_PER_KEY); wait for one to end",
        )
    try:
        job = await _accept(request, settings, who, st)
    finally:
        request.app.state.uploads.give(who)
    queue.submit(job.id)
    response.headers["Location"] = f"/v1/jobs/{job.id}"
    return job_out(job)


@router.get("", response_model=JobList, responses=ERRORS, operation_id="listJobs")
def list_jobs(who: Owner, st: St, limit: Limit = PAGE, offset: Offset = 0, status: Status | None = None) -> JobList:
    """The caller's jobs, newest first."""
    return page_of(JobList, job_out, st, who, limit, offset, status, "analysis")


def page_of(model, out, st: Store, who: str, limit: int, offset: int, status, kind: str):
    """One page of the caller's runs of ``kind``, newest first, as ``model`` (items by ``out``)."""
    items, total = st.list(who, limit, offset, status, kind=kind)
    return model(items=[out(j) for j in items], total=total, limit=limit, offset=offset)


@router.get("/{job_id}", response_model=JobOut, responses=ERRORS, operation_id="getJob")
def get_job(job: TheJob) -> JobOut:
    """The job's status, progress, timestamps, error, warnings and artifacts."""
    return job_out(job)


@router.get("/{job_id}/events", responses=EVENT_RESPONSES, operation_id="getJobEvents")
async def events(job: TheJob, who: Owner, st: St, settings: Cfg, request: Request):
    """The job's status as server-sent events (event: status), until it ends. 429 when the
    key already holds its streams open."""
    return event_stream(job, who, st, settings, request, "analysis", job_out)


def event_stream(job: Job, who: str, st: Store, settings: Settings, request: Request, kind: str, out):
    """The run's status events as a response, holding one of the key's stream slots (429 when
    it holds them all); the slot goes back when the response ends, by completion or by the
    client leaving."""
    if not request.app.state.streams.take(who):
        raise busy(
            "too_many_streams",
            f"{settings.MAX_EVENT_STREAMS_PER_KEY} event streams open "
            "(HBIM_MAX_EVENT_STREAMS_PER_KEY); close one or poll",
        )
    return StreamingResponse(
        status_events(st, job.id, who, request, kind, out),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache"},
        background=BackgroundTask(request.app.state.streams.give, who),
    )


@router.delete("/{job_id}", status_code=204, responses={**ERRORS, **errors(409)}, operation_id="deleteJob")
def delete_job(job: TheJob, who: Owner, st: St, queue: Q, settings: Cfg) -> Response:
    """Cancel the job (stopping its worker) and delete it with its files. 409 while a
    comparison refers to it: delete the comparison first."""
    if st.users_of(job.id):
        raise _in_use(st, job.id)
    if job.status in ACTIVE:
        held = st.cancel_run(job.id, who)  # the worker holding it now, not when the request began
        if held is not None:
            queue.stop(held)
    if not st.delete(job.id, who) and st.users_of(job.id):  # a comparison of it came in meanwhile
        raise _in_use(st, job.id)
    shutil.rmtree(artifacts_dir(settings, job.id), ignore_errors=True)
    shutil.rmtree(upload_dir(settings, job.id), ignore_errors=True)
    return Response(status_code=204)


def busy(code: str, what: str) -> Problem:
    """429 when the key holds all its slots of something (uploads, event streams)."""
    return Problem(429, code, f"this key already has {what}", headers={"Retry-After": str(UPLOAD_RETRY_S)})


def _in_use(st: Store, job_id: str) -> Problem:
    users = st.users_of(job_id)
    first = users[0] if users else "?"
    return Problem(
        409,
        "in_use",
        f"job {job_id} is compared by comparison {first}"
        + (f" and {len(users) - 1} more" if len(users) > 1 else "")
        + f": delete the comparison first (DELETE /v1/comparisons/{first})",
    )


def _too_many_jobs(settings: Settings) -> Problem:
    return Problem(
        429,
        "too_many_jobs",
        f"this key has {settings.MAX_ACTIVE_JOBS_PER_KEY} jobs queued or running "
        "(HBIM_MAX_ACTIVE_JOBS_PER_KEY); wait for one to end or cancel one",
        headers={"Retry-After": str(ACTIVE_RETRY_S)},
    )


async def _accept(request: Request, settings: Settings, who: str, st: Store) -> Job:
    """Receive the upload into ``uploads/<id>/input``, validate, sniff (in a thread) and store
    the job; on any failure nothing is left on disk."""
    job_id = JobId.new()
    folder = upload_dir(settings, job_id)
    folder.mkdir(parents=True, exist_ok=True)
    mark_upload(folder)
    dest = folder / "input"
    try:
        parts = await receive(
            request,
            dest,
            settings.MAX_UPLOAD_MB * 1024 * 1024,
            settings.MIN_FREE_DISK_MB * 1024 * 1024,
            settings.UPLOAD_IDLE_S,
            check_params=validate_params,
            check_head=_sniff,
        )
        params = parts.params if parts.params is not None else validate_params(None)
        job = Job(
            id=job_id,
            owner=who,
            status="queued",
            params=params,
            filename=_name(parts.filename),
            input_path=str(dest.resolve()),
            input_size=parts.size,
            input_sha256=parts.sha.hexdigest(),
            input_format=parts.format,
        )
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


def _name(filename: str) -> str:
    return Path(filename).name[:FILENAME_MAX] or "upload"


def _sniff(head: bytes, filename: str, whole: bool) -> str:
    """The upload's format from its first bytes; 415 or 422 (empty) as a Problem."""
    try:
        return sniff_head(head, _name(filename), whole=whole)
    except EmptyCloudError as exc:
        raise Problem(422, exc.code, exc.message) from exc
    except UnsupportedFormatError as exc:
        raise Problem(415, exc.code, exc.message) from exc


async def status_events(st: Store, job_id: JobId, who: str, request: Request, kind: str, out):
    """Server-sent events of a job's (or a comparison's) status, ``out(job)`` each, until it ends."""
    last = None
    while True:
        job = await asyncio.to_thread(st.get, job_id, who, kind)
        if job is None:
            yield "event: deleted\ndata: {}\n\n"
            return
        body = out(job).model_dump_json()
        if body != last:
            yield f"event: status\ndata: {body}\n\n"
            last = body
        if job.status in FINAL or await request.is_disconnected():
            return
        await asyncio.sleep(EVENTS_EVERY_S)
