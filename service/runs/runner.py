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

import importlib
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from analysis.core.heap import limit_arenas
from service.runs import analysis as analysis_run
from service.runs import comparison as comparison_run
from service.runs.analysis import PROGRESS_READ
from service.runs.child import Child
from service.runs.layout import run_dir
from service.settings import Settings
from service.store import Job, Lease, Store, WorkerId

logger = logging.getLogger(__name__)
# The lease holder wakes at least this often (progress relay, cancellation, timeout).
TICK_S = 0.25
# The plug-ins: per kind of job, the child's work (analysis_run.work_for's signature).
RUNS = {"analysis": analysis_run.work_for, "comparison": comparison_run.work_for}


@dataclass
class Outcome:
    """How a run ended, as the lease holder saw it."""

    kind: str  # "result" (the child reported), "died", "timeout", "cancelled", "lost"
    result: dict | None = None
    peak_rss_mb: float | None = None
    signal: str | None = None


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
    """What the child runs, by the job's kind: each plug-in finds its inputs here, in the
    lease holder (the child never touches the store)."""
    return RUNS[job.kind](settings, store, job, folder)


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
        logger.warning(
            "job %s: heartbeat fenced: lease generation %d is no longer live (another worker holds the "
            "job, or it was requeued or deleted); stopping this run, nothing written",
            lease.job_id,
            lease.gen,
        )
    return status


def _record(settings: Settings, store: Store, lease: Lease, outcome: Outcome, folder: Path) -> None:
    """Write the end of the run (fenced by the lease generation); remove the run's folder
    unless it holds the live result."""
    kept = False
    if outcome.kind == "result":
        r = outcome.result
        ok = r["status"] == "succeeded"
        written = store.finish(
            lease,
            r["status"],
            error_code=r.get("code"),
            error_message=r.get("message"),
            artifacts=r.get("artifacts") if ok else None,
            peak_rss_mb=outcome.peak_rss_mb,
            warnings=r.get("warnings"),
            tower_id=r.get("tower_id") if ok else None,
        )
        kept = ok and written
        if not written:
            logger.warning(
                "job %s: result fenced: lease generation %d is no longer live; the %s result was not written",
                lease.job_id,
                lease.gen,
                r["status"],
            )
    elif outcome.kind == "timeout":
        store.finish(
            lease,
            "failed",
            error_code="timeout",
            peak_rss_mb=outcome.peak_rss_mb,
            error_message=f"the analysis ran longer than the job timeout ({settings.JOB_TIMEOUT_S} s); "
            "raise voxel_size or give segment_bounds to make it faster",
        )
    elif outcome.kind == "died":
        logger.warning(
            "job %s: the analysis process died (%s); the lease is given up for a retry",
            lease.job_id,
            outcome.signal or "no report",
        )
        store.release(lease, outcome.peak_rss_mb)
    if not kept:
        shutil.rmtree(folder, ignore_errors=True)
        return
    for other in folder.parent.iterdir():  # earlier runs' folders (killed or fenced runs): dead now
        if other.is_dir() and other.name != folder.name:
            shutil.rmtree(other, ignore_errors=True)


def warm_up() -> None:
    """Import what every analysis needs once, in the worker, so that each forked child
    starts with it loaded (and shares its pages): the pipeline with the scipy modules its
    stages import when they run, the LAS/E57 libraries and the exporters' (ifcopenshell,
    ifctester, pxr, matplotlib). open3d (compressed PCD only) is
    left to the child that needs it. First the C heap's arena cap (analysis.core.heap): it binds
    only the arenas made after it, and a forked child inherits its parent's, so the worker sets
    it before any thread of its own allocates."""
    limit_arenas()
    import ifcopenshell.api  # noqa: F401
    import laspy  # noqa: F401
    import pxr.Usd  # noqa: F401
    import pye57  # noqa: F401
    from ifctester import ids  # noqa: F401

    from analysis.pipeline import STAGE_MODULES  # heavy modules, imported for the children
    from service.export import EXPORTER_MODULES

    for name in (*STAGE_MODULES, *EXPORTER_MODULES):
        importlib.import_module(name)


def run_job(job_id: str, settings: Settings, store: Store) -> str:
    """The Celery task's body: a message is a turn to run one job, not that job. The fairest
    queued job is claimed (:meth:`service.store.Store.claim`: round robin over the keys, as the
    local workers do), so one key's burst in the broker's queue does not hold another key's job
    behind it; every job sends one message, so every queued job gets a turn. Idempotent: with
    nothing queued the message is spent. Returns the status of the job it ran (or of
    ``job_id``)."""
    worker = WorkerId.here("celery")
    job = store.claim(worker, settings.LEASE_S)
    if job is not None:
        execute(settings, store, job, worker)
    j = store.get(job.id if job is not None else job_id)
    return "missing" if j is None else j.status
