"""Issue 9: no input freezes, exhausts or outlives the service. Every probe of the issue
against a real uvicorn server on loopback (real worker processes, SQLite or PostgreSQL),
with the timings and memory (VmRSS/VmHWM from /proc) the issue asks for."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import hostile_files as hf
import httpx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from service_helpers import BIN, KEYS, Server, submit, wait

from analysis.simulate import synthetic as sy
from service.api.app import create_app
from service.api.problems import Problem
from service.api.routes.jobs import validate_params
from service.settings import Settings, SettingsError
from service.store import Store

PARAMS = {"n_sides": 6, "segment_bounds": [120.0, 126.0, 131.0], "sensor": "ALS"}
SLOW_PARAMS = {"segment_bounds": [120.0, 125.0, 129.5, 133.5, 137.0]}


# --- helpers -------------------------------------------------------------------------------
def proc_kb(pid: int, field: str) -> int | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    line = next((l for l in text.splitlines() if l.startswith(field + ":")), None)
    return int(line.split()[1]) if line else None


def alive(pid: int) -> bool:
    """Running (not a zombie, not gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def worker_pids(srv: Server, timeout: float = 30.0, expect: int = 1) -> list[int]:
    """The live worker processes of ``srv`` (from their pid files), once ``expect`` are up."""
    end = time.time() + timeout
    while time.time() < end:
        pids = []
        for f in (srv.data_dir / "run").glob("worker-*.json"):
            try:
                rec = json.loads(f.read_text())
            except (OSError, ValueError):
                continue
            if rec["supervisor"][0] == srv.proc.pid and alive(rec["pid"]):
                pids.append(rec["pid"])
        if len(pids) >= expect:
            return sorted(pids)
        time.sleep(0.1)
    raise TimeoutError("workers did not start")


def children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def idle_rss_mb(pid: int, timeout: float = 30.0) -> float:
    """A worker's resident size once it has finished importing (two equal readings)."""
    last, end = None, time.time() + timeout
    while time.time() < end:
        rss = proc_kb(pid, "VmRSS")
        if rss is not None and last is not None and abs(rss - last) < 512 and rss > 100 * 1024:
            return rss / 1024
        last = rss
        time.sleep(0.5)
    return (proc_kb(pid, "VmRSS") or 0) / 1024


def raw_http(port: int, head: bytes, body: bytes, *, close_write: bool = False, timeout: float = 10.0) -> bytes:
    """Send ``head`` + ``body`` as they are (no client fixing them up); the response bytes."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as s:
        s.sendall(head + body)
        if close_write:
            s.shutdown(socket.SHUT_WR)
        return read_response(s)


def read_response(s: socket.socket) -> bytes:
    """One HTTP response's bytes (head and Content-Length body) from ``s``."""
    got = b""
    try:
        while data := s.recv(65536):
            got += data
            head, sep, rest = got.partition(b"\r\n\r\n")
            length = next(
                (int(l.split(b":")[1]) for l in head.lower().split(b"\r\n") if l.startswith(b"content-length:")), None
            )
            if sep and length is not None and len(rest) >= length:
                break
    except (socket.timeout, ConnectionResetError):
        pass
    return got


def multipart_head(port: int, boundary: str, length: int | None, extra: str = "") -> bytes:
    cl = f"Content-Length: {length}\r\n" if length is not None else "Transfer-Encoding: chunked\r\n"
    return (
        f"POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nAuthorization: Bearer {KEYS['alice']}\r\n"
        f"Content-Type: multipart/form-data; boundary={boundary}\r\n{cl}{extra}\r\n"
    ).encode()


def part(boundary: str, name: str, data: bytes, filename: str | None = None) -> bytes:
    disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
    return f"--{boundary}\r\nContent-Disposition: {disp}\r\n\r\n".encode() + data + b"\r\n"


def nothing_left(srv: Server) -> bool:
    """No upload folder without its job, no partial file."""
    uploads = srv.data_dir / "uploads"
    if not uploads.exists():
        return True
    jobs = Store(f"sqlite:///{(srv.data_dir / 'jobs.db').resolve()}").files_of()
    return all(f.name in jobs and not list(f.glob("*.part")) for f in uploads.iterdir())


@pytest.fixture(scope="module")
def tower(tmp_path_factory) -> Path:
    spec, _ = sy.preset("hexagon")
    return sy.write_cloud(
        sy.generate(spec, sy.Sampling.als(density=250.0)).points, tmp_path_factory.mktemp("tower") / "hexagon.laz"
    )


@pytest.fixture(scope="module")
def slow_tower(tmp_path_factory) -> Path:
    """1.4M points: an analysis of ~10 s on this machine."""

    spec, sampling = sy.preset("gediminas")
    return sy.write_cloud(
        sy.generate(spec, replace(sampling, density=3000.0)).points, tmp_path_factory.mktemp("slow") / "gediminas.laz"
    )


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    """One worker, 100 MB uploads: the probes' server."""
    s = Server(tmp_path_factory.mktemp("probe"), {"HBIM_WORKERS": "1", "HBIM_MAX_UPLOAD_MB": "100"}).start()
    yield s
    s.stop()


# --- 1. bounded work for every input -------------------------------------------------------
def test_backtracking_text_is_refused_at_once_and_health_stays_fast(srv, tmp_path):
    """The 74- and 104-byte files (x4 per 2 tokens with the old regex) answer 415 within 1 s
    while /v1/health, polled throughout, answers every time in < 50 ms; so does a 60 MB text
    upload (parsing on the loop, writing from a thread)."""
    files = [hf.backtracking_text(tmp_path, 24), hf.backtracking_text(tmp_path, 34)]
    assert [f.stat().st_size for f in files] == [71, 101]
    big = tmp_path / "big.xyz"
    big.write_bytes(b"582000.123 6061000.456 120.789\n" * 2_000_000)
    latencies, stop = [], threading.Event()

    def poll():
        with httpx.Client(base_url=srv.url, timeout=5) as h:
            while not stop.is_set():
                t0 = time.perf_counter()
                assert h.get("/v1/health").status_code == 200
                latencies.append(time.perf_counter() - t0)
                time.sleep(0.01)

    poller = threading.Thread(target=poll)
    poller.start()
    try:
        with srv.client() as c:
            time.sleep(0.2)
            for f in files * 3:
                t0 = time.perf_counter()
                r = submit(c, f, PARAMS)
                took = time.perf_counter() - t0
                assert r.status_code == 415 and r.json()["code"] == "unsupported_format", r.text
                assert took < 1.0, took
            t0 = time.perf_counter()
            r = submit(c, big, PARAMS)
            assert r.status_code == 202, r.text
            big_s = time.perf_counter() - t0
            time.sleep(0.2)
    finally:
        stop.set()
        poller.join()
    print(
        f"\nhealth during uploads: {len(latencies)} calls, max {max(latencies) * 1000:.1f} ms; "
        f"60 MB upload {big_s:.2f} s"
    )
    assert len(latencies) >= 20 and max(latencies) < 0.050, sorted(latencies)[-5:]
    wait(srv.client(), r.json()["id"], timeout=120)


PROBES = [  # (file maker, error code, words of the message)
    (hf.long_line, "corrupt_file", "line 1 is 54 MB long; a point row has 3 to 30 numbers"),
    (hf.lying_pcd, "corrupt_file", "compressed size field says 600,000,000 bytes"),
    (hf.wide_csv, "corrupt_file", "line 1 is 2.0 MB long; a point row has 3 to 30 numbers"),
    (hf.laz_claiming, "corrupt_file", "number_of_point_records says 4,000,000,000 points"),
    (hf.las14_claiming, "corrupt_file", "number_of_point_records (64-bit, LAS 1.4) says 4,611,686,018,427,387,904"),
]


def test_hostile_files_fail_with_a_code_and_bounded_worker_memory(srv, tmp_path):
    """Each probe fails with its code and a message naming the cause; the analysis
    process's peak (its VmHWM, read from /proc/self/status as it ends) stays within 128 MB
    of the worker's idle VmRSS (read here from /proc), and so does the worker's own VmHWM."""
    pid = worker_pids(srv)[0]
    idle = idle_rss_mb(pid)
    hwm_before = proc_kb(pid, "VmHWM") / 1024
    report = []
    with srv.client() as c:
        for make, code, words in PROBES:
            path = make(tmp_path)
            r = submit(c, path, {})
            assert r.status_code == 202, (path.name, r.text)
            job = wait(c, r.json()["id"], timeout=60)
            assert job["status"] == "failed" and job["error"]["code"] == code, (path.name, job)
            assert words in job["error"]["message"], (path.name, job["error"])
            took = (
                datetime.fromisoformat(job["finished_at"]) - datetime.fromisoformat(job["started_at"])
            ).total_seconds()
            report.append((path.name, path.stat().st_size, took, job["peak_rss_mb"]))
            assert job["peak_rss_mb"] - idle <= 128, (path.name, job["peak_rss_mb"], idle)
            assert took < 5, (path.name, took)
    hwm_after = proc_kb(pid, "VmHWM") / 1024
    print(f"\nworker idle VmRSS {idle:.0f} MB, VmHWM {hwm_before:.0f} -> {hwm_after:.0f} MB")
    for name, size, took, peak in report:
        print(f"  {name:16} {size:>10} B  {took:5.2f} s  analysis peak {peak:.0f} MB (+{peak - idle:.0f})")
    assert hwm_after - idle <= 128 and proc_kb(pid, "VmRSS") / 1024 - idle < 64
    assert worker_pids(srv) == [pid]  # the same worker throughout: nothing killed it


def test_memory_bomb_is_out_of_memory_for_that_job_alone(tmp_path, tower):
    """A valid 340 KB LAZ that decodes to 50M identical points under HBIM_JOB_MEMORY_MB=1000.
    Streamed into the voxel grid (the default) it is one cell: refused at once as too_few_points
    with little memory. With voxel_size 0 every point is kept (600 MB of float32 before the
    analysis, and as much again while its blocks are joined): that job fails as out_of_memory, a
    normal job on the other worker succeeds, no worker dies. (The default cap, 8192 MB, runs every
    other service test.) At a cap of 1200 it ran out only in the gross-outlier filter's int64 count
    per point; without that count it fits, and fails as not_a_tower."""
    bomb = hf.laz_bomb(tmp_path)
    s = Server(tmp_path / "mem", {"HBIM_WORKERS": "2", "HBIM_JOB_MEMORY_MB": "1000"}).start()
    try:
        pids = worker_pids(s, expect=2)
        with s.client() as c:
            gridded = wait(c, submit(c, bomb, {}).json()["id"], timeout=120)
            b = submit(c, bomb, {"voxel_size": 0}).json()
            ok = submit(c, tower, PARAMS).json()
            bj, oj = wait(c, b["id"], timeout=120), wait(c, ok["id"], timeout=120)
        assert gridded["status"] == "failed" and gridded["error"]["code"] == "too_few_points", gridded
        assert gridded["peak_rss_mb"] < 600, gridded  # the grid's memory, not the file's 50M points
        assert bj["status"] == "failed" and bj["error"]["code"] == "out_of_memory", bj
        assert "HBIM_JOB_MEMORY_MB = 1000" in bj["error"]["message"] and bj["attempts"] == 1
        assert oj["status"] == "succeeded", oj
        assert worker_pids(s, expect=2) == pids
        print(
            f"\nbomb: {bomb.stat().st_size} B; gridded: too_few_points at {gridded['peak_rss_mb']} MB resident; "
            f"voxel_size 0: out_of_memory at {bj['peak_rss_mb']} MB; normal job peak {oj['peak_rss_mb']} MB"
        )
    finally:
        s.stop()


# --- 2. workers cannot outlive or double-run -----------------------------------------------
def test_kill_9_of_the_server_leaves_no_worker_and_a_restart_retries(tmp_path, slow_tower):
    s = Server(tmp_path / "k9", {"HBIM_WORKERS": "2"}).start()
    try:
        with s.client() as c:
            job = submit(c, slow_tower, SLOW_PARAMS).json()
        workers = worker_pids(s, expect=2)
        _wait_until(lambda: any(children(w) for w in workers), 60)
        analysis = [p for w in workers for p in children(w)]
        os.kill(s.proc.pid, signal.SIGKILL)  # the server alone, not its process group
        s.proc.wait()
        t0 = time.time()
        while time.time() < t0 + 5 and any(alive(p) for p in workers + analysis):
            time.sleep(0.01)
        left = [p for p in workers + analysis if alive(p)]
        print(
            f"\nkill -9 of the server: its {len(workers)} workers and {len(analysis)} analysis process(es) gone "
            f"{(time.time() - t0) * 1000:.0f} ms after it"
        )
        assert not left, f"processes outlived the server: {left}"
    finally:
        s.stop(signal.SIGKILL)
    s2 = Server(tmp_path / "k9", {"HBIM_WORKERS": "2"})
    s2.port, s2.url = s.port, s.url
    s2.start()
    try:
        with s2.client() as c:
            done = wait(c, job["id"], timeout=180)
        assert done["status"] == "succeeded" and done["attempts"] == 2, done
    finally:
        s2.stop()


def test_a_restarted_server_kills_orphan_workers(tmp_path):
    """A worker whose server is gone (planted: a process with a pid file naming a dead
    supervisor) is killed by the next server at start, and logged."""
    data = tmp_path / "orphans"
    (data / "run").mkdir(parents=True)
    gone = subprocess.Popen(["true"])
    gone.wait()
    orphan = subprocess.Popen([str(BIN / "python"), "-c", "import time; time.sleep(120)"], start_new_session=True)
    start = int(Path(f"/proc/{orphan.pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
    (data / "run" / f"worker-{socket.gethostname()}-{orphan.pid}.json").write_text(
        json.dumps({"pid": orphan.pid, "start": start, "supervisor": [gone.pid, 12345], "host": socket.gethostname()})
    )
    s = Server(data, {"HBIM_WORKERS": "1"}).start()
    try:
        assert orphan.wait(timeout=10) == -signal.SIGKILL
        assert f"killing orphan worker pid {orphan.pid}" in s.log.read_text()
    finally:
        s.stop()
        if orphan.poll() is None:
            orphan.kill()


def test_a_frozen_worker_is_fenced(tmp_path, slow_tower):
    """Two workers, a 1 s lease. A slow job runs to the end with one attempt (the heartbeat
    is not starved by the analysis). Then worker A is frozen (SIGSTOP) mid-job: the job is
    retried by B; A's analysis finishes meanwhile; resumed, A tries to write its result and
    the store refuses (A logs "result fenced"); the job ends as B's run, its files B's."""
    s = Server(tmp_path / "fence", {"HBIM_WORKERS": "2", "HBIM_LEASE_S": "1"}).start()
    st = Store(f"sqlite:///{(s.data_dir / 'jobs.db').resolve()}")
    try:
        with s.client() as c:
            first = wait(c, submit(c, slow_tower, SLOW_PARAMS).json()["id"], timeout=180)
            assert first["status"] == "succeeded" and first["attempts"] == 1, first
            # the probe: a 15 MB line with a 1 s lease ran twice at once; now refused, once
            line = wait(c, submit(c, hf.long_line(tmp_path, 15), {}).json()["id"])
            assert line["error"]["code"] == "corrupt_file" and line["attempts"] == 1, line
            job = submit(c, slow_tower, SLOW_PARAMS).json()
            _wait_for(c, job["id"], lambda j: j["status"] == "running" and j["progress"] > 0.06)
            a = _worker_of(st, job["id"])
            child = children(a)
            os.kill(a, signal.SIGSTOP)
            try:
                _wait_for(
                    c, job["id"], lambda j: j["status"] == "running" and _worker_of(st, job["id"]) not in (a, None)
                )
                b = _worker_of(st, job["id"])
                _wait_until(lambda: all(not alive(p) for p in child), 120)  # A's analysis has ended
            finally:
                os.kill(a, signal.SIGCONT)
            _wait_until(lambda: f"job {job['id']}: result fenced: lease generation 1" in s.log.read_text(), 30)
            done = wait(c, job["id"], timeout=180)
            assert done["status"] == "succeeded" and done["attempts"] == 2, done
            row = st.get(job["id"])
            assert row.worker.pid == b and row.lease_gen == 3  # claim A 1, requeue 2, claim B 3
            assert c.get(f"/v1/jobs/{job['id']}/artifacts/report.json").status_code == 200
        folders = sorted(p.name for p in (s.data_dir / "jobs" / job["id"]).iterdir())
        assert folders == ["3"], folders  # A removed its generation's folder; B's is the live one
        assert alive(a)  # A goes on serving
    finally:
        s.stop()


def _worker_of(st: Store, job_id: str) -> int | None:
    """The pid of the worker holding ``job_id`` (the store knows; the API does not say)."""
    job = st.get(job_id)
    return job.worker.pid if job and job.status == "running" and job.worker else None


def _wait_for(c: httpx.Client, job_id: str, cond, timeout: float = 120.0) -> dict:
    end = time.time() + timeout
    while time.time() < end:
        j = c.get(f"/v1/jobs/{job_id}").json()
        if cond(j):
            return j
        if j["status"] in ("succeeded", "failed", "cancelled"):
            raise AssertionError(f"job ended before the condition: {j}")
        time.sleep(0.05)
    raise TimeoutError(job_id)


def _wait_until(cond, timeout: float) -> None:
    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return
        time.sleep(0.1)
    raise TimeoutError("condition not met")


# --- 3. uploads are complete or rejected ---------------------------------------------------
def test_uploads_complete_or_rejected(srv):
    b = "XbOuNdArY"
    params = part(b, "params", b"{}")
    file_part = part(b, "file", b"1 2 3\n4 5 6\n7 8 9\n" * 100, "c.xyz")
    good = params + file_part + f"--{b}--\r\n".encode()
    cases = {
        "no closing boundary": params + file_part,
        "cut in the file, no params": part(b, "file", b"1 2 3\n" * 50, "c.xyz")[:-40],
        "unknown field": part(b, "colour", b"red") + good,
        "two params": params + good,
    }
    for name, body in cases.items():
        resp = raw_http(srv.port, multipart_head(srv.port, b, len(body)), body)
        assert resp.startswith(b"HTTP/1.1 400"), (name, resp[:300])
        assert b"application/problem+json" in resp, name
        assert nothing_left(srv), name
    # Content-Length larger than what is sent, then the client stops sending
    raw_http(srv.port, multipart_head(srv.port, b, len(good) + 1000), good, close_write=True)
    # Content-Length smaller than the body: the body ends early (no closing boundary)
    resp = raw_http(srv.port, multipart_head(srv.port, b, len(good) - 10), good)
    assert resp.startswith(b"HTTP/1.1 400") and b"closing boundary" in resp, resp[:300]
    time.sleep(0.5)
    assert nothing_left(srv)
    resp = raw_http(srv.port, multipart_head(srv.port, b, len(good)), good)
    assert resp.startswith(b"HTTP/1.1 202"), resp[:300]
    job_id = json.loads(resp.split(b"\r\n\r\n", 1)[1])["id"]
    # renamed from .part; "server" names the API process that received it (the sweep's orphan test)
    assert sorted(p.name for p in (srv.data_dir / "uploads" / job_id).iterdir()) == ["input", "server"]
    assert nothing_left(srv)


def test_thousands_of_form_fields_do_not_grow_the_api(srv):
    """3000 extra 64 KB fields, chunked: refused at the first, the API's RSS stays flat."""
    api = srv.proc.pid
    rss0 = proc_kb(api, "VmRSS")
    b = "FiElDs"
    with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
        s.sendall(multipart_head(srv.port, b, None))
        status = b""
        try:
            for i in range(3000):
                body = part(b, "params" if i == 0 else f"f{i}", b"x" * 65000)
                s.sendall(f"{len(body):x}\r\n".encode() + body + b"\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass
        try:
            status = s.recv(200)
        except (socket.timeout, ConnectionResetError):
            pass
    assert status.startswith(b"HTTP/1.1 400"), status
    rss1 = proc_kb(api, "VmRSS")
    print(f"\nAPI VmRSS {rss0 / 1024:.0f} -> {rss1 / 1024:.0f} MB after 3000 x 64 KB fields")
    assert (rss1 - rss0) / 1024 < 16 and nothing_left(srv)


# --- 4. every parameter finite and sane ----------------------------------------------------
BAD_PARAMS = [
    ('{"segment_bounds": [0, Infinity]}', 400, "Infinity"),
    ('{"segment_bounds": [NaN, 1]}', 400, "NaN"),
    ('{"segment_bounds": [-Infinity, 1]}', 400, "Infinity"),
    ('{"segment_bounds": [0, 1e308]}', 400, "larger than 1e+15"),
    ('{"segment_bounds": [0, 1e999]}', 400, "larger than 1e+15"),
    ('{"voxel_size": 1e-400}', 200, None),  # underflows to 0.0: a valid voxel size (off)
    ('{"n_sides": ' + "9" * 5000 + "}", 400, "5000 digits"),
    ('{"p": ' + "[" * 5000 + "]" * 5000 + "}", 400, "nests 5001 levels"),
    ('{"a": "\\ud800"}', 422, "params.a"),
    ("[1, 2]", 400, "JSON object"),
    ('"auto"', 400, "JSON object"),
    ("{", 400, "not valid JSON"),
    ('{"n_sides": 8.5}', 422, "params.n_sides"),
    ('{"n_sides": true}', 422, "params.n_sides"),
    ('{"segment_bounds": [1, "x"]}', 422, "params.segment_bounds"),
    ('{"crs": "EPSG:' + "1" * 100 + '"}', 422, "params.crs"),
]


@pytest.mark.parametrize("raw,status,words", BAD_PARAMS)
def test_params_are_finite_and_bounded_at_the_edge(srv, tmp_path, raw, status, words):
    p = tmp_path / "p.xyz"
    p.write_bytes(b"1 2 3\n")
    with srv.client() as c, open(p, "rb") as fh:
        r = c.post("/v1/jobs", files={"file": ("p.xyz", fh)}, data={"params": raw})
    if status == 200:
        assert r.status_code == 202, r.text
        return
    assert r.status_code == status and r.json()["code"] == "bad_params", (raw[:60], r.status_code, r.text[:300])
    assert words in r.json()["detail"], r.json()["detail"]


def test_no_json_gives_a_500(tmp_path):
    """Any JSON value (hypothesis) given as params: 400/422 or accepted, never anything else."""

    scalars = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20)
    values = st.recursive(
        scalars,
        lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
        max_leaves=20,
    )
    keys = st.sampled_from(["n_sides", "segment_bounds", "seed", "voxel_size", "crs", "reference_radius", "x"])

    @settings(max_examples=300, deadline=None, derandomize=True)
    @given(st.dictionaries(keys, values, max_size=4) | values)
    def check(v):
        text = json.dumps(v, allow_nan=True)
        try:
            validate_params(text)
        except Problem as exc:
            assert exc.status in (400, 422) and exc.code == "bad_params" and exc.detail

    check()


# --- 5. nothing left behind ----------------------------------------------------------------
def test_start_up_sweep_removes_orphans_and_keeps_live_jobs(tmp_path, tower):
    data = tmp_path / "sweep"
    s = Server(data, {"HBIM_WORKERS": "1"}).start()
    try:
        with s.client() as c:
            job = wait(c, submit(c, tower, PARAMS).json()["id"])
    finally:
        s.stop()
    live, old = job["id"], time.time() - 3600
    planted = {
        "uploads/" + "a" * 32 + "/input.part": True,  # server died mid-upload
        "uploads/" + "b" * 32 + "/input": True,  # server died before the job row
        "jobs/" + "c" * 32 + "/1/report.json": True,  # a worker wrote after the job's deletion
        f"jobs/{live}/7/model.ifc": True,  # a dead run of a live job
        f"jobs/{live}.tmp-4242/report.json": True,  # the old layout's temp folder
        "uploads/" + "d" * 32 + "/input.part": False,  # fresh: an upload in progress elsewhere
    }
    for rel, stale in planted.items():
        p = data / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
        if stale:  # the file and its folders, up to the job's: nothing written for an hour
            for q in [p, *p.relative_to(data).parents][:-2]:
                os.utime(data / q if not q.is_absolute() else q, (old, old))
    st = Store(f"sqlite:///{(data / 'jobs.db').resolve()}")
    legacy = st.get(live)
    legacy.id, legacy.lease_gen, legacy.artifacts = "e" * 32, 0, ["report.json"]
    st.create(legacy)  # a job that succeeded before runs had generations: its files in jobs/<id>/
    with st.db.tx() as cur:
        cur.execute("UPDATE jobs SET status = 'succeeded', lease_gen = 0 WHERE id = ?", (legacy.id,))
    (data / "jobs" / legacy.id).mkdir()
    (data / "jobs" / legacy.id / "report.json").write_text("{}")
    os.utime(data / "jobs" / legacy.id, (old, old))
    s2 = Server(data, {"HBIM_WORKERS": "1"})
    s2.port, s2.url = s.port, s.url
    s2.start()
    try:
        top = {rel.split("/")[0] + "/" + rel.split("/")[1] for rel in planted}
        _wait_until(lambda: "sweep: removed 5" in s2.log.read_text(), 20)
        gone = {rel for rel in planted if not (data / rel).exists()}
        assert gone == {rel for rel, stale in planted.items() if stale}, gone
        assert top  # the planted folders were real
        with s2.client() as c:
            assert c.get(f"/v1/jobs/{live}/artifacts/report.json").status_code == 200
            assert c.get(f"/v1/jobs/{legacy.id}/artifacts/report.json").text == "{}"
            assert (data / "uploads" / live / "input").exists()
        assert "sweep: removed uploads/" + "a" * 32 in s2.log.read_text()
    finally:
        s2.stop()


# --- 6. HTTP details -----------------------------------------------------------------------
def test_conditional_and_range_requests(srv, tower):
    with srv.client() as c:
        job = wait(c, submit(c, tower, PARAMS).json()["id"])
        url = f"/v1/jobs/{job['id']}/artifacts/report.json"
        full = c.get(url)
        etag, size = full.headers["etag"], len(full.content)
        assert full.headers["cache-control"] == "private, max-age=86400, immutable"
        assert full.headers["x-content-type-options"] == "nosniff"
        for inm in ("*", etag, f"W/{etag}", f'"nope", W/{etag}', f'W/"x",{etag}'):
            r = c.get(url, headers={"If-None-Match": inm})
            assert r.status_code == 304 and r.headers["etag"] == etag and not r.content, inm
        assert c.get(url, headers={"If-None-Match": '"other", W/"other"'}).status_code == 200
        for bad in ("bytes=abc", "items=0-1", "bytes=5-2", "bytes=", "bytes=1-2-3", "bytes=--1"):
            r = c.get(url, headers={"Range": bad})
            assert r.status_code == 200 and r.content == full.content, (bad, r.status_code)
        r = c.get(url, headers={"Range": f"bytes={size}-"})
        assert r.status_code == 416 and r.headers["content-type"] == "application/problem+json"
        assert r.headers["content-range"] == f"bytes */{size}" and r.json()["code"] == "range_not_satisfiable"
        r = c.get(url, headers={"Range": "bytes=-99999999"})  # a suffix longer than the file: all of it
        assert r.status_code == 206 and r.content == full.content
        r = c.get(url, headers={"Range": "bytes=10-19"})
        assert r.status_code == 206 and r.content == full.content[10:20]
        r = c.get(url, headers={"Range": "bytes=10-19", "If-Range": '"stale"'})
        assert r.status_code == 200 and r.content == full.content


def test_security_headers_docs_redirects_and_queries(srv):
    with srv.client() as c:
        r = c.get("/docs")
        csp = r.headers["content-security-policy"]
        assert r.status_code == 200 and "'sha256-" in csp and "default-src 'none'" in csp, csp
        assert "'unsafe-inline'" not in csp and r.headers["x-content-type-options"] == "nosniff"
        api = c.get("/v1/jobs")
        assert (
            api.headers["cache-control"] == "no-store"
            and "default-src 'none'" in api.headers["content-security-policy"]
        )
        r = c.get("/v1/jobs/", headers={"Host": "evil.example"})
        assert r.status_code == 404 and "location" not in r.headers  # no redirect built from the Host header
        r = c.get("/v1/jobs", params={"limt": 5})
        assert r.status_code == 400 and "limt" in r.json()["detail"]
        assert c.get("/metrics").status_code == 200
    with srv.client(None) as anon:
        assert anon.get("/metrics").status_code == 401  # key-protected by default
        assert anon.get("/openapi.json").status_code == 200  # docs public by default


def test_open_mode_is_loopback_only_in_the_app(tmp_path):
    s = Server(tmp_path / "open", {"HBIM_WORKERS": "1"}, keys=False).start()
    try:
        with httpx.Client(base_url=s.url, timeout=10) as c:
            assert c.get("/v1/jobs").status_code == 200
            for host in (f"localhost:{s.port}", f"[::1]:{s.port}", "127.0.0.1"):
                assert c.get("/v1/jobs", headers={"Host": host}).status_code == 200, host
            for host in ("evil.example", f"evil.example:{s.port}", "127.0.0.1.nip.io", "localhost.evil.example"):
                r = c.get("/v1/jobs", headers={"Host": host})
                assert r.status_code == 403 and r.json()["code"] == "forbidden_host", host
            r = c.post("/v1/jobs", headers={"Origin": "https://evil.example"}, files={"file": ("x", b"1 2 3\n")})
            assert r.status_code == 403 and "HBIM_CORS_ORIGINS" in r.json()["detail"]
            r = c.post("/v1/jobs", headers={"Origin": f"http://127.0.0.1:{s.port}"}, files={"file": ("x", b"1 2 3\n")})
            assert r.status_code == 202, r.text
            assert (
                "access-control-allow-origin"
                not in c.get("/v1/health", headers={"Origin": f"http://localhost:{s.port}"}).headers
            )
    finally:
        s.stop()
    res = subprocess.run(
        [str(BIN / "hbim-symmetry"), "serve", "--host", "0.0.0.0", "--data-dir", str(tmp_path / "o2")],
        env={k: v for k, v in os.environ.items() if k != "HBIM_API_KEYS"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode != 0 and "refusing to serve without HBIM_API_KEYS on 0.0.0.0" in res.stderr

    with pytest.raises(SettingsError, match="bind to 127.0.0.1"):
        create_app(Settings(DATA_DIR=tmp_path / "o3", HOST="0.0.0.0"))


def test_cors_when_configured(tmp_path):
    s = Server(tmp_path / "cors", {"HBIM_WORKERS": "1", "HBIM_CORS_ORIGINS": "https://app.example"}).start()
    try:
        with s.client() as c:
            pre = c.options(
                "/v1/jobs",
                headers={
                    "Origin": "https://app.example",
                    "Access-Control-Request-Method": "POST",
                    "Access-Control-Request-Headers": "authorization",
                },
            )
            assert pre.status_code == 200 and pre.headers["access-control-allow-origin"] == "https://app.example"
            r = c.get("/v1/jobs", headers={"Origin": "https://app.example"})
            assert r.headers["access-control-allow-origin"] == "https://app.example"
            assert "Location" in r.headers["access-control-expose-headers"]
            other = c.options(
                "/v1/jobs", headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"}
            )
            assert "access-control-allow-origin" not in other.headers
    finally:
        s.stop()


@pytest.mark.parametrize(
    "keys,words",
    [
        ("alice", "HBIM_API_KEYS item 1 ('alice') is not name:secret"),
        ("alice:s1,:s2", "HBIM_API_KEYS item 2"),
        ("alice:same,bob:same", "gives the names 'alice' and 'bob' the same secret"),
    ],
)
def test_bad_api_keys_stop_the_server_at_start(tmp_path, keys, words):
    res = subprocess.run(
        [str(BIN / "hbim-symmetry"), "serve", "--data-dir", str(tmp_path / "k")],
        env={**os.environ, "HBIM_API_KEYS": keys},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1 and words in res.stderr and "Traceback" not in res.stderr, res.stderr[-500:]


def test_keys_are_compared_on_utf8_bytes(tmp_path):
    s = Server(
        tmp_path / "utf8",
        {"HBIM_WORKERS": "1", "HBIM_API_KEYS": "zoe:clé-ü-秘密", "HBIM_PUBLIC_DOCS": "false"},
        keys=False,
    ).start()
    try:
        with httpx.Client(base_url=s.url, timeout=10) as c:
            ok = {"Authorization": "Bearer clé-ü-秘密".encode()}
            assert c.get("/v1/jobs", headers=ok).status_code == 200
            assert (
                c.get(
                    "/v1/jobs", headers={"Authorization": "Bearer clé-ü-秘密".encode("latin-1", "replace")}
                ).status_code
                == 401
            )
            assert c.get("/docs").status_code == 401 and c.get("/openapi.json").status_code == 401
            assert c.get("/openapi.json", headers=ok).status_code == 200
    finally:
        s.stop()


# --- 7. rate and concurrency limits per key, disk space ------------------------------------
def test_limits_per_key_answer_429_with_retry_after(tmp_path, slow_tower, tower):
    s = Server(
        tmp_path / "limits",
        {
            "HBIM_WORKERS": "1",
            "HBIM_MAX_ACTIVE_JOBS_PER_KEY": "2",
            "HBIM_MAX_UPLOADS_PER_KEY": "1",
            "HBIM_REQUESTS_PER_MINUTE_PER_KEY": "300",
        },
    ).start()
    try:
        with s.client("alice") as a, s.client("bob") as b:
            ids = [submit(a, slow_tower, SLOW_PARAMS).json()["id"] for _ in range(2)]
            r = submit(a, tower, PARAMS)
            assert r.status_code == 429 and r.json()["code"] == "too_many_jobs" and int(r.headers["retry-after"]) > 0
            assert submit(b, tower, PARAMS).status_code == 202  # another key is not affected
            assert a.delete(f"/v1/jobs/{ids[1]}").status_code == 204
            assert submit(a, tower, PARAMS).status_code == 202  # one slot free again
            # an upload in flight (headers and half a body sent, then held) takes the key's one slot
            bnd = "HoLd"
            body = (
                part(bnd, "params", b"{}") + part(bnd, "file", b"1 2 3\n" * 1000, "c.xyz") + f"--{bnd}--\r\n".encode()
            )
            with socket.create_connection(("127.0.0.1", s.port), timeout=10) as held:
                held.sendall(
                    multipart_head(s.port, bnd, len(body)).replace(KEYS["alice"].encode(), KEYS["bob"].encode())
                    + body[:100]
                )
                time.sleep(0.3)
                r = submit(b, tower, PARAMS)
                assert (
                    r.status_code == 429 and r.json()["code"] == "too_many_uploads" and r.headers["retry-after"] == "5"
                )
                held.sendall(body[100:])
                assert held.recv(20).startswith(b"HTTP/1.1 202")
            codes = [a.get("/v1/jobs").status_code for _ in range(60)]
            assert 429 in codes and codes[0] == 200, codes
            r = a.get("/v1/jobs")
            assert r.status_code == 429 and r.json()["code"] == "rate_limited" and int(r.headers["retry-after"]) >= 1
            assert b.get("/v1/jobs").status_code == 200
    finally:
        s.stop()


def test_nearly_full_disk_is_507_and_leaves_nothing(tmp_path, tower):
    s = Server(tmp_path / "disk", {"HBIM_WORKERS": "1", "HBIM_MIN_FREE_DISK_MB": str(10**9)}).start()
    try:
        with s.client() as c:
            r = submit(c, tower, PARAMS)
            assert (
                r.status_code == 507 and r.json()["code"] == "insufficient_storage" and "MB free" in r.json()["detail"]
            )
        assert nothing_left(s)
    finally:
        s.stop()


def test_idle_uploads_and_event_streams_are_bounded(tmp_path, tower):
    s = Server(
        tmp_path / "idle", {"HBIM_WORKERS": "1", "HBIM_UPLOAD_IDLE_S": "1", "HBIM_MAX_EVENT_STREAMS_PER_KEY": "2"}
    ).start()
    try:
        b = "IdLe"
        body = part(b, "params", b"{}") + part(b, "file", b"1 2 3\n" * 100, "c.xyz") + f"--{b}--\r\n".encode()
        t0 = time.time()
        resp = raw_http(s.port, multipart_head(s.port, b, len(body)), body[:150])  # then silence
        assert resp.startswith(b"HTTP/1.1 408") and b"upload_timeout" in resp, resp[:300]
        assert time.time() - t0 < 5 and nothing_left(s)
        with s.client() as c:
            job = submit(c, tower, PARAMS).json()
            url = f"{s.url}/v1/jobs/{job['id']}/events"
            headers = {"Authorization": f"Bearer {KEYS['alice']}"}
            with (
                httpx.stream("GET", url, headers=headers, timeout=30) as one,
                httpx.stream("GET", url, headers=headers, timeout=30) as two,
            ):
                assert one.status_code == two.status_code == 200
                third = c.get(f"/v1/jobs/{job['id']}/events")
                assert third.status_code == 429 and third.json()["code"] == "too_many_streams"
            wait(c, job["id"])
            time.sleep(0.5)  # the two streams' slots come back when they close
            assert c.get(f"/v1/jobs/{job['id']}/events").status_code == 200
    finally:
        s.stop()


def test_bad_uploads_are_refused_after_their_first_kilobytes(srv):
    """An unsupported file or bad params are answered while the body still streams: the
    server does not wait for (or store) the other 50 MB the Content-Length announces."""
    b = "EaRlY"
    for first, expect in (
        (
            part(b, "params", b"{}")
            + f'--{b}\r\nContent-Disposition: form-data; name="file"; filename="r.las"\r\n\r\n'.encode()
            + os.urandom(8192),
            b"unsupported_format",
        ),
        (
            part(b, "params", b'{"n_sides": 99}')
            + f'--{b}\r\nContent-Disposition: form-data; name="file"; filename="c.xyz"\r\n\r\n'.encode()
            + b"1 2 3\n" * 2000,
            b"bad_params",
        ),
    ):
        t0 = time.perf_counter()
        with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
            s.sendall(multipart_head(srv.port, b, 50_000_000) + first)
            resp = read_response(s)
        assert expect in resp and time.perf_counter() - t0 < 2, resp[:300]
        assert nothing_left(srv)
