"""One parameter model: the CLI's options, the API's schema and the documentation's table
list the same parameters with the same defaults and ranges, and every edge of every range
answers the same on the command line and in the API."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from service_helpers import KEYS, Server, submit

from analysis.params import ANALYSIS_PARAMETERS, AnalysisParams, InvalidParameter
from analysis.simulate import synthetic as sy
from service.api.problems import Problem
from service.api.routes.jobs import validate_params
from service.cli import build_parser
from service.cli.options import cli_values
from service.export.options import EXPORT_PARAMETERS, ExportOptions
from service.params import (
    DOC_BEGIN,
    DOC_END,
    PARAMETERS,
    default_words,
    job_params,
    markdown_table,
    options_from,
)

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = Server(tmp_path_factory.mktemp("params"), {"HBIM_WORKERS": "1"}).start()
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def hexagon(tmp_path_factory) -> Path:
    spec, _ = sy.preset("hexagon")
    return sy.write_cloud(
        sy.generate(spec, sy.Sampling.als(density=250.0)).points, tmp_path_factory.mktemp("hexagon") / "hexagon.laz"
    )


def _rows():
    for p in PARAMETERS:
        yield from (p.members if p.kind == "object" else (p,))


def _cli_options(command: str) -> dict:
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    return {a.dest: a for a in sub._actions if a.option_strings}


def test_cli_api_readme_and_dataclasses_list_the_same_parameters(root):
    names = [p.name for p in PARAMETERS]
    doc = yaml.safe_load((root / "openapi.yaml").read_text())
    schema = doc["components"]["schemas"]["JobParams"]["properties"]
    assert list(schema) == names
    for command in ("analyze", "submit"):
        opts = _cli_options(command)
        for row in _rows():
            assert opts[row.name].option_strings == [row.flag], row.name
            assert opts[row.name].default is None  # "not given": the table's default applies
            assert row.range_words() in opts[row.name].help, row.name
            assert opts[row.name].help.endswith(f"; default {default_words(row)}"), row.name
    assert [f for f in AnalysisParams.__dataclass_fields__] == [p.name for p in ANALYSIS_PARAMETERS]
    assert [f for f in ExportOptions.__dataclass_fields__] == [p.name for p in EXPORT_PARAMETERS]
    doc = (root / "docs" / "parameters.md").read_text()
    assert f"{DOC_BEGIN}\n{markdown_table()}\n{DOC_END}" in doc, (
        "docs/parameters.md's table is stale: regenerate with `python -m service.params docs/parameters.md`"
    )


def test_schema_defaults_and_ranges_are_the_tables(root):
    schema = yaml.safe_load((root / "openapi.yaml").read_text())["components"]["schemas"]
    for p in PARAMETERS:
        prop = schema["JobParams"]["properties"][p.name]
        assert prop.get("default") == p.to_json(p.default), p.name
        branch = next((b for b in prop.get("anyOf", [prop]) if b.get("type") not in (None, "null")), prop)
        if p.kind in ("int", "number"):
            assert branch.get("exclusiveMinimum" if p.low_open else "minimum") == p.low, p.name
            assert branch.get("maximum") == p.high, p.name
        if p.kind == "choice":
            assert branch["enum"] == list(p.choices), p.name
        assert p.range_words() in prop["description"], p.name
    roi = schema["RoiParams"]["properties"]
    assert list(roi) == [m.name.split(".")[1] for m in PARAMETERS[[p.name for p in PARAMETERS].index("roi")].members]


def _edges(p):
    """(text on the command line, value in JSON) pairs at and beyond the row's range."""
    if p.kind in ("int", "number"):
        step = 1 if p.kind == "int" else 1e-6
        cases = []
        if p.low is not None:
            cases += [p.low, p.low - step] + ([p.low + step] if p.low_open else [])
        if p.high is not None:
            cases += [p.high, p.high + step]
        if p.kind == "int":
            cases = [int(c) for c in cases] + [float((p.low or 0) + 1)]  # 4.0 is not an integer
        return [(repr(c), c) for c in cases]
    return {
        "text": [("Pset_Façade", "Pset_Façade"), ("a" * 65, "a" * 65), (" x", " x"), ("x", "x")],
        "choice": [("maybe", "maybe"), (p.choices[0], p.choices[0]) if p.choices else ("", "")],
        "heights": [("5,4", [5, 4]), ("5", [5]), ("1,2", [1, 2]), ("auto", "auto")],
        "xy": [("1,2", [1, 2]), ("1,2,3", [1, 2, 3])],
    }[p.kind]


def _cli_answer(row, text: str, *more: str):
    args = build_parser().parse_args(["analyze", "cloud.laz", "--out", "o", f"{row.flag}={text}", *more])
    try:
        checked = job_params(cli_values(args))
    except InvalidParameter as exc:
        return exc.message.split(", got ")[0]
    top, _, member = row.name.partition(".")
    return checked[top][member] if member else checked[top]


def _api_answer(row, value):
    top, _, member = row.name.partition(".")
    body = {top: {member: value}} if member else {top: value}
    if top == "roi" and member == "radius":
        body["roi"]["center"] = [0, 0]  # a radius needs its centre
    if top == "cardinal_shift":
        body["n_sides"] = 64  # the range of c is below n_sides
    try:
        checked = validate_params(json.dumps(body))
    except Problem as exc:
        assert exc.status == 422 and exc.detail.startswith("params.") and exc.extra["field"].startswith(top)
        return exc.detail.removeprefix("params.").split(", got ")[0]
    return checked[top][member] if member else checked[top]


# what a row's range needs of the others: c is below n_sides, a radius needs its centre
CLI_CONTEXT = {"cardinal_shift": ("--n-sides=64",), "roi.radius": ("--roi-center=0,0",)}


@pytest.mark.parametrize("row", list(_rows()), ids=lambda r: r.name)
def test_every_edge_answers_the_same_in_cli_and_api(row):
    for text, value in _edges(row):
        cli = _cli_answer(row, text, *CLI_CONTEXT.get(row.name, ()))
        api = _api_answer(row, value)
        assert cli == api, (row.name, text, value, cli, api)


def test_pset_facade_is_refused_by_the_cli_with_the_apis_message(tmp_path):
    """The real command: exit 2 and the message the API answers (before any file is read)."""
    res = subprocess.run(
        [
            str(BIN / "hbim-symmetry"),
            "analyze",
            str(tmp_path / "none.laz"),
            "--out",
            str(tmp_path),
            "--pset-name",
            "Pset_Façade",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    with pytest.raises(Problem) as api:
        validate_params('{"pset_name": "Pset_Façade"}')
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip() == f"hbim-symmetry: error: {api.value.detail.removeprefix('params.')}"
    assert api.value.extra == {"field": "pset_name"}


def test_segment_bounds_are_parsed_once_into_the_analysis_form():
    args = build_parser().parse_args(
        [
            "analyze",
            "c.laz",
            "--out",
            "o",
            "--segment-bounds",
            " 120, 126,131",
            "--roi-z-min",
            "118",
            "--uncertainty",
            "off",
            "--tower-id",
            "T-1",
        ]
    )
    values = cli_values(args)
    assert values["segment_bounds"] == [120.0, 126.0, 131.0] and values["roi"] == {"z_min": 118.0}
    ap, eo = options_from(values)
    assert ap.segment_bounds == (120.0, 126.0, 131.0) and ap.roi.z_min == 118.0 and ap.uncertainty == "off"
    assert ap.tower_id == "T-1" and eo.pset_name == "Pset_HBIMSymmetry"
    stored = job_params(values)
    assert stored["segment_bounds"] == [120.0, 126.0, 131.0] and stored["roi"]["z_min"] == 118.0
    assert options_from(stored) == (ap, eo)  # the job store's form gives the same parameters back


def test_unknown_and_malformed_parameters_name_the_field():
    with pytest.raises(Problem) as exc:
        validate_params('{"colour": "red"}')
    assert exc.value.detail.startswith("params.colour is not a parameter") and exc.value.extra["field"] == "colour"
    with pytest.raises(Problem) as exc:
        validate_params('{"roi": {"center": [1, 2], "radius": -1}}')
    assert exc.value.extra["field"] == "roi.radius" and "params.roi.radius must be a number above 0" in exc.value.detail
    with pytest.raises(Problem) as exc:
        validate_params('{"roi": {"radius": 3}}')
    assert "both center and radius" in exc.value.detail
    with pytest.raises(Problem) as exc:
        validate_params('{"crs": "EPSG:4326"}')
    assert exc.value.extra["field"] == "crs" and "not a projected CRS" in exc.value.detail
    assert validate_params('{"crs": "3346"}')["crs"] == "EPSG:3346"


@pytest.mark.server
def test_submit_sends_the_options_and_a_real_server_answers_as_the_cli(server, hexagon, tmp_path):
    """``hbim-symmetry submit`` with table-generated options runs a job and downloads it;
    Pset_Façade is refused by the CLI before any upload and by the server with the same words."""
    cmd = [str(BIN / "hbim-symmetry"), "submit", str(hexagon), "--server", server.url, "--api-key", KEYS["alice"], "-q"]
    res = subprocess.run(
        [
            *cmd,
            "--n-sides",
            "6",
            "--segment-bounds",
            "120,126,131",
            "--roi-z-min",
            "100",
            "--tower-id",
            "cli-hexagon",
            "--datasheet-pdf",
            "off",
            "--wait",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["tower_id"] == "cli-hexagon" and report["parameters"]["roi"]["z_min"] == 100.0
    assert report["parameters"]["segment_bounds"] == [120.0, 126.0, 131.0]
    refused = subprocess.run([*cmd, "--pset-name", "Pset_Façade"], capture_output=True, text=True, timeout=120)
    with server.client() as c:
        r = submit(c, hexagon, {"pset_name": "Pset_Façade"})
    assert r.status_code == 422 and r.json()["field"] == "pset_name"
    assert refused.returncode == 2 and "queued" not in refused.stdout
    assert refused.stderr.strip() == f"hbim-symmetry: error: {r.json()['detail'].removeprefix('params.')}"
