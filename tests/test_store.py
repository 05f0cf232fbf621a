"""The job store's lease protocol, on SQLite and on the machine's PostgreSQL."""

from __future__ import annotations

import sqlite3
import threading
import time

import pytest
from service_helpers import postgres_database

from service.store import Job, JobId, Lease, Store, WorkerId


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    if request.param == "sqlite":
        yield Store(f"sqlite:///{tmp_path / 'jobs.db'}")
        return
    url, drop = postgres_database()
    st = Store(url)
    yield st
    st.close()
    drop()


def W(tag: str) -> WorkerId:
    return WorkerId("host-1", 4242, tag)


def _job(owner="alice") -> Job:
    return Job(
        id=JobId.new(),
        owner=owner,
        status="queued",
        params={},
        filename="a.laz",
        input_path="/nowhere",
        input_size=1,
        input_sha256="0" * 64,
        input_format="las",
    )


def test_claim_is_exclusive(store):
    ids = [store.create(_job()).id for _ in range(20)]
    got, lock = [], threading.Lock()

    def worker(name):
        st = Store(store.url)
        while (j := st.claim(W(name), 30)) is not None:
            with lock:
                got.append(j.id)

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert sorted(got) == sorted(ids)  # every job once, none twice


def test_lease_expiry_requeues_then_fails_with_a_reason(store):
    job = store.create(_job())
    for attempt in (1, 2):
        j = store.claim(W("w"), 0.05)
        assert j.id == job.id and j.attempts == attempt
        time.sleep(0.1)
        requeued, failed = store.reap(max_attempts=2)
        if attempt == 1:
            assert requeued == [job.id] and store.get(job.id).status == "queued"
    assert failed == [job.id]
    j = store.get(job.id)
    assert j.status == "failed" and j.error_code == "worker_lost" and "attempts" in j.error_message


def test_heartbeat_keeps_the_lease_and_reports_cancellation(store):
    job = store.create(_job())
    lease = store.claim(W("w"), 0.2).lease
    for _ in range(3):
        time.sleep(0.1)
        assert store.heartbeat(lease, 0.2, progress=0.5, stage="axis") == "running"
        assert store.reap(3) == ([], [])
    assert store.get(job.id).stage == "axis"
    assert store.cancel_run(job.id, "alice") == W("w")  # the worker that held it
    assert store.heartbeat(lease, 0.2) == "cancelled"
    assert store.finish(lease, "succeeded") is False  # a cancelled job stays cancelled


def test_only_the_holder_finishes_and_owners_are_separate(store):
    job = store.create(_job())
    lease = store.claim(W("w1"), 30).lease
    assert store.finish(Lease(job.id, W("w2"), lease.gen + 1), "succeeded") is False
    assert store.finish(lease, "succeeded", artifacts=["report.json"]) is True
    assert store.get(job.id, "bob") is None and store.get(job.id, "alice").artifacts == ["report.json"]
    assert store.list("bob", 10, 0) == ([], 0)
    assert store.delete(job.id, "alice") and store.get(job.id) is None


def test_a_stale_lease_generation_writes_nothing(store):
    """Fencing: worker A's lease expires (it was frozen), B claims the job; A's heartbeat,
    progress and result change nothing, and A learns it lost the job."""
    job = store.create(_job())
    stale = store.claim(W("A"), 0.05).lease
    time.sleep(0.1)
    assert store.reap(3) == ([job.id], [])
    live = store.claim(W("B"), 30).lease
    assert live.gen > stale.gen
    assert store.heartbeat(stale, 30, progress=0.9, stage="export") is None
    assert store.finish(stale, "succeeded", artifacts=["report.json"]) is False
    assert store.release(stale) is False
    j = store.get(job.id)
    assert (j.status, j.worker, j.stage, j.progress, j.artifacts) == ("running", W("B"), "starting", 0, [])
    assert store.heartbeat(live, 30, progress=0.5) == "running"
    assert store.finish(live, "failed", error_code="x", error_message="y") is True


def test_release_and_expiry_fence_the_holder(store):
    job = store.create(_job())
    lease = store.claim(W("A"), 30).lease
    assert store.release(lease) is True  # its analysis died: the lease is given up
    assert store.heartbeat(lease, 30) is None
    assert store.reap(3) == ([job.id], [])
    lease = store.claim(W("A"), 30).lease
    store.expire_running(job.id)  # a restarted server takes the job back
    assert store.finish(lease, "succeeded") is False


def test_active_jobs_cap_per_owner(store):
    for _ in range(2):
        assert store.create(_job(), max_active=2) is not None
    assert store.create(_job(), max_active=2) is None
    assert store.active("alice") == 2 and store.create(_job("bob"), max_active=2) is not None
    assert store.list("alice", 10, 0)[1] == 2  # the refused job left nothing


def test_an_old_store_gains_the_new_columns(tmp_path):

    path = tmp_path / "old.db"
    conn = sqlite3.connect(path)
    conn.execute(
        "CREATE TABLE jobs (id TEXT PRIMARY KEY, owner TEXT NOT NULL, status TEXT NOT NULL, progress "
        "DOUBLE PRECISION NOT NULL DEFAULT 0, stage TEXT, params TEXT NOT NULL, filename TEXT NOT NULL, "
        "input_path TEXT NOT NULL, input_size BIGINT NOT NULL, input_sha256 TEXT NOT NULL, input_format TEXT "
        "NOT NULL, attempts INTEGER NOT NULL DEFAULT 0, worker TEXT, lease_until DOUBLE PRECISION, error_code "
        "TEXT, error_message TEXT, artifacts TEXT NOT NULL DEFAULT '[]', created_at DOUBLE PRECISION NOT NULL, "
        "started_at DOUBLE PRECISION, finished_at DOUBLE PRECISION, updated_at DOUBLE PRECISION NOT NULL)"
    )
    conn.commit()
    conn.close()
    st = Store(f"sqlite:///{path}")
    job = st.create(_job())
    claimed = st.claim(W("w"), 30)
    assert claimed.lease_gen == 1 and claimed.worker == W("w") and st.get(job.id).peak_rss_mb is None
    assert st.get(job.id).warnings == []


def test_worker_identity_and_warnings_round_trip(store):
    """The worker is stored in its columns (host, pid, tag) and read back as the same value;
    the report's warnings are kept with the result."""
    job = store.create(_job())
    me = WorkerId("tower-host", 31337, "w0")
    lease = store.claim(me, 30).lease
    assert store.get(job.id).worker == me and lease.worker == me
    warn = [{"code": "imputed_wall", "message": "segment 1, wall N: imputed", "segment": 1, "wall": 2}]
    assert store.finish(lease, "succeeded", artifacts=["report.json"], warnings=warn)
    assert store.get(job.id).warnings == warn


def test_job_ids_are_typed():
    assert JobId.parse(JobId.new()) is not None and len(JobId.new()) == 32
    for bad in ("nonexistent", "A" * 32, "0" * 31, "0" * 33, "../" + "0" * 29, None, 5):
        assert JobId.parse(bad) is None, bad


def test_a_comparison_waits_for_its_analyses_and_keeps_them(store):
    """A comparison is claimed only once both its analyses have ended; neither can
    be deleted while it exists; a succeeded analysis records its tower_id for the history."""
    from dataclasses import replace

    a, b = store.create(_job()), store.create(_job())
    cmp = store.create(replace(_job(), kind="comparison", ref_a=a.id, ref_b=b.id, input_format="comparison"))
    got = store.claim(W("w"), 30)
    assert got.id == a.id
    # the comparison is the only queued job, and is not taken while b runs
    assert store.claim(W("w"), 30).id == b.id and store.claim(W("w"), 30) is None
    assert store.get(cmp.id).status == "queued" and store.waiting_on(b.id) == [cmp.id]
    assert store.finish(store.get(a.id).lease, "succeeded", artifacts=["report.json"], tower_id="t-1")
    assert store.finish(store.get(b.id).lease, "failed", error_code="corrupt_file", error_message="x")
    assert store.claim(W("w"), 30).id == cmp.id  # both ended (one failed: the comparison will say so)
    assert store.users_of(a.id) == [cmp.id] and not store.delete(a.id, "alice")
    assert [j.id for j in store.history("alice", "t-1")] == [a.id] and store.history("bob", "t-1") == []
    assert store.list("alice", 10, 0)[1] == 2 and store.list("alice", 10, 0, kind="comparison")[1] == 1
    assert store.get(cmp.id, "alice", kind="analysis") is None
    store.finish(store.get(cmp.id).lease, "succeeded", artifacts=[])
    assert store.delete(cmp.id, "alice") and store.delete(a.id, "alice")


class _Queue:
    """A queue that records whom it was asked to stop."""

    def __init__(self):
        self.stopped = []

    def stop(self, worker):
        self.stopped.append(worker)


def test_a_delete_stops_the_worker_holding_the_job_now(store, tmp_path):
    """The delete race (issue 19), interleaved by hand: the route read the job running on
    worker 1; before its DELETE acts, the lease expires, the job is requeued and worker 2
    claims it, and worker 1 takes another job. The stop goes to worker 2 (which holds it now),
    never to worker 1 (whose new job is not the client's to stop)."""
    from service.api.routes.jobs import delete_job
    from service.settings import Settings

    settings = Settings(DATA_DIR=tmp_path / "data")
    job = store.create(_job())
    w1, w2 = WorkerId("host-1", 1001, "a"), WorkerId("host-1", 1002, "b")
    assert store.claim(w1, 0.05).id == job.id
    stale = store.get(job.id)  # what the route's dependency read
    time.sleep(0.1)
    assert store.reap(max_attempts=3)[0] == [job.id]
    other = store.create(_job())
    assert store.claim(w2, 30).id == job.id and store.claim(w1, 30).id == other.id
    queue = _Queue()
    assert delete_job(stale, "alice", store, queue, settings).status_code == 204
    assert queue.stopped == [w2] and store.get(job.id) is None
    assert store.get(other.id).status == "running"
    # a job that ended meanwhile stops nobody
    done = store.create(_job())
    lease = store.claim(w2, 30)
    stale = store.get(done.id)
    store.finish(Lease(lease.id, w2, lease.lease_gen), "succeeded")
    queue = _Queue()
    assert delete_job(stale, "alice", store, queue, settings).status_code == 204 and queue.stopped == []
