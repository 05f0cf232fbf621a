"""The job store: SQLite (embedded default) or PostgreSQL, the same SQL for both.

A job is queued, running, succeeded, failed or cancelled. A worker claims a queued job
atomically and holds a lease it renews while it works (heartbeat); a job whose lease expires
(its worker was killed or ran out of memory) goes back to the queue until MAX_ATTEMPTS runs,
then fails with a reason. Nothing is lost: the row is written, with its upload on disk,
before the API answers 202.

Two kinds of job share the table and its lease protocol: an ``analysis`` (a cloud in,
report and exports out) and a ``comparison`` of two finished analyses of the same owner
(``ref_a``, ``ref_b``; issue 11). An analysis that a comparison refers to cannot be deleted
until the comparison is (:meth:`Store.delete` refuses, :meth:`Store.users_of` says which).
A succeeded analysis records its report's ``tower_id``, the key of a tower's history.

Fencing: every claim gives the run a new lease generation (``lease_gen``), and every write a
worker makes (heartbeat, progress, result) names the generation it holds. A worker that was
frozen (SIGSTOP, a suspended VM) while its lease expired and another worker took the job
finds its generation stale: its writes change nothing, and it learns it lost the job. The
artifacts of a run live in a folder named after its generation, so a stale run cannot touch
the files of the live one either.
"""

from __future__ import annotations

import json
import os
import re
import socket
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from typing import Any

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
FINAL = ("succeeded", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    status TEXT NOT NULL,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    stage TEXT,
    params TEXT NOT NULL,
    filename TEXT NOT NULL,
    input_path TEXT NOT NULL,
    input_size BIGINT NOT NULL,
    input_sha256 TEXT NOT NULL,
    input_format TEXT NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    worker_host TEXT,
    worker_pid INTEGER,
    worker_tag TEXT,
    lease_until DOUBLE PRECISION,
    lease_gen INTEGER NOT NULL DEFAULT 0,
    peak_rss_mb DOUBLE PRECISION,
    error_code TEXT,
    error_message TEXT,
    artifacts TEXT NOT NULL DEFAULT '[]',
    warnings TEXT NOT NULL DEFAULT '[]',
    created_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    updated_at DOUBLE PRECISION NOT NULL
)
"""
_INDEX = "CREATE INDEX IF NOT EXISTS jobs_status_created ON jobs (status, created_at)"
_INDEX2 = "CREATE INDEX IF NOT EXISTS jobs_owner_created ON jobs (owner, created_at)"
# made after the migration (an older store gets tower_id there): a tower's history
_INDEX3 = "CREATE INDEX IF NOT EXISTS jobs_owner_tower ON jobs (owner, tower_id)"
KINDS = ("analysis", "comparison")
# Columns added after the first release: (name, definition) for ALTER TABLE on an old store.
# (A store from before worker_host/pid/tag keeps its unused ``worker`` text column.)
_ADDED = (("lease_gen", "INTEGER NOT NULL DEFAULT 0"), ("peak_rss_mb", "DOUBLE PRECISION"), ("worker_host", "TEXT"),
          ("worker_pid", "INTEGER"), ("worker_tag", "TEXT"), ("warnings", "TEXT NOT NULL DEFAULT '[]'"),
          ("kind", "TEXT NOT NULL DEFAULT 'analysis'"), ("ref_a", "TEXT"), ("ref_b", "TEXT"), ("tower_id", "TEXT"))
# SQLite: a writer waits this long for the lock (claims and heartbeats of every worker share it;
# a transaction holds it for milliseconds, so 30 s means the disk is stuck)
SQLITE_BUSY_S = 30


class JobId(str):
    """A job's id: 32 lowercase hexadecimal digits (a random UUID). :meth:`parse` is the
    only way from a client's text to a JobId."""

    PATTERN = re.compile(r"[0-9a-f]{32}")

    @classmethod
    def new(cls) -> "JobId":
        return cls(uuid.uuid4().hex)

    @classmethod
    def parse(cls, text: str) -> "JobId | None":
        """The id ``text`` spells, or None when it cannot be one."""
        return cls(text) if isinstance(text, str) and cls.PATTERN.fullmatch(text) else None


@dataclass(frozen=True)
class WorkerId:
    """Who runs a job: the host, the process and a tag (the local pool's slot, or "celery");
    stored in the columns worker_host, worker_pid and worker_tag."""

    host: str
    pid: int
    tag: str = ""

    @classmethod
    def here(cls, tag: str = "") -> "WorkerId":
        """This process."""
        return cls(socket.gethostname(), os.getpid(), tag)

    def __str__(self) -> str:  # for logs only; never parsed
        return f"{self.tag or 'worker'} pid {self.pid} on {self.host}"


@dataclass(frozen=True)
class Lease:
    """What a worker holds while it runs a job: the right to write it, for one generation."""

    job_id: str
    worker: WorkerId | None
    gen: int


@dataclass
class Job:
    id: str
    owner: str
    status: str
    params: dict
    filename: str
    input_path: str
    input_size: int
    input_sha256: str
    input_format: str
    progress: float = 0.0
    stage: str | None = None
    attempts: int = 0
    worker: WorkerId | None = None
    lease_until: float | None = None
    lease_gen: int = 0
    peak_rss_mb: float | None = None
    error_code: str | None = None
    error_message: str | None = None
    artifacts: list = field(default_factory=list)
    warnings: list = field(default_factory=list)  # the report's warnings ({code, message, segment, wall})
    kind: str = "analysis"  # or "comparison" (of ref_a and ref_b)
    ref_a: str | None = None
    ref_b: str | None = None
    tower_id: str | None = None  # the report's, once an analysis succeeded
    created_at: float = 0.0
    started_at: float | None = None
    finished_at: float | None = None
    updated_at: float = 0.0

    @classmethod
    def from_row(cls, row: dict) -> "Job":
        d = {k: row[k] for k in _JOB_COLUMNS if k in row}
        for k in ("params", "artifacts", "warnings"):
            d[k] = json.loads(d[k])
        d["id"] = JobId(d["id"])
        host, pid, tag = row.get("worker_host"), row.get("worker_pid"), row.get("worker_tag")
        d["worker"] = WorkerId(host, int(pid), tag or "") if host is not None and pid is not None else None
        return cls(**d)

    def to_row(self) -> dict:
        d = {k: getattr(self, k) for k in _JOB_COLUMNS}
        for k in ("params", "artifacts", "warnings"):
            d[k] = json.dumps(d[k])
        w = self.worker
        d.update(worker_host=w and w.host, worker_pid=w and w.pid, worker_tag=w and w.tag)
        return d

    @property
    def lease(self) -> Lease:
        return Lease(self.id, self.worker, self.lease_gen)


_JOB_COLUMNS = tuple(f.name for f in fields(Job) if f.name != "worker")


class Store:
    """Job store over a DB-API connection; ``?`` placeholders are rewritten for psycopg."""

    def __init__(self, url: str):
        self.url = url
        self.pg = url.startswith(("postgresql://", "postgres://"))
        self._local = threading.local()
        with self._tx() as cur:
            cur.execute(_SCHEMA)
            cur.execute(_INDEX)
            cur.execute(_INDEX2)
        self._migrate()
        with self._tx() as cur:
            cur.execute(_INDEX3)

    def _columns(self) -> set[str]:
        with self._tx() as cur:
            cur.execute("SELECT * FROM jobs WHERE 1 = 0")
            return cur.columns()

    def _migrate(self) -> None:
        """Add the columns an older store lacks (processes starting together may race: the
        loser's ALTER fails and finds the column there)."""
        for name, definition in _ADDED:
            if name in self._columns():
                continue
            try:
                with self._tx() as cur:
                    cur.execute(f"ALTER TABLE jobs ADD COLUMN {name} {definition}")
            except Exception:
                if name not in self._columns():
                    raise

    # --- connections ------------------------------------------------------------------------
    def _connect(self):
        if self.pg:
            import psycopg  # PostgreSQL mode only: the embedded store needs no driver
            from psycopg.rows import dict_row

            return psycopg.connect(self.url, autocommit=False, row_factory=dict_row)
        path = self.url.removeprefix("sqlite:///")
        conn = sqlite3.connect(path, timeout=SQLITE_BUSY_S, isolation_level=None, check_same_thread=False)
        conn.row_factory = sqlite3.Row
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")  # an accepted job survives a power cut
        conn.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_S * 1000}")
        return conn

    def _conn(self):
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._local.conn = self._connect()
        return conn

    @contextmanager
    def _tx(self):
        conn = self._conn()
        if self.pg:
            try:
                with conn.cursor() as cur:
                    yield _Cursor(cur, True)
                conn.commit()
            except BaseException:
                conn.rollback()
                raise
        else:
            cur = conn.cursor()
            cur.execute("BEGIN IMMEDIATE")  # one writer at a time: claims are atomic
            try:
                yield _Cursor(cur, False)
                cur.execute("COMMIT")
            except BaseException:
                cur.execute("ROLLBACK")
                raise

    def ping(self) -> bool:
        with self._tx() as cur:
            cur.execute("SELECT 1")
            return cur.fetchone() is not None

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    # --- jobs -----------------------------------------------------------------------------
    def create(self, job: Job, max_active: int | None = None) -> Job | None:
        """Store a new job; None (and nothing stored) when its owner already has
        ``max_active`` queued or running jobs. Exact on SQLite (one writer at a time); on
        PostgreSQL concurrent uploads of one key can each see the other's job uncommitted,
        so the cap may be passed by the uploads in flight (themselves capped per key)."""
        now = time.time()
        job.created_at = job.updated_at = now
        d = job.to_row()
        cols = ", ".join(d)
        try:
            with self._tx() as cur:
                cur.execute(f"INSERT INTO jobs ({cols}) VALUES ({', '.join('?' for _ in d)})", tuple(d.values()))
                if max_active is not None and self._active(cur, job.owner) > max_active:
                    raise _Full()
        except _Full:
            return None
        return job

    def active(self, owner: str) -> int:
        """The owner's queued and running jobs."""
        with self._tx() as cur:
            return self._active(cur, owner)

    @staticmethod
    def _active(cur, owner: str) -> int:
        cur.execute("SELECT COUNT(*) AS n FROM jobs WHERE owner = ? AND status IN ('queued', 'running')", (owner,))
        return int(cur.fetchone()["n"])

    def get(self, job_id: str, owner: str | None = None, kind: str | None = None) -> Job | None:
        """The job (of ``owner`` and of ``kind``, when given), or None."""
        where, args = "id = ?", [job_id]
        for col, val in (("owner", owner), ("kind", kind)):
            if val is not None:
                where += f" AND {col} = ?"
                args.append(val)
        with self._tx() as cur:
            cur.execute(f"SELECT * FROM jobs WHERE {where}", tuple(args))
            row = cur.fetchone()
        return Job.from_row(row) if row else None

    def list(self, owner: str, limit: int, offset: int, status: str | None = None,
             kind: str = "analysis") -> tuple[list[Job], int]:
        where, args = "owner = ? AND kind = ?", [owner, kind]
        if status:
            where += " AND status = ?"
            args.append(status)
        with self._tx() as cur:
            cur.execute(f"SELECT COUNT(*) AS n FROM jobs WHERE {where}", tuple(args))
            total = cur.fetchone()["n"]
            cur.execute(f"SELECT * FROM jobs WHERE {where} ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
                        (*args, limit, offset))
            rows = cur.fetchall()
        return [Job.from_row(r) for r in rows], int(total)

    def claim(self, worker: WorkerId, lease_s: float, job_id: str | None = None) -> Job | None:
        """Atomically take the oldest queued job (or ``job_id`` if queued) for ``worker``; a
        comparison only once both its analyses have ended."""
        now = time.time()
        with self._tx() as cur:
            lock = " FOR UPDATE SKIP LOCKED" if self.pg else ""
            if job_id is None:
                cur.execute(f"SELECT id FROM jobs j WHERE status = 'queued' AND {_READY} ORDER BY created_at, id "
                            f"LIMIT 1{lock}")
            else:
                cur.execute(f"SELECT id FROM jobs j WHERE status = 'queued' AND id = ? AND {_READY}{lock}", (job_id,))
            row = cur.fetchone()
            if row is None:
                return None
            cur.execute(
                "UPDATE jobs SET status = 'running', worker_host = ?, worker_pid = ?, worker_tag = ?, lease_until = ?, "
                "lease_gen = lease_gen + 1, attempts = attempts + 1, started_at = ?, updated_at = ?, stage = 'starting', "
                "progress = 0 WHERE id = ? AND status = 'queued'",
                (worker.host, worker.pid, worker.tag, now + lease_s, now, now, row["id"]),
            )
            if cur.rowcount != 1:
                return None
            cur.execute("SELECT * FROM jobs WHERE id = ?", (row["id"],))
            return Job.from_row(cur.fetchone())

    def heartbeat(self, lease: Lease, lease_s: float, progress: float | None = None,
                  stage: str | None = None) -> str | None:
        """Renew the lease (and record progress); returns the job's status, so a worker learns
        of a cancellation, or None when the lease is lost (another generation holds the job,
        or it was requeued or deleted): the caller must stop and write nothing more."""
        now = time.time()
        with self._tx() as cur:
            sets, args = ["lease_until = ?", "updated_at = ?"], [now + lease_s, now]
            if progress is not None:
                sets.append("progress = ?")
                args.append(float(progress))
            if stage is not None:
                sets.append("stage = ?")
                args.append(stage)
            cur.execute(f"UPDATE jobs SET {', '.join(sets)} WHERE id = ? AND lease_gen = ? AND status = 'running'",
                        (*args, lease.job_id, lease.gen))
            cur.execute("SELECT status, lease_gen FROM jobs WHERE id = ?", (lease.job_id,))
            row = cur.fetchone()
        if row is None or row["lease_gen"] != lease.gen or row["status"] not in ("running", "cancelled"):
            return None
        return row["status"]

    def finish(self, lease: Lease, status: str, *, error_code: str | None = None, error_message: str | None = None,
               artifacts: list | None = None, peak_rss_mb: float | None = None, warnings: list | None = None,
               tower_id: str | None = None) -> bool:
        """Record the end of a run; only the holder of the live lease generation can."""
        assert status in FINAL
        now = time.time()
        with self._tx() as cur:
            cur.execute(
                "UPDATE jobs SET status = ?, error_code = ?, error_message = ?, artifacts = ?, warnings = ?, "
                "finished_at = ?, updated_at = ?, lease_until = NULL, "
                "progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END, stage = ?, peak_rss_mb = ?, "
                "tower_id = COALESCE(?, tower_id) WHERE id = ? AND lease_gen = ? AND status = 'running'",
                (status, error_code, error_message, json.dumps(artifacts or []), json.dumps(warnings or []), now, now,
                 status, status, peak_rss_mb, tower_id, lease.job_id, lease.gen),
            )
            return cur.rowcount == 1

    def release(self, lease: Lease, peak_rss_mb: float | None = None) -> bool:
        """Give a run up (its analysis process died): its lease expires now and a new
        generation fences the holder out; the reaper requeues or fails the job."""
        with self._tx() as cur:
            cur.execute("UPDATE jobs SET lease_until = 0, lease_gen = lease_gen + 1, peak_rss_mb = ? "
                        "WHERE id = ? AND lease_gen = ? AND status = 'running'", (peak_rss_mb, lease.job_id, lease.gen))
            return cur.rowcount == 1

    def cancel(self, job_id: str, owner: str) -> Job | None:
        """Queued or running -> cancelled (a running worker sees it at its next heartbeat)."""
        now = time.time()
        with self._tx() as cur:
            cur.execute("UPDATE jobs SET status = 'cancelled', finished_at = ?, updated_at = ?, stage = 'cancelled', "
                        "error_code = 'cancelled', error_message = 'cancelled by the client', lease_until = NULL "
                        "WHERE id = ? AND owner = ? AND status IN ('queued', 'running')", (now, now, job_id, owner))
        return self.get(job_id, owner)

    def delete(self, job_id: str, owner: str) -> bool:
        """Delete a finished job, unless a comparison refers to it (then nothing changes)."""
        with self._tx() as cur:
            cur.execute("DELETE FROM jobs WHERE id = ? AND owner = ? AND status IN ('succeeded', 'failed', 'cancelled') "
                        "AND NOT EXISTS (SELECT 1 FROM jobs c WHERE c.ref_a = ? OR c.ref_b = ?)",
                        (job_id, owner, job_id, job_id))
            return cur.rowcount == 1

    def users_of(self, job_id: str) -> list[str]:
        """The ids of the comparisons that refer to the job, oldest first."""
        with self._tx() as cur:
            cur.execute("SELECT id FROM jobs WHERE ref_a = ? OR ref_b = ? ORDER BY created_at, id", (job_id, job_id))
            return [r["id"] for r in cur.fetchall()]

    def waiting_on(self, job_id: str) -> list[str]:
        """The queued comparisons of the job (to queue again when it ends, in Celery mode)."""
        with self._tx() as cur:
            cur.execute("SELECT id FROM jobs WHERE (ref_a = ? OR ref_b = ?) AND status = 'queued'", (job_id, job_id))
            return [r["id"] for r in cur.fetchall()]

    def history(self, owner: str, tower_id: str) -> list[Job]:
        """The owner's succeeded analyses of one tower, oldest first."""
        with self._tx() as cur:
            cur.execute("SELECT * FROM jobs WHERE owner = ? AND tower_id = ? AND kind = 'analysis' "
                        "AND status = 'succeeded' ORDER BY created_at, id", (owner, tower_id))
            return [Job.from_row(r) for r in cur.fetchall()]

    def reap(self, max_attempts: int) -> tuple[list[str], list[str]]:
        """Jobs whose lease expired: requeued (attempts left) or failed. Returns both id lists."""
        now = time.time()
        with self._tx() as cur:
            cur.execute("SELECT id, attempts FROM jobs WHERE status = 'running' AND lease_until < ?", (now,))
            rows = cur.fetchall()
            requeued, failed = [], []
            for r in rows:
                if r["attempts"] < max_attempts:
                    cur.execute("UPDATE jobs SET status = 'queued', worker_host = NULL, worker_pid = NULL, "
                                "worker_tag = NULL, lease_until = NULL, stage = 'requeued', lease_gen = lease_gen + 1, progress = 0, updated_at = ? WHERE id = ? AND status = 'running'",
                                (now, r["id"]))
                    requeued.append(r["id"])
                else:
                    cur.execute(
                        "UPDATE jobs SET status = 'failed', error_code = 'worker_lost', error_message = ?, finished_at = ?, "
                        "updated_at = ?, lease_until = NULL, lease_gen = lease_gen + 1, stage = 'failed' "
                        "WHERE id = ? AND status = 'running'",
                        (f"the worker stopped (killed or out of memory) in each of {r['attempts']} attempts; the cloud "
                         "may be too large for a worker's memory: raise voxel_size or split the cloud", now, now, r["id"]),
                    )
                    failed.append(r["id"])
        return requeued, failed

    def expire_running(self, job_id: str) -> None:
        """Make a running job's lease expire now, whoever holds it (its worker was stopped
        on purpose, or a restarted server takes over): the new generation fences the old
        holder out, and the reaper requeues or fails the job."""
        with self._tx() as cur:
            cur.execute("UPDATE jobs SET lease_until = 0, lease_gen = lease_gen + 1 WHERE id = ? AND status = 'running'",
                        (job_id,))

    def files_of(self) -> dict[str, tuple[str, int]]:
        """id -> (status, lease generation) of every job: which artifact folder is live."""
        with self._tx() as cur:
            cur.execute("SELECT id, status, lease_gen FROM jobs")
            return {r["id"]: (r["status"], int(r["lease_gen"])) for r in cur.fetchall()}

    def running(self) -> list[Job]:
        with self._tx() as cur:
            cur.execute("SELECT * FROM jobs WHERE status = 'running'")
            return [Job.from_row(r) for r in cur.fetchall()]

    def counts(self) -> dict[str, int]:
        with self._tx() as cur:
            cur.execute("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            got = {r["status"]: int(r["n"]) for r in cur.fetchall()}
        return {s: got.get(s, 0) for s in STATUSES}

    def durations(self) -> list[float]:
        with self._tx() as cur:
            cur.execute("SELECT finished_at - started_at AS d FROM jobs WHERE status = 'succeeded' AND started_at IS NOT NULL")
            return [float(r["d"]) for r in cur.fetchall()]


# a queued job that may run: an analysis, or a comparison whose analyses have both ended
_READY = ("(j.kind = 'analysis' OR NOT EXISTS (SELECT 1 FROM jobs r WHERE (r.id = j.ref_a OR r.id = j.ref_b) "
          "AND r.status IN ('queued', 'running')))")


class _Full(Exception):
    """Raised inside a transaction to roll a job's insertion back (its owner is at the cap)."""


class _Cursor:
    """Placeholder translation and dict rows for both drivers."""

    def __init__(self, cur, pg: bool):
        self.cur, self.pg = cur, pg

    def execute(self, sql: str, args: tuple = ()):
        if self.pg:
            sql = sql.replace("?", "%s")
        self.cur.execute(sql, args)

    def fetchone(self) -> dict[str, Any] | None:
        r = self.cur.fetchone()
        return None if r is None else dict(r)

    def fetchall(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.cur.fetchall()]

    @property
    def rowcount(self) -> int:
        return self.cur.rowcount

    def columns(self) -> set[str]:
        """The column names of the last SELECT."""
        return {d[0] for d in self.cur.description or ()}
