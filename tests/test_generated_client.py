"""A client generated from openapi.yaml (openapi-python-client, as a new user would) reads
naturally: its operations are named after the operationIds, the job's parameters are a typed
model sent as the JSON part of the upload, and it runs a job end to end against a real server
(uvicorn on loopback, real workers)."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers import ROOT
from service_helpers import KEYS, Server

from analysis.simulate import synthetic as sy

BIN = Path(sys.executable).parent
PACKAGE = "hbim_generated_client"
# The generator and the server's first job: a few seconds each on this machine.
JOB_TIMEOUT_S = 180


@pytest.fixture(scope="module")
def client_pkg(tmp_path_factory):
    """The client package, generated into a temporary folder and imported."""
    generator = BIN / "openapi-python-client"
    if not generator.exists():
        pytest.fail("openapi-python-client is not installed: make setup installs requirements-client.txt")
    out = tmp_path_factory.mktemp("client")
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}  # its ruff post-hooks
    res = subprocess.run(
        [
            str(generator),
            "generate",
            "--path",
            str(ROOT / "openapi.yaml"),
            "--meta",
            "none",
            "--output-path",
            str(out / PACKAGE),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module(PACKAGE)
    finally:
        sys.path.remove(str(out))
        for name in [m for m in sys.modules if m == PACKAGE or m.startswith(PACKAGE + ".")]:
            del sys.modules[name]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("generated-client"), {"HBIM_WORKERS": "1"}).start()
    yield srv
    srv.stop()


def _mod(name: str):
    """A module of the generated package (imported once the fixture has put it on the path)."""
    return importlib.import_module(f"{PACKAGE}.{name}")


def test_operations_are_named_by_their_operation_ids(client_pkg):
    names = {
        (tag, mod)
        for tag in ("jobs", "artifacts", "service")
        for mod in (p.stem for p in (Path(client_pkg.__file__).parent / "api" / tag).glob("*.py"))
    }
    assert {
        ("jobs", "submit_job"),
        ("jobs", "get_job"),
        ("jobs", "list_jobs"),
        ("jobs", "delete_job"),
        ("jobs", "get_job_events"),
        ("artifacts", "list_artifacts"),
        ("artifacts", "get_artifact"),
        ("artifacts", "get_viewer"),
        ("service", "health"),
        ("service", "ready"),
        ("service", "metrics"),
    } <= names


def test_a_generated_client_submits_typed_params_and_downloads_an_artifact(client_pkg, server, tmp_path):
    submit_job, get_job = _mod("api.jobs.submit_job"), _mod("api.jobs.get_job")
    list_artifacts, get_artifact = _mod("api.artifacts.list_artifacts"), _mod("api.artifacts.get_artifact")
    models, types = _mod("models"), _mod("types")
    spec, _ = sy.preset("hexagon")
    cloud = sy.write_cloud(sy.generate(spec, sy.Sampling.als(density=250.0)).points, tmp_path / "hexagon.laz")

    client = client_pkg.AuthenticatedClient(base_url=server.url, token=KEYS["alice"], raise_on_unexpected_status=True)
    params = models.JobParams(
        n_sides=6,
        segment_bounds=[120.0, 126.0, 131.0],
        sensor="ALS",
        tower_id="hexagon-1",
        roi=models.RoiParams(z_min=100.0),
        uncertainty=models.JobParamsUncertainty.ON,
    )
    with open(cloud, "rb") as fh:
        body = models.SubmitJobBody(file=types.File(payload=fh, file_name=cloud.name), params=params)
        job = submit_job.sync(client=client, body=body)
    assert isinstance(job, models.JobOut) and job.status == models.JobOutStatus.QUEUED
    assert job.params.n_sides == 6 and job.params.roi.z_min == 100.0 and job.params.pset_name == "Pset_HBIMSymmetry"
    assert job.created_at.tzinfo is not None  # an RFC 3339 timestamp, read as an aware datetime

    end = time.time() + JOB_TIMEOUT_S
    while job.status in (models.JobOutStatus.QUEUED, models.JobOutStatus.RUNNING) and time.time() < end:
        time.sleep(0.5)
        job = get_job.sync(job.id, client=client)
    assert job.status == models.JobOutStatus.SUCCEEDED, job
    assert job.finished_at >= job.started_at >= job.created_at and isinstance(job.warnings, list)

    listing = list_artifacts.sync(job.id, client=client)
    assert "model.ifc" in {a.name for a in listing.items}
    got = get_artifact.sync_detailed(job.id, "report.json", client=client)
    report = json.loads(got.content)
    assert got.status_code == 200 and report["n_sides"] == 6 and report["tower_id"] == "hexagon-1"
    assert report["parameters"]["roi"]["z_min"] == 100.0 and len(report["segments"]) == 2


def test_a_bad_typed_param_comes_back_as_a_problem_naming_the_field(client_pkg, server, tmp_path):
    submit_job, models, types = _mod("api.jobs.submit_job"), _mod("models"), _mod("types")
    client = client_pkg.AuthenticatedClient(base_url=server.url, token=KEYS["alice"])
    path = tmp_path / "p.xyz"
    path.write_bytes(b"1 2 3\n" * 10)
    with open(path, "rb") as fh:
        body = models.SubmitJobBody(
            file=types.File(payload=fh, file_name=path.name), params=models.JobParams(n_sides=99)
        )
        resp = submit_job.sync_detailed(client=client, body=body)
    assert resp.status_code == 422 and isinstance(resp.parsed, models.ProblemOut)
    assert resp.parsed.field == "n_sides" and resp.parsed.detail.startswith("params.n_sides must be an integer")
