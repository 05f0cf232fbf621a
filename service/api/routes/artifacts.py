"""``/v1/jobs/{id}/artifacts``: a finished job's files, with ETag, If-None-Match and Range."""

from __future__ import annotations

from pathlib import PurePath
from typing import Annotated

from fastapi import APIRouter, Path, Request, Response
from fastapi.responses import FileResponse

from service.api.deps import Cfg, TheJob
from service.api.edge import etag_matches, parse_range
from service.api.problems import ERRORS, Problem, errors
from service.api.schemas import ArtifactList, ArtifactOut
from service.export.pages import page
from service.runs.layout import run_dir
from service.settings import Settings
from service.store import Job

MEDIA = {
    "report.json": "application/json",
    "model.ifc": "application/x-step",
    "scene.usda": "model/vnd.usda",
    "scene.usdz": "model/vnd.usdz+zip",
    "viewer.html": "text/html; charset=utf-8",
    "datasheet.html": "text/html; charset=utf-8",
    "datasheet.pdf": "application/pdf",
}
# by suffix: the datasheet's figures (datasheet-<figure>.svg), the comparison's files
SUFFIX_MEDIA = {
    ".svg": "image/svg+xml",
    ".html": "text/html; charset=utf-8",
    ".csv": "text/csv; charset=utf-8",
    ".json": "application/json",
    ".pdf": "application/pdf",
    ".bcfzip": "application/zip",  # BCF 2.1 has no registered type; it is a zip of markup and viewpoints
}
IDS_MEDIA = "application/xml"  # NAME.ids, whatever the set's name
# pages and figures a browser shows where they are linked, with the CSP they were written for
# (styles and data: images, no script): the edge's deny-all CSP would block their inline
# styles and draw every figure black (found by opening comparison.html from the server in
# Chromium). Every other file is offered for saving: the PDF, and viewer.html, whose script
# runs only from a file (GET /v1/jobs/{id}/viewer shows it from the server)
FRAMING = "; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
SHOWN_CSP = {".html": page.CSP + FRAMING, ".svg": page.CSP + FRAMING}
SAVED = frozenset({"viewer.html"})
# A finished run's artifacts never change (a new run is a new job): caches may keep them.
ARTIFACT_CACHE = "private, max-age=86400, immutable"

ArtifactName = Annotated[
    str, Path(description="an artifact's name, as listArtifacts gives it (report.json, model.ifc, ...)")
]

router = APIRouter(prefix="/v1/jobs/{job_id}/artifacts", tags=["artifacts"])


def media_type(name: str) -> str:
    if name.endswith(".ids"):
        return IDS_MEDIA
    return MEDIA.get(name) or SUFFIX_MEDIA.get(PurePath(name).suffix, "application/octet-stream")


@router.get("", response_model=ArtifactList, responses=ERRORS, operation_id="listArtifacts")
def artifacts(job: TheJob, settings: Cfg) -> ArtifactList:
    """The job's files (none until it succeeded): name, size, media type, URL."""
    return artifact_list(job, settings, f"/v1/jobs/{job.id}/artifacts")


def artifact_list(job: Job, settings: Settings, base: str) -> ArtifactList:
    """A job's or a comparison's files, their URLs under ``base``."""
    folder = run_dir(settings, job.id, job.lease_gen)
    items = []
    for name in job.artifacts if job.status == "succeeded" else ():
        p = folder / name
        if p.is_file():
            items.append(
                ArtifactOut(name=name, size=p.stat().st_size, media_type=media_type(name), url=f"{base}/{name}")
            )
    return ArtifactList(items=items)


class _RangedFile(FileResponse):
    """A FileResponse that serves exactly the ranges ``parse_range`` accepted (None: the
    whole file), whatever Range header the client sent."""

    ranges: list[tuple[int, int]] | None = None

    async def __call__(self, scope, receive, send):
        headers = [(k, v) for k, v in scope["headers"] if k != b"range"]
        if self.ranges:
            headers.append((b"range", ("bytes=" + ",".join(f"{a}-{b}" for a, b in self.ranges)).encode()))
        await super().__call__({**scope, "headers": headers}, receive, send)


@router.get(
    "/{name}",
    operation_id="getArtifact",
    responses={
        **ERRORS,
        **errors(416),
        200: {"content": {"application/octet-stream": {}}},
        206: {"description": "Partial Content"},
        304: {"description": "Not Modified"},
    },
)
def artifact(job: TheJob, name: ArtifactName, settings: Cfg, request: Request):
    """One artifact: ETag and If-None-Match (weak comparison, ``*``: 304), Range (206; an
    invalid range is ignored, an unsatisfiable one is 416), cacheable (immutable). HTML and SVG
    (but viewer.html) are shown inline with a CSP of styles and data: images only; every other
    file is an attachment."""
    return artifact_response(job, name, settings, request)


def artifact_response(job: Job, name: str, settings: Settings, request: Request):
    """One file of a job or a comparison, as :func:`artifact` answers."""
    if job.status != "succeeded" or name not in job.artifacts:
        raise Problem(
            404,
            "not_found",
            f"job {job.id} has no artifact {name[:80]!r}"
            + ("" if job.status == "succeeded" else f" (the job is {job.status})"),
        )
    path = run_dir(settings, job.id, job.lease_gen) / name
    if not path.is_file():
        raise Problem(404, "not_found", f"artifact {name!r} is gone")
    stat = path.stat()
    csp = None if name in SAVED else SHOWN_CSP.get(PurePath(name).suffix)
    headers = {"Cache-Control": ARTIFACT_CACHE} | ({"Content-Security-Policy": csp} if csp else {})
    resp = _RangedFile(
        path,
        media_type=media_type(name),
        filename=name,
        stat_result=stat,
        headers=headers,
        content_disposition_type="inline" if csp else "attachment",
    )
    etag = resp.headers["etag"]
    inm = request.headers.get("if-none-match")
    if inm is not None and etag_matches(inm, etag):
        return Response(status_code=304, headers={"ETag": etag, "Cache-Control": ARTIFACT_CACHE})
    rng, if_range = request.headers.get("range"), request.headers.get("if-range")
    if rng is not None and (if_range is None or if_range in (etag, resp.headers["last-modified"])):
        resp.ranges = parse_range(rng, stat.st_size)
        if resp.ranges == "unsatisfiable":
            raise Problem(
                416,
                "range_not_satisfiable",
                f"{rng[:80]!r} asks for bytes beyond the artifact's {stat.st_size}",
                headers={"Content-Range": f"bytes */{stat.st_size}"},
            )
    return resp
