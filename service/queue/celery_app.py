"""Scale-out on Celery with the Redis broker: the same job code, run by `celery worker`.

    HBIM_QUEUE=celery HBIM_DATABASE_URL=postgresql://... celery -A service.queue.celery_app worker

Tasks are acknowledged late and rejected when their worker is lost, so a message is not lost
with a dying worker; the task is idempotent (service.runs.runner.run_job claims only a queued job,
the fairest one: a message is a turn, so the keys take turns as with the local workers);
the visibility timeout is longer than the job timeout, so Redis does not hand a running job
to a second worker. As in the local pool, the pool process holds the job's lease and the
analysis runs in a child it forks (service.runs.runner.execute), which dies with it.
"""

from __future__ import annotations

import logging
import threading

from celery import Celery
from celery.signals import worker_init, worker_process_init

from analysis.core.heap import limit_arenas
from service.runs.runner import run_job, warm_up
from service.settings import Settings
from service.store import Store, WorkerId

logger = logging.getLogger(__name__)
# The reaper's period: jobs whose worker died are requeued (and re-sent) this often.
REAPER_S = 2.0

_settings = Settings()

app = Celery("hbim", broker=_settings.BROKER_URL)
app.conf.update(
    task_acks_late=True,
    task_reject_on_worker_lost=True,
    worker_prefetch_multiplier=1,
    task_serializer="json",
    accept_content=["json"],
    broker_transport_options={"visibility_timeout": _settings.JOB_TIMEOUT_S + 600},
    broker_connection_retry_on_startup=True,
    task_ignore_result=True,
    task_default_queue=_settings.CELERY_QUEUE,
    task_soft_time_limit=_settings.JOB_TIMEOUT_S + 30,
    task_time_limit=_settings.JOB_TIMEOUT_S + 60,
)


_store: list[Store] = []  # one per pool process, made by its first task


def _the_store() -> Store:
    if not _store:
        _store.append(Store(_settings.database_url))
    return _store[0]


@app.task(name="hbim.run_job")
def run_job_task(job_id: str) -> str:
    """Run the job, then re-send the comparisons that waited for it: each was sent as a task
    that found it not ready (a local worker would find them by polling)."""
    store = _the_store()
    status = run_job(job_id, _settings, store)
    for cid in store.waiting_on(job_id):
        enqueue(cid)
    return status


def enqueue(job_id: str) -> None:
    run_job_task.apply_async(args=[job_id])


def broker_ok() -> bool:
    with app.connection_for_write() as conn:
        conn.ensure_connection(max_retries=1, timeout=2)
    return True


@worker_init.connect
def _cap_arenas(**_) -> None:
    """The worker's main process caps the C heap's arenas before its pool processes are
    forked (they inherit its arenas; analysis.core.heap)."""
    limit_arenas()


@worker_process_init.connect
def _warm(**_) -> None:
    """Each pool process imports the analysis once; every job's forked child then starts warm."""
    warm_up()


class CeleryQueue:
    """Celery as a :class:`service.queue.Queue`: a submission is a task message; a reaper
    thread requeues (and re-sends) the jobs whose worker died, fails those out of attempts
    and re-sends the comparisons that waited for them."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.halt = threading.Event()
        self.thread = threading.Thread(target=self._reap, daemon=True, name="hbim-celery-reaper")

    def start(self) -> None:
        self.thread.start()

    def submit(self, job_id: str) -> None:
        enqueue(job_id)

    def stop(self, worker: WorkerId | None) -> None:
        pass

    def ready(self) -> bool:
        return broker_ok()

    def shutdown(self) -> None:
        self.halt.set()

    def _reap(self) -> None:
        store = Store(self.settings.database_url)
        while not self.halt.wait(REAPER_S):
            try:
                requeued, failed = store.reap(self.settings.MAX_ATTEMPTS)
                for job_id in requeued:
                    enqueue(job_id)
                for job_id in failed:  # a comparison waiting for a failed analysis can run (and fail) now
                    for cid in store.waiting_on(job_id):
                        enqueue(cid)
            except Exception:  # a transient store or broker error: the next period retries
                logger.exception("reaper failed")
