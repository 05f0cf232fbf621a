"""The embedded job queue: worker processes that claim jobs from the store, supervised.

Each worker process loops: claim the oldest queued job, run it (service.jobs.execute). The
supervisor (a thread of the API process) every second: requeues or fails jobs whose lease
expired, restarts dead workers (and expires the lease of the job a dead worker held, so it is
retried at once), kills a worker whose job outran the job timeout or was cancelled and does
not stop, and on start recovers jobs left running by a previous server.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time

from service.settings import Settings
from service.store import Store

logger = logging.getLogger(__name__)


def _worker_main(env: dict, tag: str) -> None:
    os.environ.update(env)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor stops workers, not ^C
    from service.jobs import execute, worker_name

    settings = Settings()
    store = Store(settings.database_url)
    me = worker_name(tag)
    while True:
        try:
            job = store.claim(me, settings.LEASE_S)
        except Exception:
            logger.exception("claim failed")
            time.sleep(1.0)
            continue
        if job is None:
            time.sleep(0.3)
            continue
        execute(settings, store, job, me)


class LocalPool:
    def __init__(self, settings: Settings):
        self.settings = settings
        self.ctx = mp.get_context("spawn")
        self.procs: dict[int, mp.Process] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._supervise, daemon=True, name="hbim-supervisor")
        self.env = {k: v for k, v in os.environ.items() if k.startswith("HBIM_")}
        self.env["HBIM_DATA_DIR"] = str(settings.DATA_DIR)
        self.env["HBIM_DATABASE_URL"] = settings.database_url

    def start(self) -> None:
        store = Store(self.settings.database_url)
        # A previous server's workers died with it: their jobs are retried now.
        for job in store.running():
            store.expire_running(job.id)
        store.reap(self.settings.MAX_ATTEMPTS)
        for slot in range(self.settings.worker_count):
            self._spawn(slot)
        self.thread.start()

    def _spawn(self, slot: int) -> None:
        p = self.ctx.Process(target=_worker_main, args=(self.env, f"w{slot}"), daemon=True, name=f"hbim-worker-{slot}")
        p.start()
        self.procs[slot] = p

    def _by_pid(self) -> dict[int, int]:
        return {p.pid: slot for slot, p in self.procs.items()}

    def _supervise(self) -> None:
        store = Store(self.settings.database_url)
        while not self.stop.wait(1.0):
            try:
                self._tick(store)
            except Exception:
                logger.exception("supervisor tick failed")

    def _tick(self, store: Store) -> None:
        pids = self._by_pid()
        running = store.running()
        for slot, p in list(self.procs.items()):
            if not p.is_alive():
                logger.warning("worker %s (pid %s) died with exit code %s; restarting", slot, p.pid, p.exitcode)
                for job in running:
                    if _pid_of(job.worker) == p.pid:
                        store.expire_running(job.id)
                self._spawn(slot)
        now = time.time()
        for job in running:
            pid = _pid_of(job.worker)
            if pid not in pids:
                continue
            if job.started_at and now - job.started_at > self.settings.JOB_TIMEOUT_S + 10:
                # the worker did not stop itself at the timeout: stop it, fail the job
                self._kill(pid)
                store.finish(job.id, None, "failed", error_code="timeout",
                             error_message=f"the analysis ran longer than the job timeout ({self.settings.JOB_TIMEOUT_S} s)")
        store.reap(self.settings.MAX_ATTEMPTS)

    def kill_worker_of(self, worker: str | None) -> None:
        """Stop the process running a cancelled job right away (its heartbeat would in LEASE_S/3)."""
        pid = _pid_of(worker)
        if pid in self._by_pid():
            self._kill(pid)

    def _kill(self, pid: int) -> None:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    def shutdown(self) -> None:
        self.stop.set()
        for p in self.procs.values():
            if p.is_alive():
                p.kill()
        for p in self.procs.values():
            p.join(timeout=5)


def _pid_of(worker: str | None) -> int | None:
    if not worker:
        return None
    try:
        return int(worker.split(":")[1])
    except (IndexError, ValueError):
        return None
