"""The HTTP service against a real uvicorn server over loopback, with the embedded store and
workers and, the same tests, with Celery (Redis broker) and PostgreSQL."""

from __future__ import annotations

import hashlib
import json
import re
import signal
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path

import ifcopenshell
import numpy as np
import psutil
import pytest
from service_helpers import CeleryWorker, Server, celery_env, postgres_database, submit, wait

from analysis.simulate import synthetic as sy
from analysis.simulate.truth import truth as truth_of
from service.params import job_params
from service.store import Store

# no PDF: these tests read the job's state, report and models; the print is tested where it is
# read (test_datasheet, test_comparison_routes), and cost 2 s of a core per job here
PARAMS = {"n_sides": 6, "segment_bounds": [120.0, 126.0, 131.0], "sensor": "ALS", "datasheet_pdf": "off"}
RFC3339 = re.compile(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3}Z")


@pytest.fixture(scope="session")
def tower_file(tmp_path_factory) -> Path:
    spec, _ = sy.preset("hexagon")
    syn = sy.generate(spec, sy.Sampling.als(density=250.0))
    return sy.write_cloud(syn.points, tmp_path_factory.mktemp("cloud") / "hexagon.laz")


@pytest.fixture(scope="module", params=["local", "celery"])
def server(request, tmp_path_factory):
    data = tmp_path_factory.mktemp(f"srv-{request.param}")
    cleanup = []
    env = {}
    if request.param == "celery":
        url, drop = postgres_database()
        cleanup.append(drop)
        env = {"HBIM_QUEUE": "celery", "HBIM_DATABASE_URL": url, **celery_env(), "HBIM_DATA_DIR": str(data)}
    srv = Server(data, env).start()
    worker = None
    if request.param == "celery":
        worker = CeleryWorker({**srv.env, "HBIM_DATA_DIR": str(data)}, data / "celery.log").start()
    srv.mode = request.param
    srv.worker = worker
    yield srv
    if worker:
        worker.stop()
    srv.stop()
    for c in cleanup:
        c()


def test_upload_analyse_download(server, tower_file, tmp_path):
    with server.client() as c:
        r = submit(c, tower_file, PARAMS)
        assert r.status_code == 202, r.text
        job = r.json()
        assert job["status"] == "queued" and r.headers["location"] == f"/v1/jobs/{job['id']}"
        assert job["input_sha256"] == hashlib.sha256(tower_file.read_bytes()).hexdigest()
        assert job["input_format"] == "las" and job["input_size"] == tower_file.stat().st_size
        done = wait(c, job["id"])
        assert done["status"] == "succeeded", done
        assert done["progress"] == 1.0 and done["finished_at"] >= done["started_at"] >= done["created_at"]
        assert all(RFC3339.fullmatch(done[k]) for k in ("created_at", "started_at", "finished_at")), done
        assert done["params"] == {**job_params({}), **PARAMS} and done["warnings"] == []
        arts = c.get(f"/v1/jobs/{job['id']}/artifacts").json()["items"]
        names = {a["name"]: a for a in arts}
        assert {"report.json", "model.ifc", "scene.usda", "scene.usdz"} <= set(names)
        assert names["model.ifc"]["media_type"] == "application/x-step"
        rep = c.get(f"/v1/jobs/{job['id']}/artifacts/report.json")
        assert rep.status_code == 200 and rep.headers["content-type"].startswith("application/json")
        assert "attachment" in rep.headers["content-disposition"] and rep.headers.get("etag")
        sheet = c.get(f"/v1/jobs/{job['id']}/artifacts/datasheet.html")  # a page: shown, with its own CSP
        assert sheet.headers["content-disposition"].startswith("inline")
        assert "style-src 'unsafe-inline'" in sheet.headers["content-security-policy"]
        assert "script-src" not in sheet.headers["content-security-policy"]
        viewer_file = c.get(f"/v1/jobs/{job['id']}/artifacts/viewer.html")  # its script runs from a file only
        assert viewer_file.headers["content-disposition"].startswith("attachment")
        assert viewer_file.headers["content-security-policy"].startswith("default-src 'none'")
        report = rep.json()
        assert report["n_sides"] == 6 and len(report["segments"]) == 2
        truth = truth_of(sy.generate(sy.preset("hexagon")[0], sy.Sampling.als(density=250.0)))
        assert abs(report["cardinal_angle_deg"] - truth["cardinal_angle_deg"]) < 0.05
        ifc = c.get(f"/v1/jobs/{job['id']}/artifacts/model.ifc")
        (tmp_path / "model.ifc").write_bytes(ifc.content)
        f = ifcopenshell.open(str(tmp_path / "model.ifc"))
        assert len(f.by_type("IfcWall")) == 12
        etag = rep.headers["etag"]
        assert c.get(f"/v1/jobs/{job['id']}/artifacts/report.json", headers={"If-None-Match": etag}).status_code == 304
        part = c.get(f"/v1/jobs/{job['id']}/artifacts/scene.usdz", headers={"Range": "bytes=0-99"})
        assert part.status_code == 206 and len(part.content) == 100
        listing = c.get("/v1/jobs", params={"limit": 5}).json()
        assert listing["total"] >= 1 and any(j["id"] == job["id"] for j in listing["items"])
        ev = c.get(f"/v1/jobs/{job['id']}/events")
        assert ev.headers["content-type"].startswith("text/event-stream") and '"succeeded"' in ev.text
        metrics = c.get("/metrics").text
        assert 'hbim_jobs{status="succeeded"}' in metrics and "hbim_queue_depth" in metrics
        assert c.delete(f"/v1/jobs/{job['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{job['id']}").status_code == 404


@pytest.fixture(scope="session")
def partial_wall_file(tmp_path_factory) -> Path:
    """The hexagon with its east wall's lowest segment unseen over 80 % of its height and the
    middle 81 % of its width (65 % of its area): a wall_partial warning. (70 % of the height
    hid 56 % of the area; spec 20 counts a cell with one inlier as covered, and the rim cells
    of the hidden part made that 0.51 once the sliver cells' inliers were kept.)"""
    spec, _ = sy.preset("hexagon")
    p = sy.generate(spec, sy.Sampling.als(density=250.0)).points
    az = np.degrees(np.arctan2(p[:, 1] - spec.origin[1], p[:, 0] - spec.origin[0]))
    z0, z1 = spec.bounds[0], spec.bounds[1]
    hidden = (np.abs(az) < 25) & (p[:, 2] > z0) & (p[:, 2] < z0 + 0.8 * (z1 - z0))
    return sy.write_cloud(p[~hidden], tmp_path_factory.mktemp("partial") / "partial.laz")


def test_the_reports_warnings_are_in_the_job_status(server, partial_wall_file):
    """Issue 5 point 7: a client sees the report's warnings without downloading it."""
    with server.client() as c:
        job = wait(c, submit(c, partial_wall_file, PARAMS).json()["id"])
        assert job["status"] == "succeeded", job
        report = c.get(f"/v1/jobs/{job['id']}/artifacts/report.json").json()
        assert report["warnings"] and job["warnings"] == report["warnings"]
        assert {(w["code"], w["segment"]) for w in job["warnings"]} == {("wall_partial", 1)}
        assert any(j["id"] == job["id"] and j["warnings"] == job["warnings"] for j in c.get("/v1/jobs").json()["items"])


def test_keys_isolate_jobs(server, tower_file):
    with server.client("alice") as a, server.client("bob") as b, server.client(None) as anon:
        job = submit(a, tower_file, PARAMS).json()
        assert b.get(f"/v1/jobs/{job['id']}").status_code == 404
        assert b.get(f"/v1/jobs/{job['id']}/artifacts").status_code == 404
        assert b.get(f"/v1/jobs/{job['id']}/artifacts/report.json").status_code == 404
        assert b.delete(f"/v1/jobs/{job['id']}").status_code == 404
        assert all(j["id"] != job["id"] for j in b.get("/v1/jobs").json()["items"])
        r = anon.get(f"/v1/jobs/{job['id']}")
        assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
        assert r.headers["www-authenticate"] == "Bearer"
        assert anon.get("/v1/jobs", headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert submit(anon, tower_file, PARAMS).status_code == 401
        assert wait(a, job["id"])["status"] == "succeeded"


def _write(tmp: Path, name: str, data: bytes) -> Path:
    p = tmp / name
    p.write_bytes(data)
    return p


def test_bad_input_never_wedges_the_service(server, tmp_path):
    rng = np.random.default_rng(0)
    flat = np.column_stack([rng.uniform(0, 10, (3000, 2)), np.zeros(3000)])
    ply_head = (
        b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n"
        b"property double x\nproperty double y\nproperty double z\nend_header\n"
    )
    cases = {
        "empty": (_write(tmp_path, "empty.las", b""), {}, (422, "empty_cloud")),
        "random": (_write(tmp_path, "random.las", rng.bytes(10000)), {}, (415, "unsupported_format")),
        "truncated-ply": (_write(tmp_path, "t.ply", ply_head % 1000 + b"\0" * 800), {}, "corrupt_file"),
        "huge-ply": (_write(tmp_path, "h.ply", ply_head % 10**12 + b"\0" * 240), {}, "corrupt_file"),
        "nan": (_write(tmp_path, "nan.xyz", b"nan nan nan\n" * 500), {}, "empty_cloud"),
        "plane": (
            _write(tmp_path, "plane.xyz", "\n".join(" ".join(map(str, p)) for p in flat).encode()),
            {},
            "not_a_tower",
        ),
        "bad-json": (_write(tmp_path, "p.xyz", b"1 2 3\n"), "{not json", (400, "bad_params")),
        "bad-n": (_write(tmp_path, "p2.xyz", b"1 2 3\n"), {"n_sides": 99}, (422, "bad_params")),
        "bad-key": (_write(tmp_path, "p3.xyz", b"1 2 3\n"), {"colour": "red"}, (422, "bad_params")),
        "bad-bounds": (_write(tmp_path, "p4.xyz", b"1 2 3\n"), {"segment_bounds": [5, 4]}, (422, "bad_params")),
        "bad-shift": (_write(tmp_path, "p5.xyz", b"1 2 3\n"), {"n_sides": 6, "cardinal_shift": 7}, (422, "bad_params")),
        "too-large": (_write(tmp_path, "big.las", b"LASF" + b"\0" * (21 * 1024 * 1024)), {}, (413, "too_large")),
    }
    jobs = {}
    with server.client() as c:
        for name, (path, params, expect) in cases.items():
            with open(path, "rb") as fh:
                data = {"params": params if isinstance(params, str) else json.dumps(params)}
                r = c.post("/v1/jobs", files={"file": (path.name, fh)}, data=data)
            if isinstance(expect, tuple):
                assert r.status_code == expect[0], (name, r.status_code, r.text)
                body = r.json()
                assert r.headers["content-type"] == "application/problem+json" and body["code"] == expect[1], (
                    name,
                    body,
                )
                assert body["detail"] and body["status"] == expect[0]
            else:
                assert r.status_code == 202, (name, r.text)
                jobs[name] = (r.json()["id"], expect)
        r = c.post("/v1/jobs", content=b"not multipart", headers={"content-type": "application/json"})
        assert r.status_code == 415
        r = c.post("/v1/jobs", data={"params": "{}"}, files={"other": ("x", b"1")})
        assert r.status_code == 400 and "file" in r.json()["detail"]
        for name, (job_id, code) in jobs.items():
            job = wait(c, job_id)
            assert job["status"] == "failed" and job["error"]["code"] == code, (name, job)
            assert len(job["error"]["message"]) > 10
        assert c.get("/v1/health").json()["status"] == "ok"
        assert c.get("/v1/ready").status_code == 200
        assert c.get("/v1/jobs/nonexistent").status_code == 404


def test_many_jobs_at_once(server, tower_file):
    with server.client() as c:
        with ThreadPoolExecutor(8) as ex:
            ids = list(ex.map(lambda _: submit(c, tower_file, PARAMS).json()["id"], range(8)))
        done = [wait(c, i, timeout=300) for i in ids]
        assert [d["status"] for d in done] == ["succeeded"] * 8


@pytest.fixture(scope="session")
def slow_tower_file(tmp_path_factory) -> Path:
    """A denser tower, so that a job runs long enough to be killed in the middle."""
    spec, sampling = sy.preset("gediminas")
    syn = sy.generate(spec, replace(sampling, density=3000.0))
    return sy.write_cloud(syn.points, tmp_path_factory.mktemp("slow") / "gediminas.laz")


def test_killed_worker_job_still_ends(server, slow_tower_file, tower_file):
    """SIGKILL the process running a job: the job is retried (or failed with a reason)."""
    params = {"segment_bounds": [120.0, 125.0, 129.5, 133.5, 137.0], "datasheet_pdf": "off"}
    with server.client() as c:
        for _ in range(3):  # if the job ends before the kill lands, try again with a new one
            job = submit(c, slow_tower_file, params).json()
            end = time.time() + 60
            while time.time() < end:
                j = c.get(f"/v1/jobs/{job['id']}").json()
                if j["status"] != "queued" and (j["status"] != "running" or j["progress"] > 0.1):
                    break
                time.sleep(0.05)
            if j["status"] == "running" and _kill_worker_running(server, job["id"]):
                break
        else:
            pytest.fail("no job could be caught running")
        other = submit(c, tower_file, PARAMS).json()
        done = wait(c, job["id"], timeout=240)
        assert done["status"] == "succeeded" or (done["status"] == "failed" and done["error"]["code"] == "worker_lost")
        assert done["attempts"] >= 2
        assert wait(c, other["id"])["status"] == "succeeded"


def _kill_worker_running(server, job_id: str) -> bool:
    """Kill the worker process that holds ``job_id`` (found by its heartbeat's worker name)."""
    url = server.env.get("HBIM_DATABASE_URL") or f"sqlite:///{(server.data_dir / 'jobs.db').resolve()}"
    st = Store(url)
    job = st.get(job_id)
    if job is None or job.status != "running" or not job.worker:
        return False
    pid = job.worker.pid
    try:
        psutil.Process(pid).kill()
    except psutil.NoSuchProcess:
        return False
    return True


def test_restart_resumes_queued_jobs(tmp_path, tower_file):
    srv = Server(tmp_path / "restart", {"HBIM_WORKERS": "1"}).start()
    with srv.client() as c:
        ids = [submit(c, tower_file, PARAMS).json()["id"] for _ in range(3)]
    srv.stop(signal.SIGKILL)  # the server and its workers die with jobs queued and running
    srv2 = Server(tmp_path / "restart", {"HBIM_WORKERS": "2"})
    srv2.port, srv2.url = srv.port, srv.url
    srv2.start()
    try:
        with srv2.client() as c:
            assert [wait(c, i, timeout=240)["status"] for i in ids] == ["succeeded"] * 3
    finally:
        srv2.stop()


def test_cancel_stops_the_job(server, tower_file):
    with server.client() as c:
        job = submit(c, tower_file, PARAMS).json()
        end = time.time() + 60
        while time.time() < end and c.get(f"/v1/jobs/{job['id']}").json()["status"] != "running":
            time.sleep(0.1)
        assert c.delete(f"/v1/jobs/{job['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{job['id']}").status_code == 404
        assert not (server.data_dir / "uploads" / job["id"]).exists()
        # the service goes on
        assert wait(c, submit(c, tower_file, PARAMS).json()["id"])["status"] == "succeeded"
        assert not (server.data_dir / "jobs" / job["id"]).exists()


def test_job_timeout_fails_the_job_with_a_reason(tmp_path):
    """A run longer than HBIM_JOB_TIMEOUT_S ends as failed/timeout; the worker goes on."""
    spec, sampling = sy.preset("gediminas")
    big = sy.write_cloud(sy.generate(spec, replace(sampling, density=6000.0)).points, tmp_path / "big.laz")
    srv = Server(tmp_path / "timeout", {"HBIM_JOB_TIMEOUT_S": "5", "HBIM_WORKERS": "1"}).start()
    try:
        with srv.client() as c:
            job = wait(c, submit(c, big, {"segment_bounds": "auto"}).json()["id"], timeout=120)
            assert job["status"] == "failed" and job["error"]["code"] == "timeout", job
            assert "timeout" in job["error"]["message"]
            assert c.get("/v1/ready").status_code == 200
    finally:
        srv.stop()
