"""The job store's lease protocol, on SQLite and on the machine's PostgreSQL."""

from __future__ import annotations

import threading
import time

import pytest

from service.store import Job, Store, new_id
from service_helpers import postgres_database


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


def _job(owner="alice") -> Job:
    return Job(id=new_id(), owner=owner, status="queued", params={}, filename="a.laz", input_path="/nowhere",
               input_size=1, input_sha256="0" * 64, input_format="las")


def test_claim_is_exclusive(store):
    ids = [store.create(_job()).id for _ in range(20)]
    got, lock = [], threading.Lock()

    def worker(name):
        st = Store(store.url)
        while (j := st.claim(name, 30)) is not None:
            with lock:
                got.append(j.id)

    threads = [threading.Thread(target=worker, args=(f"w{i}",)) for i in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert sorted(got) == sorted(ids)  # every job once, none twice


def test_lease_expiry_requeues_then_fails_with_a_reason(store):
    job = store.create(_job())
    for attempt in (1, 2):
        j = store.claim("w", 0.05)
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
    store.claim("w", 0.2)
    for _ in range(3):
        time.sleep(0.1)
        assert store.heartbeat(job.id, "w", 0.2, progress=0.5, stage="axis") == "running"
        assert store.reap(3) == ([], [])
    assert store.get(job.id).stage == "axis"
    store.cancel(job.id, "alice")
    assert store.heartbeat(job.id, "w", 0.2) == "cancelled"
    assert store.finish(job.id, "w", "succeeded") is False  # a cancelled job stays cancelled


def test_only_the_holder_finishes_and_owners_are_separate(store):
    job = store.create(_job())
    store.claim("w1", 30)
    assert store.finish(job.id, "w2", "succeeded") is False
    assert store.finish(job.id, "w1", "succeeded", artifacts=["report.json"]) is True
    assert store.get(job.id, "bob") is None and store.get(job.id, "alice").artifacts == ["report.json"]
    assert store.list("bob", 10, 0) == ([], 0)
    assert store.delete(job.id, "alice") and store.get(job.id) is None
