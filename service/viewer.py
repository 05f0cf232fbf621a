"""``GET /v1/jobs/{id}/viewer``: a job's model.ifc in the offline viewer page
(:mod:`service.export.viewer` writes the page; ``viewer.html`` beside the CLI's outputs is the same).
(No ``from __future__ import annotations`` here: FastAPI reads the route's dependency
annotations as objects.)
"""

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from service.deps import Cfg, TheJob
from service.export.viewer import CSP, viewer_html
from service.jobs import run_dir
from service.params import params_model
from service.problems import ERRORS, Problem

router = APIRouter(tags=["artifacts"])


@router.get("/v1/jobs/{job_id}/viewer", response_class=HTMLResponse, operation_id="getViewer",
            responses={**ERRORS, 200: {"content": {"text/html": {}}}})
def job_viewer(job: TheJob, settings: Cfg) -> HTMLResponse:
    """The job's model.ifc in an offline web IFC viewer (walls coloured by a chosen property,
    a click shows an element's properties and sigmas). 404 until the job has a model."""
    path = run_dir(settings, job.id, job.lease_gen) / "model.ifc"
    if job.status != "succeeded" or "model.ifc" not in job.artifacts or not path.is_file():
        raise Problem(404, "not_found", f"job {job.id} has no model.ifc to show (the job is {job.status})")
    opts = params_model(job.params)
    return HTMLResponse(viewer_html(path.read_bytes(), opts.pset_name, f"HBIM Symmetry: {job.filename}",
                                    opts.colour_parameter), headers={"Content-Security-Policy": CSP})
