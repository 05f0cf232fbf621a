"""The job store: SQLite (embedded default) or PostgreSQL, the same SQL for both.

A job is queued, running, succeeded, failed or cancelled. A worker claims a queued job
atomically and holds a lease it renews while it works (heartbeat); a job whose lease expires
(its worker was killed or ran out of memory) goes back to the queue until MAX_ATTEMPTS runs,
then fails with a reason. Nothing is lost: the row is written, with its upload on disk,
before the API answers 202.

Two kinds of job share the table and its lease protocol: an ``analysis`` (a cloud in,
report and exports out) and a ``comparison`` of two finished analyses of the same owner
(``ref_a``, ``ref_b``). An analysis that a comparison refers to cannot be deleted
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
import time

from service.store.db import Database
from service.store.records import ACTIVE, FINAL, KINDS, STATUSES, Job, JobId, Lease, WorkerId
from service.store.schema import create_or_migrate

# the statuses of a job that has not ended, as SQL (constants: no parameter needed)
_ACTIVE_SQL = "(" + ", ".join(f"'{s}'" for s in ACTIVE) + ")"

__all__ = ["ACTIVE", "FINAL", "KINDS", "STATUSES", "Job", "JobId", "Lease", "Store", "WorkerId"]


class Store:
    """The job store: jobs and comparisons, their lease protocol and the queries the API
    makes, over :class:`service.store.db.Database` (SQLite or PostgreSQL, the same SQL)."""

    def __init__(self, url: str):
        self.url = url
        self.db = Database(url)
        create_or_migrate(self.db)

    def ping(self) -> bool:
        with self.db.tx() as cur:
            cur.execute("SELECT 1")
            return cur.fetchone() is not None

    def close(self) -> None:
        """Close the idle connections (a transaction later opens a new one)."""
        self.db.close()

    # --- jobs -----------------------------------------------------------------------------
    def create(self, job: Job, max_active: int | None = None) -> Job | None:
        """Store a new job; None (and nothing stored) when its owner already has
        ``max_active`` queued or running jobs. Exact on SQLite (one writer at a time); on
        PostgreSQL concurrent uploads of one key can each see the other's job uncommitted,
        so the cap may be passed by the uploads in flight (themselves capped per key)."""
        try:
            with self.db.tx() as cur:
                self._insert(cur, job, max_active)
        except _Full:
            return None
        return job

    def create_comparison(self, job: Job, max_active: int | None = None) -> tuple[Job, bool] | None:
        """Store a new comparison unless the owner has one of the same analyses and parameters
        queued, running or succeeded: (that one, False); else (``job``, True); None when the
        owner is at ``max_active``. One transaction (SQLite: one writer; PostgreSQL: the
        owner's advisory lock), so twenty identical requests at once make one comparison."""
        try:
            with self.db.tx() as cur:
                if self.db.pg:
                    cur.execute("SELECT pg_advisory_xact_lock(hashtext(?))", (job.owner,))
                cur.execute(
                    "SELECT * FROM jobs WHERE owner = ? AND kind = 'comparison' AND ref_a = ? AND ref_b = ? "
                    "AND params = ? AND status IN ('queued', 'running', 'succeeded') ORDER BY created_at LIMIT 1",
                    (job.owner, job.ref_a, job.ref_b, job.to_row()["params"]),
                )
                row = cur.fetchone()
                if row is not None:
                    return Job.from_row(row), False
                self._insert(cur, job, max_active)
        except _Full:
            return None
        return job, True

    def _insert(self, cur, job: Job, max_active: int | None) -> None:
        """Insert ``job``, stamped now, in the transaction ``cur``; _Full (the transaction
        rolled back by the caller's exit) when its owner then has more than ``max_active``
        queued or running jobs."""
        job.created_at = job.updated_at = time.time()
        d = job.to_row()
        cur.execute(f"INSERT INTO jobs ({', '.join(d)}) VALUES ({', '.join('?' for _ in d)})", tuple(d.values()))
        if max_active is not None and self._active(cur, job.owner) > max_active:
            raise _Full()

    def active(self, owner: str) -> int:
        """The owner's queued and running jobs."""
        with self.db.tx() as cur:
            return self._active(cur, owner)

    @staticmethod
    def _active(cur, owner: str) -> int:
        cur.execute(f"SELECT COUNT(*) AS n FROM jobs WHERE owner = ? AND status IN {_ACTIVE_SQL}", (owner,))
        return int(cur.fetchone()["n"])

    def get(self, job_id: str, owner: str | None = None, kind: str | None = None) -> Job | None:
        """The job (of ``owner`` and of ``kind``, when given), or None."""
        where, args = "id = ?", [job_id]
        for col, val in (("owner", owner), ("kind", kind)):
            if val is not None:
                where += f" AND {col} = ?"
                args.append(val)
        with self.db.tx() as cur:
            cur.execute(f"SELECT * FROM jobs WHERE {where}", tuple(args))
            row = cur.fetchone()
        return Job.from_row(row) if row else None

    def list(
        self, owner: str, limit: int, offset: int, status: str | None = None, kind: str = "analysis"
    ) -> tuple[list[Job], int]:
        where, args = "owner = ? AND kind = ?", [owner, kind]
        if status:
            where += " AND status = ?"
            args.append(status)
        with self.db.tx() as cur:
            cur.execute(f"SELECT COUNT(*) AS n FROM jobs WHERE {where}", tuple(args))
            total = cur.fetchone()["n"]
            cur.execute(
                f"SELECT * FROM jobs WHERE {where} ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
                (*args, limit, offset),
            )
            rows = cur.fetchall()
        return [Job.from_row(r) for r in rows], int(total)

    def claim(self, worker: WorkerId, lease_s: float) -> Job | None:
        """Atomically take the fairest queued job for ``worker``: of the owner with the fewest
        running jobs, then the one served longest ago (round robin over the keys), then the
        oldest; a comparison only once both its analyses have ended."""
        now = time.time()
        with self.db.tx() as cur:
            lock = " FOR UPDATE SKIP LOCKED" if self.db.pg else ""
            cur.execute(f"SELECT id FROM jobs j WHERE status = 'queued' AND {_READY} ORDER BY {_FAIR} LIMIT 1{lock}")
            row = cur.fetchone()
            if row is None:
                return None
            cur.execute(
                "UPDATE jobs SET status = 'running', worker_host = ?, worker_pid = ?, worker_tag = ?, lease_until = ?, "
                "lease_gen = lease_gen + 1, attempts = attempts + 1, started_at = ?, updated_at = ?, "
                "stage = 'starting', progress = 0 WHERE id = ? AND status = 'queued'",
                (worker.host, worker.pid, worker.tag, now + lease_s, now, now, row["id"]),
            )
            if cur.rowcount != 1:
                return None
            cur.execute("SELECT * FROM jobs WHERE id = ?", (row["id"],))
            return Job.from_row(cur.fetchone())

    def heartbeat(
        self, lease: Lease, lease_s: float, progress: float | None = None, stage: str | None = None
    ) -> str | None:
        """Renew the lease (and record progress); returns the job's status, so a worker learns
        of a cancellation, or None when the lease is lost (another generation holds the job,
        or it was requeued or deleted): the caller must stop and write nothing more."""
        now = time.time()
        with self.db.tx() as cur:
            sets, args = ["lease_until = ?", "updated_at = ?"], [now + lease_s, now]
            if progress is not None:
                sets.append("progress = ?")
                args.append(float(progress))
            if stage is not None:
                sets.append("stage = ?")
                args.append(stage)
            cur.execute(
                f"UPDATE jobs SET {', '.join(sets)} WHERE id = ? AND lease_gen = ? AND status = 'running'",
                (*args, lease.job_id, lease.gen),
            )
            cur.execute("SELECT status, lease_gen FROM jobs WHERE id = ?", (lease.job_id,))
            row = cur.fetchone()
        if row is None or row["lease_gen"] != lease.gen or row["status"] not in ("running", "cancelled"):
            return None
        return row["status"]

    def finish(
        self,
        lease: Lease,
        status: str,
        *,
        error_code: str | None = None,
        error_message: str | None = None,
        artifacts: list | None = None,
        peak_rss_mb: float | None = None,
        warnings: list | None = None,
        tower_id: str | None = None,
    ) -> bool:
        """Record the end of a run; only the holder of the live lease generation can."""
        assert status in FINAL
        now = time.time()
        with self.db.tx() as cur:
            cur.execute(
                "UPDATE jobs SET status = ?, error_code = ?, error_message = ?, artifacts = ?, warnings = ?, "
                "finished_at = ?, updated_at = ?, lease_until = NULL, "
                "progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END, stage = ?, peak_rss_mb = ?, "
                "tower_id = COALESCE(?, tower_id) WHERE id = ? AND lease_gen = ? AND status = 'running'",
                (
                    status,
                    error_code,
                    error_message,
                    json.dumps(artifacts or []),
                    json.dumps(warnings or []),
                    now,
                    now,
                    status,
                    status,
                    peak_rss_mb,
                    tower_id,
                    lease.job_id,
                    lease.gen,
                ),
            )
            return cur.rowcount == 1

    def release(self, lease: Lease, peak_rss_mb: float | None = None) -> bool:
        """Give a run up (its analysis process died): its lease expires now and a new
        generation fences the holder out; the reaper requeues or fails the job."""
        with self.db.tx() as cur:
            cur.execute(
                "UPDATE jobs SET lease_until = 0, lease_gen = lease_gen + 1, peak_rss_mb = ? "
                "WHERE id = ? AND lease_gen = ? AND status = 'running'",
                (peak_rss_mb, lease.job_id, lease.gen),
            )
            return cur.rowcount == 1

    def cancel_run(self, job_id: str, owner: str) -> WorkerId | None:
        """Queued or running -> cancelled, as a compare and set on the row as it is now (its
        status and lease generation, read in the same transaction); the worker that held the
        run at that moment (None: it was queued, or ended meanwhile). Whoever stops a worker
        takes it from here, never from a row read before: that worker may have moved on."""
        now = time.time()
        with self.db.tx() as cur:
            cur.execute(
                f"SELECT * FROM jobs WHERE id = ? AND owner = ? AND status IN {_ACTIVE_SQL}{self._lock}",
                (job_id, owner),
            )
            row = cur.fetchone()
            if row is None:
                return None
            held = Job.from_row(row)
            cur.execute(
                "UPDATE jobs SET status = 'cancelled', finished_at = ?, updated_at = ?, stage = 'cancelled', "
                "error_code = 'cancelled', error_message = 'cancelled by the client', lease_until = NULL "
                "WHERE id = ? AND status = ? AND lease_gen = ?",
                (now, now, job_id, held.status, held.lease_gen),
            )
            return held.worker if cur.rowcount == 1 and held.status == "running" else None

    @property
    def _lock(self) -> str:
        return " FOR UPDATE" if self.db.pg else ""  # SQLite: BEGIN IMMEDIATE holds the writer's lock

    def delete(self, job_id: str, owner: str) -> bool:
        """Delete a finished job, unless a comparison refers to it (then nothing changes)."""
        with self.db.tx() as cur:
            cur.execute(
                "DELETE FROM jobs WHERE id = ? AND owner = ? AND status IN ('succeeded', 'failed', 'cancelled') "
                "AND NOT EXISTS (SELECT 1 FROM jobs c WHERE c.ref_a = ? OR c.ref_b = ?)",
                (job_id, owner, job_id, job_id),
            )
            return cur.rowcount == 1

    def users_of(self, job_id: str) -> list[str]:
        """The ids of the comparisons that refer to the job, oldest first."""
        with self.db.tx() as cur:
            cur.execute("SELECT id FROM jobs WHERE ref_a = ? OR ref_b = ? ORDER BY created_at, id", (job_id, job_id))
            return [r["id"] for r in cur.fetchall()]

    def waiting_on(self, job_id: str) -> list[str]:
        """The queued comparisons of the job (to queue again when it ends, in Celery mode)."""
        with self.db.tx() as cur:
            cur.execute("SELECT id FROM jobs WHERE (ref_a = ? OR ref_b = ?) AND status = 'queued'", (job_id, job_id))
            return [r["id"] for r in cur.fetchall()]

    def comparisons_among(self, owner: str, ids: list[str]) -> list[Job]:
        """The owner's succeeded comparisons whose two analyses are both in ``ids``."""
        if not ids:
            return []
        marks = ", ".join("?" for _ in ids)
        with self.db.tx() as cur:
            cur.execute(
                f"SELECT * FROM jobs WHERE owner = ? AND kind = 'comparison' AND status = 'succeeded' "
                f"AND ref_a IN ({marks}) AND ref_b IN ({marks}) ORDER BY id",
                (owner, *ids, *ids),
            )
            return [Job.from_row(r) for r in cur.fetchall()]

    def history(self, owner: str, tower_id: str) -> list[Job]:
        """The owner's succeeded analyses of one tower, oldest first."""
        with self.db.tx() as cur:
            cur.execute(
                "SELECT * FROM jobs WHERE owner = ? AND tower_id = ? AND kind = 'analysis' "
                "AND status = 'succeeded' ORDER BY created_at, id",
                (owner, tower_id),
            )
            return [Job.from_row(r) for r in cur.fetchall()]

    def reap(self, max_attempts: int) -> tuple[list[str], list[str]]:
        """Jobs whose lease expired: requeued (attempts left) or failed. Returns both id lists."""
        now = time.time()
        with self.db.tx() as cur:
            cur.execute("SELECT id, attempts FROM jobs WHERE status = 'running' AND lease_until < ?", (now,))
            rows = cur.fetchall()
            requeued, failed = [], []
            for r in rows:
                if r["attempts"] < max_attempts:
                    cur.execute(
                        "UPDATE jobs SET status = 'queued', worker_host = NULL, worker_pid = NULL, "
                        "worker_tag = NULL, lease_until = NULL, stage = 'requeued', lease_gen = lease_gen + 1, "
                        "progress = 0, updated_at = ? WHERE id = ? AND status = 'running'",
                        (now, r["id"]),
                    )
                    requeued.append(r["id"])
                else:
                    cur.execute(
                        "UPDATE jobs SET status = 'failed', error_code = 'worker_lost', error_message = ?, "
                        "finished_at = ?, updated_at = ?, lease_until = NULL, lease_gen = lease_gen + 1, "
                        "stage = 'failed' "
                        "WHERE id = ? AND status = 'running'",
                        (
                            f"the worker stopped (killed or out of memory) in each of {r['attempts']} attempts; the "
                            "cloud may be too large for a worker's memory: raise voxel_size or split the cloud",
                            now,
                            now,
                            r["id"],
                        ),
                    )
                    failed.append(r["id"])
        return requeued, failed

    def expire_running(self, job_id: str) -> None:
        """Make a running job's lease expire now, whoever holds it (its worker was stopped
        on purpose, or a restarted server takes over): the new generation fences the old
        holder out, and the reaper requeues or fails the job."""
        with self.db.tx() as cur:
            cur.execute(
                "UPDATE jobs SET lease_until = 0, lease_gen = lease_gen + 1 WHERE id = ? AND status = 'running'",
                (job_id,),
            )

    def files_of(self) -> dict[str, tuple[str, int]]:
        """id -> (status, lease generation) of every job: which artifact folder is live."""
        with self.db.tx() as cur:
            cur.execute("SELECT id, status, lease_gen FROM jobs")
            return {r["id"]: (r["status"], int(r["lease_gen"])) for r in cur.fetchall()}

    def running(self) -> list[Job]:
        with self.db.tx() as cur:
            cur.execute("SELECT * FROM jobs WHERE status = 'running'")
            return [Job.from_row(r) for r in cur.fetchall()]

    def counts(self) -> dict[str, int]:
        with self.db.tx() as cur:
            cur.execute("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status")
            got = {r["status"]: int(r["n"]) for r in cur.fetchall()}
        return {s: got.get(s, 0) for s in STATUSES}

    def durations(self) -> list[float]:
        with self.db.tx() as cur:
            cur.execute(
                "SELECT finished_at - started_at AS d FROM jobs WHERE status = 'succeeded' AND started_at IS NOT NULL"
            )
            return [float(r["d"]) for r in cur.fetchall()]


# the claim's order (one SQL for SQLite and PostgreSQL): the owner with the fewest running jobs,
# then the owner whose latest job started longest ago (never: first), then first come first served.
# With one worker, key A's 10 queued jobs let key B's job start next, not after all ten.
_FAIR = (
    "(SELECT COUNT(*) FROM jobs r WHERE r.owner = j.owner AND r.status = 'running'), "
    "COALESCE((SELECT MAX(s.started_at) FROM jobs s WHERE s.owner = j.owner), 0), j.created_at, j.id"
)
# a queued job that may run: an analysis, or a comparison whose analyses have both ended
_READY = (
    "(j.kind = 'analysis' OR NOT EXISTS (SELECT 1 FROM jobs r WHERE (r.id = j.ref_a OR r.id = j.ref_b) "
    f"AND r.status IN {_ACTIVE_SQL}))"
)


class _Full(Exception):
    """Raised inside a transaction to roll a job's insertion back (its owner is at the cap)."""
