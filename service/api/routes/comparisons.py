"""``/v1/comparisons``: compare two finished analyses of the caller's (TLS vs ALS, two
epochs; spec 15) as a job of its own: submit, list, get, follow, its files, delete.

Routes are thin: check the pair (both the caller's, neither failed, the same N and number of
segments: 404, 409 or 422 with the reason), store the comparison, queue it, answer 202. A
worker runs it like an analysis (:mod:`service.runs.comparison`) once both analyses have ended:
so two uploads (``POST /v1/jobs`` twice) can be compared at once, without waiting; the pair is
then checked from their parameters (N, manual segment bounds) now, from their reports when the
comparison runs. An analysis that a comparison uses cannot be deleted (409) until the
comparison is.
"""

import asyncio
import json
import shutil

from fastapi import APIRouter, Request, Response

from analysis.compare.differences import check_pair, no_sigmas
from analysis.errors import InputError
from analysis.results import Report
from service.api.deps import Cfg, Owner, Q, St, TheComparison
from service.api.problems import ERRORS, Problem, errors
from service.api.routes.artifacts import ArtifactName, artifact_list, artifact_response
from service.api.routes.jobs import EVENT_RESPONSES, PAGE, Limit, Offset, _too_many_jobs, event_stream, page_of
from service.api.schemas import ArtifactList, ComparisonIn, ComparisonList, ComparisonOut, Status, comparison_out
from service.runs.layout import artifacts_dir, run_dir
from service.settings import Settings
from service.store import ACTIVE, Job, JobId, Store

router = APIRouter(prefix="/v1/comparisons", tags=["comparisons"])
SUBMIT_COMPARISON_ERRORS = {
    **ERRORS,
    **errors(409),
    200: {"description": "the same comparison exists already (queued, running or succeeded): it is returned"},
}


def _analysis(st: Store, settings: Settings, who: str, ref: str, side: str) -> tuple[Job, Report | None]:
    """The caller's analysis ``ref`` (succeeded, queued or running) and its report (None until
    it succeeded); a Problem naming the side."""
    job = st.get(JobId(ref), who, kind="analysis")
    if job is None:
        raise Problem(404, "not_found", f"{side}: no job {ref!r}")
    if job.status in ACTIVE:
        return job, None
    if job.status != "succeeded":
        raise Problem(409, "not_finished", f"{side}: job {ref} is {job.status}; compare analyses that succeeded")
    path = run_dir(settings, job.id, job.lease_gen) / "report.json"
    try:
        return job, Report.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise Problem(409, "not_finished", f"{side}: job {ref} has no readable report.json") from exc


def _check(st: Store, settings: Settings, who: str, body: ComparisonIn) -> tuple[Job, Job]:
    if body.a == body.b:
        raise Problem(422, "bad_pair", "a and b are the same analysis: compare two analyses of one tower")
    ja, ra = _analysis(st, settings, who, body.a, "a")
    jb, rb = _analysis(st, settings, who, body.b, "b")
    try:
        if ra is not None and rb is not None:
            check_pair(ra, rb)
        else:
            _check_params(ja.params, jb.params)
    except InputError as exc:
        raise Problem(422, "bad_pair", exc.message) from exc
    return ja, jb


def _check_params(pa: dict, pb: dict) -> None:
    """What can be told of a pair before its analyses end: sigmas, N, and the number of
    segments when both have manual bounds (InputError with the reason, the words of
    check_pair)."""
    for side, p in (("a", pa), ("b", pb)):
        if p.get("uncertainty") == "off":
            raise InputError(no_sigmas(side))
    if pa["n_sides"] != pb["n_sides"]:
        raise InputError(f"the analyses have N = {pa['n_sides']} and N = {pb['n_sides']}: compare the same polygon.")
    ba, bb = pa["segment_bounds"], pb["segment_bounds"]
    if isinstance(ba, list) and isinstance(bb, list) and len(ba) != len(bb):
        raise InputError(
            f"the analyses have {len(ba) - 1} and {len(bb) - 1} segments: analyse both with the same segment_bounds."
        )


@router.post(
    "",
    status_code=202,
    response_model=ComparisonOut,
    responses=SUBMIT_COMPARISON_ERRORS,
    operation_id="submitComparison",
)
async def submit(body: ComparisonIn, who: Owner, st: St, queue: Q, settings: Cfg, response: Response) -> ComparisonOut:
    """Queue the comparison of two of the caller's analyses with the same N and number of segments,
    both with sigmas (uncertainty on) (B - A, with sigmas and 2-sigma flags; the registration of
    the two clouds, M3C2 distances with their LoD95, the changed patches as BCF topics,
    cloud-to-cloud distances; a pair whose walls agree with no rigid motion fails with
    bad_pair). The same request again (same analyses and parameters, one still queued, running
    or succeeded) answers 200 with that comparison instead of computing it twice. The analyses
    may still be queued or running (two fresh uploads): it runs once both have ended. 404: no
    such job; 409: one failed or was cancelled; 422: a bad pair (the reason says why); 429: the
    key's active jobs are at the limit."""
    ja, jb = await asyncio.to_thread(_check, st, settings, who, body)
    job = Job(
        id=JobId.new(),
        owner=who,
        status="queued",
        kind="comparison",
        ref_a=ja.id,
        ref_b=jb.id,
        params={"a": ja.id, "b": jb.id, "threshold_m": body.threshold_m, "min_patch_m2": body.min_patch_m2},
        filename=f"{ja.filename} vs {jb.filename}"[:400],
        input_path="",
        input_size=0,
        input_sha256="",
        input_format="comparison",
    )
    made = await asyncio.to_thread(st.create_comparison, job, settings.MAX_ACTIVE_JOBS_PER_KEY)
    if made is None:
        raise _too_many_jobs(settings)
    created, new = made
    if new:
        queue.submit(job.id)
    else:
        response.status_code = 200  # the same comparison exists (queued, running or done): it is that one
    response.headers["Location"] = f"/v1/comparisons/{created.id}"
    return comparison_out(created)


@router.get("", response_model=ComparisonList, responses=ERRORS, operation_id="listComparisons")
def list_comparisons(
    who: Owner, st: St, limit: Limit = PAGE, offset: Offset = 0, status: Status | None = None
) -> ComparisonList:
    """The caller's comparisons, newest first."""
    return page_of(ComparisonList, comparison_out, st, who, limit, offset, status, "comparison")


@router.get("/{comparison_id}", response_model=ComparisonOut, responses=ERRORS, operation_id="getComparison")
def get_comparison(job: TheComparison) -> ComparisonOut:
    """The comparison's status, progress, timestamps, error and files."""
    return comparison_out(job)


@router.get("/{comparison_id}/events", responses=EVENT_RESPONSES, operation_id="getComparisonEvents")
async def events(job: TheComparison, who: Owner, st: St, settings: Cfg, request: Request):
    """The comparison's status as server-sent events (event: status), until it ends."""
    return event_stream(job, who, st, settings, request, "comparison", comparison_out)


@router.delete("/{comparison_id}", status_code=204, responses=ERRORS, operation_id="deleteComparison")
def delete_comparison(job: TheComparison, who: Owner, st: St, queue: Q, settings: Cfg) -> Response:
    """Cancel the comparison (stopping its worker) and delete it with its files; its two
    analyses can be deleted then."""
    if job.status in ACTIVE:
        held = st.cancel_run(job.id, who)  # the worker holding it now, not when the request began
        if held is not None:
            queue.stop(held)
    st.delete(job.id, who)
    shutil.rmtree(artifacts_dir(settings, job.id), ignore_errors=True)
    return Response(status_code=204)


@router.get(
    "/{comparison_id}/artifacts",
    response_model=ArtifactList,
    responses=ERRORS,
    operation_id="listComparisonArtifacts",
    tags=["artifacts"],
)
def comparison_artifacts(job: TheComparison, settings: Cfg) -> ArtifactList:
    """The comparison's files (none until it succeeded): comparison.json, comparison.csv,
    comparison.html, its figures as SVG, m3c2.csv, c2c.csv and changes.bcfzip (BCF 2.1: a topic
    per significant patch on its wall's GlobalId)."""
    return artifact_list(job, settings, f"/v1/comparisons/{job.id}/artifacts")


@router.get(
    "/{comparison_id}/artifacts/{name}",
    operation_id="getComparisonArtifact",
    tags=["artifacts"],
    responses={
        **ERRORS,
        **errors(416),
        200: {"content": {"application/octet-stream": {}}},
        206: {"description": "Partial Content"},
        304: {"description": "Not Modified"},
    },
)
def comparison_artifact(job: TheComparison, name: ArtifactName, settings: Cfg, request: Request):
    """One file of the comparison, as getArtifact serves a job's."""
    return artifact_response(job, name, settings, request)
