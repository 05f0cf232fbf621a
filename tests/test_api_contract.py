"""The API contract: the committed openapi.yaml is what the app generates, and schemathesis,
driven by openapi.yaml against the app, finds no failure."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
import schemathesis
import yaml
from helpers import ROOT
from hypothesis import HealthCheck, settings
from schemathesis.specs.openapi.checks import positive_data_acceptance

from service.api.app import create_app
from service.api.openapi import document, dump
from service.settings import Settings

SECRET = "contract-secret"
_DATA = Path(tempfile.mkdtemp(prefix="hbim-contract-"))
APP = create_app(Settings(DATA_DIR=_DATA, API_KEYS=f"tester:{SECRET}", WORKERS=1))
schema = schemathesis.openapi.from_path(ROOT / "openapi.yaml")
schema.app = APP


def test_committed_openapi_equals_the_generated_one():
    committed = (ROOT / "openapi.yaml").read_text()
    generated = dump(document())
    assert yaml.safe_load(committed) == yaml.safe_load(generated), (
        "openapi.yaml is stale: regenerate with `.venv/bin/python -m service.api.openapi > openapi.yaml`"
    )


def test_openapi_documents_the_limits():
    doc = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    submit = doc["paths"]["/v1/jobs"]["post"]["responses"]
    assert {"413", "415", "429", "507"} <= set(submit) and "Retry-After" in submit["429"]["headers"]
    assert all(
        "429" in op["responses"]
        for path, ops in doc["paths"].items()
        if path.startswith("/v1/jobs")
        for op in ops.values()
    )
    assert "416" in doc["paths"]["/v1/jobs/{job_id}/artifacts/{name}"]["get"]["responses"]


@pytest.mark.fuzz
@schema.parametrize()
@settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_schemathesis_finds_no_failure(case):
    excluded = []
    if case.operation.method.upper() == "POST":
        # A schema-valid upload is any bytes; whether they are a point cloud (else 415) or an
        # empty file (422) cannot be said in OpenAPI, so "schema-valid means accepted" does not
        # hold for this one operation. Every other check runs on it.
        excluded.append(positive_data_acceptance)
    case.call_and_validate(headers={"Authorization": f"Bearer {SECRET}"}, excluded_checks=excluded)
