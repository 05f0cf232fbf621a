"""The Revit shared parameter file and IFC-import mapping table, read by a parser
that follows the format's rules (not by the code that wrote them)."""

from __future__ import annotations

import re
import uuid

import pytest

from service.cli import main
from service.export.ifc.pset import PROPS, sigma_props
from service.export.ifc.templates import TEMPLATE_DIR

REVIT_TYPES = {"LENGTH", "ANGLE", "NUMBER", "INTEGER", "TEXT"}
# what Revit's data type of each IFC measure must be (by family: lengths, angles, ratios, counts, texts)
FAMILIES = {
    "LENGTH": ("Length", "PositiveLength"),
    "ANGLE": ("PlaneAngle",),
    "NUMBER": ("Ratio", "NormalisedRatio"),
    "INTEGER": ("Count", "Integer"),
    "TEXT": ("Label", "Identifier", "Text"),
}
MEASURE_TYPE = {
    f"Ifc{m}{'' if m in ('Integer', 'Label', 'Identifier', 'Text') else 'Measure'}": revit
    for revit, measures in FAMILIES.items()
    for m in measures
}
GUID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")


def parse_shared_parameters(raw: bytes) -> dict:
    """A Revit shared parameter file: '#' comments, then sections each opened by a '*KIND'
    header naming its tab-separated columns, followed by 'KIND' rows with as many cells."""
    text = raw.decode("utf-16") if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else raw.decode("ascii")
    sections: dict[str, list[dict]] = {}
    columns: dict[str, list[str]] = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line or line.startswith("#"):
            continue
        cells = line.split("\t")
        if cells[0].startswith("*"):
            kind = cells[0][1:]
            assert kind not in columns, f"line {n}: second *{kind} header"
            columns[kind], sections[kind] = cells[1:], []
            continue
        kind = cells[0]
        assert kind in columns, f"line {n}: {kind} row before its *{kind} header"
        assert len(cells) - 1 == len(columns[kind]), f"line {n}: {len(cells) - 1} cells for {columns[kind]}"
        sections[kind].append(dict(zip(columns[kind], cells[1:])))
    return sections


def _files(out):
    return (out / "Pset_HBIMSymmetry.revit-shared-parameters.txt", out / "Pset_HBIMSymmetry.revit-import-mapping.tsv")


def test_shared_parameter_file_follows_the_format(tmp_path):
    assert main(["templates", "--out", str(tmp_path)]) == 0
    shared, _ = _files(tmp_path)
    raw = shared.read_bytes()
    assert raw.startswith(b"# This is a Revit shared parameter file.")
    sec = parse_shared_parameters(raw)
    assert sec["META"] == [{"VERSION": "2", "MINVERSION": "1"}]
    groups = {int(g["ID"]): g["NAME"] for g in sec["GROUP"]}
    assert len(groups) == len(sec["GROUP"])  # unique ids
    assert set(groups.values()) == {"Pset_HBIMSymmetry", "Pset_HBIMSymmetryUncertainty"}
    params = sec["PARAM"]
    for col in ("GUID", "NAME", "DATATYPE", "DATACATEGORY", "GROUP", "VISIBLE", "DESCRIPTION", "USERMODIFIABLE"):
        assert all(col in p for p in params), col
    assert len({p["GUID"] for p in params}) == len(params) and len({p["NAME"] for p in params}) == len(params)
    measures = {}
    for p in PROPS:
        measures[("Pset_HBIMSymmetry", p.name)] = p.measure
    for on in ("building", "axis", "wall"):
        for p in sigma_props(on):
            measures[("Pset_HBIMSymmetryUncertainty", p.name)] = p.measure
    assert len(params) == len(measures)
    for p in params:
        assert GUID.match(p["GUID"]), p
        assert p["DATATYPE"] in REVIT_TYPES, p
        assert p["VISIBLE"] in ("0", "1") and p["USERMODIFIABLE"] in ("0", "1")
        group = groups[int(p["GROUP"])]
        m = re.fullmatch(r"(\w+)\((\w+)\)", p["NAME"])  # Revit's IFC importer: Property(Set)
        assert m and m.group(2) == group, p["NAME"]
        assert p["DATATYPE"] == MEASURE_TYPE[measures[(group, m.group(1))]], p
        # the GUID depends on the names only: RFC 4122 version 5, the same in every project
        assert uuid.UUID(p["GUID"]).version == 5
    by_name = {p["NAME"]: p for p in params}
    assert by_name["NormalDeviation(Pset_HBIMSymmetry)"]["DATATYPE"] == "ANGLE"
    assert by_name["EdgeDepthDeviationTopLeft(Pset_HBIMSymmetryUncertainty)"]["DATATYPE"] == "LENGTH"
    assert by_name["InlierCount(Pset_HBIMSymmetry)"]["DATATYPE"] == "INTEGER"
    assert by_name["WallLabel(Pset_HBIMSymmetry)"]["DATATYPE"] == "TEXT"


def test_guids_are_stable_across_runs_and_set_names(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for out in (a, b):
        assert main(["templates", "--out", str(out)]) == 0
    assert _files(a)[0].read_bytes() == _files(b)[0].read_bytes()
    assert main(["templates", "--pset-name", "HBIM_Symmetry", "--out", str(c)]) == 0
    other = parse_shared_parameters((c / "HBIM_Symmetry.revit-shared-parameters.txt").read_bytes())["PARAM"]
    ours = parse_shared_parameters(_files(a)[0].read_bytes())["PARAM"]
    assert {p["NAME"].replace("Pset_HBIMSymmetry", "HBIM_Symmetry") for p in ours} == {p["NAME"] for p in other}
    assert not {p["GUID"] for p in ours} & {p["GUID"] for p in other}  # other names, other parameters


def test_import_mapping_table(tmp_path):
    assert main(["templates", "--out", str(tmp_path)]) == 0
    shared, table = _files(tmp_path)
    guids = {p["NAME"]: p["GUID"] for p in parse_shared_parameters(shared.read_bytes())["PARAM"]}
    lines = table.read_text().splitlines()
    head = lines[0].split("\t")
    rows = [dict(zip(head, line.split("\t"))) for line in lines[1:]]
    assert all(len(line.split("\t")) == len(head) for line in lines)
    cats = {"IfcBuilding": "Project Information", "IfcBuildingElementProxy": "Generic Models", "IfcWall": "Walls"}
    for r in rows:
        assert r["revit_category"] == cats[r["ifc_entity"]]
        assert r["revit_guid"] == guids[r["revit_parameter"]]
        assert r["revit_parameter"] == f"{r['property']}({r['property_set']})"
    n_main = sum(1 for p in PROPS)
    assert sum(r["property_set"] == "Pset_HBIMSymmetry" for r in rows) == n_main


@pytest.mark.parametrize("name", ["Pset_HBIMSymmetry"])
def test_committed_revit_files_are_current(tmp_path, name):

    assert main(["templates", "--pset-name", name, "--out", str(tmp_path)]) == 0
    for path in _files(tmp_path):
        assert path.read_bytes() == (TEMPLATE_DIR / path.name).read_bytes(), path.name
