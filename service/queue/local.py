"""The embedded job queue: worker processes that claim jobs from the store, supervised.

Each worker process loops: claim the oldest queued job, run it (service.runs.runner.execute: the
analysis in a forked child, the lease held by the worker). The supervisor (a thread of the
API process) every second: requeues or fails jobs whose lease expired, restarts dead workers
(and expires the lease of the job a dead worker held, so it is retried at once), kills a
worker whose job outran the job timeout or was cancelled and does not stop.

No worker outlives the server: each gets the kernel's parent-death signal (SIGKILL when the
server dies, even by SIGKILL), checks its parent before every claim, and leads its own
process group with its analysis child, so killing the group stops both. Each worker also
leaves a pid file (pid, start time, and its supervisor's) in ``DATA_DIR/run``; a starting
server kills the workers whose supervisor is gone (should any have survived) and retries
their jobs, whose old lease generation can no longer write.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import signal
import socket
import threading
import time
from pathlib import Path

from service.runs.child import die_with_parent, start_time
from service.runs.runner import execute, warm_up
from service.settings import Settings
from service.store import Store, WorkerId

logger = logging.getLogger(__name__)
# An idle worker looks for a job this often.
IDLE_POLL_S = 0.3
# The supervisor's period (dead workers, timeouts, expired leases).
TICK_S = 1.0
# The supervisor kills a worker this long after its job's timeout (the worker itself stops
# the analysis at the timeout; this is for a worker that cannot).
TIMEOUT_GRACE_S = 10
# A killed worker is gone within this (SIGKILL of its group; /proc polled every DEAD_POLL_S);
# at shutdown a worker gets JOIN_S to be reaped.
DEAD_WAIT_S, DEAD_POLL_S, JOIN_S = 2.0, 0.01, 5


def _worker_main(env: dict, tag: str, supervisor: tuple[int, int]) -> None:
    die_with_parent(supervisor[0])
    os.setpgrp()  # the worker and its analysis child: one group to stop
    os.environ.update(env)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor stops workers, not ^C
    settings = Settings()
    store = Store(settings.database_url)
    _write_pidfile(settings, supervisor)
    warm_up()
    me = WorkerId.here(tag)
    while os.getppid() == supervisor[0]:  # a pipe-free check that the supervisor lives
        try:
            job = store.claim(me, settings.LEASE_S)
        except Exception:
            logger.exception("claim failed")
            time.sleep(1.0)
            continue
        if job is None:
            time.sleep(IDLE_POLL_S)
            continue
        try:
            execute(settings, store, job, me)
        except Exception:  # a bug in the lease holder: the job is retried, the worker goes on
            logger.exception("job %s: the worker failed while holding it; the lease is given up", job.id)
            store.release(job.lease)


def _pidfile(settings: Settings, pid: int) -> Path:
    return settings.DATA_DIR / "run" / f"worker-{socket.gethostname()}-{pid}.json"


def _write_pidfile(settings: Settings, supervisor: tuple[int, int]) -> None:
    path = _pidfile(settings, os.getpid())
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "pid": os.getpid(),
        "start": start_time(os.getpid()),
        "supervisor": list(supervisor),
        "host": socket.gethostname(),
    }
    path.write_text(json.dumps(record))


def _alive(pid: int, start: int | None) -> bool:
    return start is not None and start_time(pid) == start


def kill_orphans(settings: Settings) -> list[int]:
    """Kill the workers of this host whose supervisor is gone (with their analysis child);
    returns their pids. A worker of another live server on this host is left alone."""
    killed = []
    for path in sorted((settings.DATA_DIR / "run").glob(f"worker-{socket.gethostname()}-*.json")):
        try:
            rec = json.loads(path.read_text())
            sup_pid, sup_start = rec["supervisor"]
            pid, start = int(rec["pid"]), rec["start"]
        except (OSError, ValueError, KeyError, TypeError):
            path.unlink(missing_ok=True)
            continue
        if _alive(sup_pid, sup_start):
            continue
        if _alive(pid, start):
            logger.warning("killing orphan worker pid %d (its server, pid %d, is gone)", pid, sup_pid)
            _kill_group(pid)
            killed.append(pid)
        path.unlink(missing_ok=True)
    return killed


def _kill_group(pid: int) -> None:
    """SIGKILL the worker ``pid`` and its analysis child (its process group; a worker that
    has not yet made its group is killed alone, its child does not exist yet)."""
    for kill in (os.killpg, os.kill):
        try:
            kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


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
        self.me = (os.getpid(), start_time(os.getpid()))

    def start(self) -> None:
        store = Store(self.settings.database_url)
        kill_orphans(self.settings)
        # The workers of a previous server died with it (or just now): their jobs are retried
        # now, and the new lease generation fences them out should one still write.
        host = socket.gethostname()
        for job in store.running():
            if job.worker is not None and job.worker.host == host and not Path(f"/proc/{job.worker.pid}").exists():
                store.expire_running(job.id)
        store.reap(self.settings.MAX_ATTEMPTS)
        for slot in range(self.settings.worker_count):
            self._spawn(slot)
        self.thread.start()

    def _spawn(self, slot: int) -> None:
        p = self.ctx.Process(
            target=_worker_main, args=(self.env, f"w{slot}", self.me), daemon=True, name=f"hbim-worker-{slot}"
        )
        p.start()
        self.procs[slot] = p

    def _by_pid(self) -> dict[int, int]:
        return {p.pid: slot for slot, p in self.procs.items()}

    def _supervise(self) -> None:
        store = Store(self.settings.database_url)
        while not self.stop.wait(TICK_S):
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
                _pidfile(self.settings, p.pid).unlink(missing_ok=True)
                for job in running:
                    if _pid_of(job.worker) == p.pid:
                        store.release(job.lease)
                self._spawn(slot)
        now = time.time()
        for job in running:
            pid = _pid_of(job.worker)
            if pid not in pids:
                continue
            if job.started_at and now - job.started_at > self.settings.JOB_TIMEOUT_S + TIMEOUT_GRACE_S:
                # the worker did not stop itself at the timeout: stop it, fail the job
                _kill_group(pid)
                store.finish(
                    job.lease,
                    "failed",
                    error_code="timeout",
                    error_message=f"the analysis ran longer than the job timeout ({self.settings.JOB_TIMEOUT_S} s)",
                )
        store.reap(self.settings.MAX_ATTEMPTS)

    def kill_worker_of(self, worker: WorkerId | None) -> None:
        """Stop the process running a cancelled job, and its analysis, right away (its
        heartbeat would in LEASE_S/3); wait until it is gone, so its files can be removed."""
        pid = _pid_of(worker)
        if pid in self._by_pid():
            _kill_group(pid)
            _wait_dead(pid)

    def shutdown(self) -> None:
        self.stop.set()
        for p in self.procs.values():
            if p.is_alive():
                _kill_group(p.pid)
        for p in self.procs.values():
            p.join(timeout=JOIN_S)
            _pidfile(self.settings, p.pid).unlink(missing_ok=True)


def _wait_dead(pid: int, timeout: float = DEAD_WAIT_S) -> None:
    """Wait until ``pid`` has exited (a zombie or gone); the supervisor reaps it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            return
        if state in ("Z", "X"):
            return
        time.sleep(DEAD_POLL_S)


def _pid_of(worker: WorkerId | None) -> int | None:
    """The pid of a worker of this host (another host's pid means nothing here)."""
    return worker.pid if worker is not None and worker.host == socket.gethostname() else None


class LocalQueue:
    """The local pool as a :class:`service.queue.Queue`: workers claim jobs by polling the
    store, so a submission needs no message."""

    def __init__(self, settings: Settings):
        self.pool = LocalPool(settings)
        self.started = False

    def start(self) -> None:
        self.pool.start()  # kills orphan workers, retries their jobs
        self.started = True

    def submit(self, job_id: str) -> None:
        pass

    def stop(self, worker: WorkerId | None) -> None:
        if self.started:
            self.pool.kill_worker_of(worker)

    def ready(self) -> bool:
        return any(p.is_alive() for p in self.pool.procs.values())

    def shutdown(self) -> None:
        if self.started:
            self.pool.shutdown()
