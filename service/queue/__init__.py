"""The job queue behind one interface, chosen once from the settings: local worker processes
(:mod:`service.queue.local`, the embedded default) or Celery on Redis
(:mod:`service.queue.celery_app`, for scale-out).

The store is the queue's truth in both (a queued row is a job to run; workers claim rows
under a lease, :mod:`service.store`); the queue only hands jobs to workers and stops the
worker of a cancelled job. The API calls :func:`queue_for` once, at start-up, and then only
this interface.
"""

from __future__ import annotations

from typing import Protocol

from service.settings import Settings
from service.store import WorkerId


class Queue(Protocol):
    """What the API needs of the job queue."""

    def start(self) -> None:
        """Bring the workers up (local) or the reaper of lost tasks (Celery)."""

    def submit(self, job_id: str) -> None:
        """A job was stored as queued: hand it to a worker (local workers poll the store)."""

    def stop(self, worker: WorkerId | None) -> None:
        """Stop the process running a job that was just cancelled, and wait for it (local);
        a Celery worker notices the cancellation at its next heartbeat."""

    def ready(self) -> bool:
        """True when a worker can take jobs (local: one is alive; Celery: the broker answers)."""

    def shutdown(self) -> None:
        """Stop what :meth:`start` started."""


def queue_for(settings: Settings) -> Queue:
    """The queue ``HBIM_QUEUE`` names. Celery's client is imported (and configured) only in
    Celery mode."""
    if settings.QUEUE == "celery":
        from service.queue.celery_app import CeleryQueue  # configures the broker client: Celery mode only

        return CeleryQueue(settings)
    from service.queue.local import LocalQueue

    return LocalQueue(settings)
