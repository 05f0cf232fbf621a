"""The work of one job, as a worker process (local pool or Celery) runs it: no HTTP here.

A worker claims a job (a lease of one generation), then forks the analysis into a child
process and stays the lease holder: it renews the lease every ``LEASE_S/3`` from its own
loop (the child's CPU-bound, GIL-holding code cannot starve it), relays the child's progress,
enforces the job timeout and notices a cancellation, and writes the result. The child reads
the cloud, analyses it and writes the exports into ``jobs/<id>/<generation>/`` under an
address space cap (``JOB_MEMORY_MB``), and reports back through a pipe; it never touches the
store. Every write the worker makes names its lease generation, so a worker that was frozen
while another took the job over writes nothing (the store fences it) and removes only its
own generation's folder.
"""

from __future__ import annotations

import logging
import shutil
import time
import traceback
from dataclasses import asdict, dataclass
from pathlib import Path

from analysis.errors import HBIMError
from service.params import options_from
from service.proc import Child, cap_address_space, status_kb
from service.settings import Settings
from service.store import Job, Lease, Store, WorkerId

logger = logging.getLogger(__name__)
# The lease holder wakes at least this often (progress relay, cancellation, timeout).
TICK_S = 0.25
# Progress is reported to the store at most this often by the child (it is relayed at the
# next heartbeat anyway).
PROGRESS_EVERY_S = 0.2
# The job's progress 0..1: reading is the first step, the analysis runs from ANALYSIS_FROM to
# ANALYSIS_FROM + ANALYSIS_SHARE, the export follows: a rough split of a run's time (the
# analysis dominates), so that a bar moves steadily; not a measurement.
PROGRESS_READ, ANALYSIS_FROM, ANALYSIS_SHARE, PROGRESS_EXPORT = 0.01, 0.05, 0.85, 0.92


def artifacts_dir(settings: Settings, job_id: str) -> Path:
    """The job's folder: one subfolder per run (lease generation), the live one is the
    generation the store records."""
    return settings.DATA_DIR / "jobs" / job_id


def run_dir(settings: Settings, job_id: str, gen: int) -> Path:
    """One run's artifacts. Generation 0 is a job finished before runs had generations: its
    files are in the job's folder itself (every run since has a generation of 1 or more)."""
    folder = artifacts_dir(settings, job_id)
    return folder / str(gen) if gen else folder


def upload_dir(settings: Settings, job_id: str) -> Path:
    return settings.DATA_DIR / "uploads" / job_id


@dataclass
class Outcome:
    """How a run ended, as the lease holder saw it."""

    kind: str  # "result" (the child reported), "died", "timeout", "cancelled", "lost"
    result: dict | None = None
    peak_rss_mb: float | None = None
    signal: str | None = None


# --- the child: the analysis itself --------------------------------------------------------
def analyse(settings: Settings, job: Job, folder: Path, send) -> None:
    """Read, analyse, export into ``folder``; report progress and the result with ``send``.
    Runs in the forked child, under the job's address space cap."""
    # heavy (scipy, ifcopenshell, pxr): the API process imports this module without them;
    # a worker has them loaded (warm_up) before it forks this child
    from analysis.pipeline import analyze_file
    from service.export import export_all, export_points

    cap_address_space(settings.JOB_MEMORY_MB)
    last = [0.0]

    def progress(stage: str, frac: float) -> None:
        if time.monotonic() - last[0] >= PROGRESS_EVERY_S:
            last[0] = time.monotonic()
            send({"stage": stage, "progress": round(ANALYSIS_FROM + ANALYSIS_SHARE * frac, 3)})

    def work() -> dict:
        params, opts = options_from(job.params)
        send({"stage": "read", "progress": PROGRESS_READ})
        report, prep = analyze_file(job.input_path, params, max_points=settings.MAX_POINTS, progress=progress)
        send({"stage": "export", "progress": PROGRESS_EXPORT})
        points = export_points(prep)
        del prep  # the voxel cloud is not needed beyond the exports' sample
        # the cold print, not a warm Chromium (service.export.devtools): a server runs several jobs,
        # and a browser held through each analysis would add its 0.3-0.5 GB to every job's peak
        paths = export_all(report, folder, opts, points=points)
        return {"status": "succeeded", "artifacts": sorted(p.name for p in paths.values()),
                "warnings": [asdict(w) for w in report.warnings], "tower_id": report.tower_id}

    send({"result": child_result(work, f"job {job.id}", oom_message(settings, "analysis"))})


def child_result(work, what: str, oom_message: str) -> dict:
    """``work()``'s result dict, or the failure as one (an input's error code and message,
    out_of_memory, or internal_error with the trace in the log), with the child's peak RSS."""
    try:
        result = work()
    except HBIMError as exc:
        result = {"status": "failed", "code": exc.code, "message": exc.message}
    except MemoryError:
        result = {"status": "failed", "code": "out_of_memory", "message": oom_message}
    except Exception as exc:  # a bug: say so, keep the trace in the log
        logger.error("%s: internal error\n%s", what, traceback.format_exc())
        result = {"status": "failed", "code": "internal_error",
                  "message": f"internal error ({type(exc).__name__}); the job's log has the details"}
    result["peak_rss_mb"] = round((status_kb("VmHWM") or 0) / 1024, 1)
    return result


def oom_message(settings: Settings, what: str) -> str:
    return (f"the {what} needed more memory than one job may use (HBIM_JOB_MEMORY_MB = {settings.JOB_MEMORY_MB}): "
            "raise voxel_size, split the cloud, or give jobs more memory")


# --- the lease holder ----------------------------------------------------------------------
def execute(settings: Settings, store: Store, job: Job, worker: WorkerId) -> None:
    """Run a job this worker has claimed, to its end (succeeded, failed or cancelled), or
    until it loses the lease."""
    lease = Lease(job.id, worker, job.lease_gen)
    folder = run_dir(settings, job.id, lease.gen)
    shutil.rmtree(folder, ignore_errors=True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    try:
        child = Child(_work(settings, store, job, folder))
    except OSError as exc:  # no process to be had (EAGAIN, ENOMEM): another run may do better
        logger.error("job %s: cannot start the analysis process (%s); the lease is given up", job.id, exc)
        store.release(lease)
        return
    try:
        outcome = _hold(settings, store, lease, child)
    except BaseException:
        child.kill()
        shutil.rmtree(folder, ignore_errors=True)
        raise
    _record(settings, store, lease, outcome, folder)


def _work(settings: Settings, store: Store, job: Job, folder: Path):
    """What the child runs: the analysis, or a comparison (its inputs' paths found here, in
    the lease holder: the child never touches the store)."""
    if job.kind == "comparison":
        from service.comparisons import run_comparison, sides

        pair = sides(settings, store, job)
        return lambda send: run_comparison(settings, job, pair, folder, send)
    return lambda send: analyse(settings, job, folder, send)


def _hold(settings: Settings, store: Store, lease: Lease, child: Child) -> Outcome:
    """Hold the lease while the child works: relay progress, renew, watch for the end."""
    started = time.monotonic()
    beat_every = settings.LEASE_S / 3
    next_beat = started + beat_every
    stage, progress, result = "read", PROGRESS_READ, None
    while True:
        for msg in child.poll(min(TICK_S, beat_every)):
            if "result" in msg:
                result = msg["result"]
            else:
                stage, progress = msg.get("stage", stage), msg.get("progress", progress)
        if child.eof or result is not None:  # the result is the child's last word
            child.wait()
            kind = "result" if result is not None else "died"
            peak = (result or {}).get("peak_rss_mb") or child.maxrss_mb
            return Outcome(kind, result, peak, child.signal_name())
        now = time.monotonic()
        if now - started > settings.JOB_TIMEOUT_S:
            child.kill()
            return Outcome("timeout", peak_rss_mb=child.maxrss_mb)
        if now >= next_beat:
            next_beat = now + beat_every
            status = _beat(store, lease, settings.LEASE_S, progress, stage)
            if status is None or status == "cancelled":
                child.kill()
                return Outcome("lost" if status is None else "cancelled", peak_rss_mb=child.maxrss_mb)


def _beat(store: Store, lease: Lease, lease_s: float, progress: float, stage: str) -> str | None:
    try:
        status = store.heartbeat(lease, lease_s, progress, stage)
    except Exception:  # a transient database error: the next beat retries
        logger.exception("job %s: heartbeat failed", lease.job_id)
        return "running"
    if status is None:
        logger.warning("job %s: heartbeat fenced: lease generation %d is no longer live (another worker holds the "
                       "job, or it was requeued or deleted); stopping this run, nothing written", lease.job_id, lease.gen)
    return status


def _record(settings: Settings, store: Store, lease: Lease, outcome: Outcome, folder: Path) -> None:
    """Write the end of the run (fenced by the lease generation); remove the run's folder
    unless it holds the live result."""
    kept = False
    if outcome.kind == "result":
        r = outcome.result
        ok = r["status"] == "succeeded"
        written = store.finish(lease, r["status"], error_code=r.get("code"), error_message=r.get("message"),
                               artifacts=r.get("artifacts") if ok else None, peak_rss_mb=outcome.peak_rss_mb,
                               warnings=r.get("warnings"), tower_id=r.get("tower_id") if ok else None)
        kept = ok and written
        if not written:
            logger.warning("job %s: result fenced: lease generation %d is no longer live; the %s result was not "
                           "written", lease.job_id, lease.gen, r["status"])
    elif outcome.kind == "timeout":
        store.finish(lease, "failed", error_code="timeout", peak_rss_mb=outcome.peak_rss_mb,
                     error_message=f"the analysis ran longer than the job timeout ({settings.JOB_TIMEOUT_S} s); "
                                   "raise voxel_size or give segment_bounds to make it faster")
    elif outcome.kind == "died":
        logger.warning("job %s: the analysis process died (%s); the lease is given up for a retry",
                       lease.job_id, outcome.signal or "no report")
        store.release(lease, outcome.peak_rss_mb)
    _wake_comparisons(settings, store, lease.job_id)
    if not kept:
        shutil.rmtree(folder, ignore_errors=True)
        return
    for other in folder.parent.iterdir():  # earlier runs' folders (killed or fenced runs): dead now
        if other.is_dir() and other.name != folder.name:
            shutil.rmtree(other, ignore_errors=True)


def _wake_comparisons(settings: Settings, store: Store, job_id: str) -> None:
    """Celery mode: a comparison waiting for this job was queued as a task that found it not
    ready; queue it again now (the local pool's workers find it by polling)."""
    if settings.QUEUE != "celery":
        return
    from service.celery_app import enqueue  # Celery mode only: configures the broker client

    for cid in store.waiting_on(job_id):
        enqueue(cid)


def warm_up() -> None:
    """Import what every analysis needs once, in the worker, so that each forked child
    starts with it loaded (and shares its pages): the pipeline, the LAS/E57 libraries and
    the exporters' (ifcopenshell, ifctester, pxr, matplotlib). open3d (compressed PCD only) is
    left to the child that needs it."""
    import analysis.pipeline  # noqa: F401 - heavy modules, imported for the children
    import ifcopenshell.api  # noqa: F401
    import laspy  # noqa: F401
    import pxr.Usd  # noqa: F401
    import pye57  # noqa: F401
    import service.export.datasheet  # noqa: F401 - matplotlib
    import service.export.ifc  # noqa: F401
    import service.export.usd  # noqa: F401
    from ifctester import ids  # noqa: F401


def run_job(job_id: str, settings: Settings | None = None) -> str:
    """Claim ``job_id`` if it is queued and run it (the Celery task's body). Idempotent: a job
    already taken, finished or deleted is left alone. Returns the job's final status."""
    settings = settings or Settings()
    store = Store(settings.database_url)
    worker = WorkerId.here("celery")
    job = store.claim(worker, settings.LEASE_S, job_id=job_id)
    if job is None:
        j = store.get(job_id)
        return "missing" if j is None else j.status
    execute(settings, store, job, worker)
    j = store.get(job_id)
    return "missing" if j is None else j.status
