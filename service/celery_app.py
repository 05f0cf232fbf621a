"""Scale-out on Celery with the Redis broker: the same job code, run by `celery worker`.

    HBIM_QUEUE=celery HBIM_DATABASE_URL=postgresql://... celery -A service.celery_app worker

Tasks are acknowledged late and rejected when their worker is lost, so a message is not lost
with a dying worker; the task is idempotent (service.jobs.run_job claims only a queued job);
the visibility timeout is longer than the job timeout, so Redis does not hand a running job
to a second worker. As in the local pool, the pool process holds the job's lease and the
analysis runs in a child it forks (service.jobs.execute), which dies with it.
"""

from __future__ import annotations

from celery import Celery
from celery.signals import worker_process_init

from service.jobs import run_job, warm_up
from service.settings import Settings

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


@app.task(name="hbim.run_job")
def run_job_task(job_id: str) -> str:
    return run_job(job_id)


def enqueue(job_id: str) -> None:
    run_job_task.apply_async(args=[job_id])


def broker_ok() -> bool:
    with app.connection_for_write() as conn:
        conn.ensure_connection(max_retries=1, timeout=2)
    return True


@worker_process_init.connect
def _warm(**_) -> None:
    """Each pool process imports the analysis once; every job's forked child then starts warm."""
    warm_up()
