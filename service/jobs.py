"""The work of one job, as a worker process (local pool or Celery) runs it: no HTTP here.

It receives a job id and the settings, claims the job in the store, renews its lease from a
heartbeat thread (which also notices a cancellation), runs the analysis and the exports into
a temporary folder that becomes the artifacts folder only on success, and records the end.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import threading
import time
import traceback
from pathlib import Path

from service.settings import Settings
from service.store import Job, Store

logger = logging.getLogger(__name__)


class Cancelled(Exception):
    """The job was cancelled or deleted while it ran."""


def artifacts_dir(settings: Settings, job_id: str) -> Path:
    return settings.DATA_DIR / "jobs" / job_id


def upload_dir(settings: Settings, job_id: str) -> Path:
    return settings.DATA_DIR / "uploads" / job_id


def worker_name(tag: str = "") -> str:
    return f"{socket.gethostname()}:{os.getpid()}{':' + tag if tag else ''}"


class _Heartbeat(threading.Thread):
    def __init__(self, store_url: str, job: Job, worker: str, lease_s: float):
        super().__init__(daemon=True)
        self.store = Store(store_url)
        self.job, self.worker, self.lease_s = job, worker, lease_s
        self.progress, self.stage = 0.0, "starting"
        self.cancelled = threading.Event()
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.wait(self.lease_s / 3):
            try:
                status = self.store.heartbeat(self.job.id, self.worker, self.lease_s, self.progress, self.stage)
            except Exception:  # a transient database error: the next beat retries
                logger.exception("heartbeat failed")
                continue
            if status != "running":
                self.cancelled.set()
                return


def options_from(p: dict):
    """AnalysisParams and ExportOptions from one parameter dict, the vocabulary shared by the
    API's ``params``, the stored job and the CLI. Raises ParameterError."""
    from analysis.params import AnalysisParams, parse_bounds
    from service.ifc_export import ExportOptions

    ap = AnalysisParams(
        n_sides=p.get("n_sides", 8), segment_bounds=parse_bounds(p.get("segment_bounds", "auto")),
        cardinal_shift=p.get("cardinal_shift", 0), reference_radius=p.get("reference_radius"),
        voxel_size=p.get("voxel_size", 0.01), ransac_threshold=p.get("ransac_threshold"), seed=p.get("seed", 0),
        tower_id=p.get("tower_id"),
    )
    eo = ExportOptions(pset_name=p.get("pset_name", "Pset_HBIMSymmetry"), wall_thickness_m=p.get("wall_thickness", 0.5),
                       crs=p.get("crs"), sensor=p.get("sensor"))
    return ap, eo


def execute(settings: Settings, store: Store, job: Job, worker: str) -> None:
    """Run a job this worker has claimed, to its end (succeeded, failed or cancelled)."""
    from analysis.errors import HBIMError
    from analysis.pipeline import analyze
    from analysis.readers import read_cloud
    from service.export import export_all

    hb = _Heartbeat(settings.database_url, job, worker, settings.LEASE_S)
    hb.start()
    final = artifacts_dir(settings, job.id)
    tmp = final.with_name(final.name + f".tmp-{os.getpid()}")
    started = time.monotonic()

    def progress(stage: str, frac: float) -> None:
        hb.stage, hb.progress = stage, round(0.05 + 0.85 * frac, 3)
        if hb.cancelled.is_set():
            raise Cancelled()
        if time.monotonic() - started > settings.JOB_TIMEOUT_S:
            raise TimeoutError()

    try:
        params, opts = options_from(job.params)
        hb.stage, hb.progress = "read", 0.01
        cloud = read_cloud(job.input_path)
        progress("read", 0.0)
        report = analyze(cloud, params, progress=progress)
        hb.stage, hb.progress = "export", 0.92
        shutil.rmtree(tmp, ignore_errors=True)
        paths = export_all(report, tmp, opts, points=cloud.points)
        if hb.cancelled.is_set():
            raise Cancelled()
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        names = sorted(p.name for p in paths.values())
        if not store.finish(job.id, worker, "succeeded", artifacts=names):
            shutil.rmtree(final, ignore_errors=True)  # cancelled or deleted meanwhile
    except Cancelled:
        shutil.rmtree(tmp, ignore_errors=True)
    except HBIMError as exc:
        store.finish(job.id, worker, "failed", error_code=exc.code, error_message=exc.message)
    except TimeoutError:
        store.finish(job.id, worker, "failed", error_code="timeout",
                     error_message=f"the analysis ran longer than the job timeout ({settings.JOB_TIMEOUT_S} s); "
                                   "raise voxel_size or give segment_bounds to make it faster")
    except MemoryError:
        store.finish(job.id, worker, "failed", error_code="out_of_memory",
                     error_message="the cloud does not fit in a worker's memory: raise voxel_size or split the cloud")
    except Exception as exc:  # a bug: say so, keep the trace in the log
        logger.error("job %s: internal error\n%s", job.id, traceback.format_exc())
        store.finish(job.id, worker, "failed", error_code="internal_error",
                     error_message=f"internal error ({type(exc).__name__}); the job's log has the details")
    finally:
        hb.stop.set()
        shutil.rmtree(tmp, ignore_errors=True)


def run_job(job_id: str, settings: Settings | None = None) -> str:
    """Claim ``job_id`` if it is queued and run it (the Celery task's body). Idempotent: a job
    already taken, finished or deleted is left alone. Returns the job's final status."""
    settings = settings or Settings()
    store = Store(settings.database_url)
    worker = worker_name("celery")
    job = store.claim(worker, settings.LEASE_S, job_id=job_id)
    if job is None:
        j = store.get(job_id)
        return "missing" if j is None else j.status
    execute(settings, store, job, worker)
    j = store.get(job_id)
    return "missing" if j is None else j.status
