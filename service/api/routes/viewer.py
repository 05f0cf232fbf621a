"""``GET /v1/jobs/{id}/viewer``: a job's model.ifc in the offline viewer page, the
``viewer.html`` its worker wrote (:mod:`service.export.viewer`), served from the file (streamed,
no copy in memory per request) with the CSP that lets its script run.
(No ``from __future__ import annotations`` here: FastAPI reads the route's dependency
annotations as objects.)
"""

from fastapi import APIRouter
from fastapi.responses import FileResponse, HTMLResponse

from service.api.deps import Cfg, TheJob
from service.api.problems import ERRORS, Problem
from service.export.viewer import CSP
from service.runs.layout import run_dir

router = APIRouter(tags=["artifacts"])


@router.get(
    "/v1/jobs/{job_id}/viewer",
    response_class=HTMLResponse,
    operation_id="getViewer",
    responses={**ERRORS, 200: {"content": {"text/html": {}}}},
)
def job_viewer(job: TheJob, settings: Cfg) -> FileResponse:
    """The job's model.ifc in an offline web IFC viewer (walls coloured by a chosen property,
    a click shows an element's properties and sigmas). 404 until the job has a model."""
    path = run_dir(settings, job.id, job.lease_gen) / "viewer.html"
    if job.status != "succeeded" or "viewer.html" not in job.artifacts or not path.is_file():
        raise Problem(404, "not_found", f"job {job.id} has no model to show (the job is {job.status})")
    return FileResponse(
        path,
        media_type="text/html; charset=utf-8",
        headers={"Content-Security-Policy": CSP, "Cache-Control": "private, max-age=86400, immutable"},
    )
