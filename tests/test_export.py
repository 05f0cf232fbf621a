"""IFC4 and USD exports checked by independent tools (issue: IFC4 with Pset_HBIMSymmetry and a
USD scene): ifcopenshell.validate --rules, ifctester with our IDS, web-ifc (node), the
ifcopenshell geometry kernel, and pxr's UsdValidation."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest

from analysis.results import Report
from conftest import ROOT, analysed
from service.export import export_all
from service.ifc_export import ExportOptions
from service.ifc_templates import TEMPLATE_DIR, build_template_file
from service.pset import AXIS_OBJECT_TYPE, PROPS, props, sigma_props
from service.usd_export import AXIS_KEYS, WALL_KEYS, validate_usd

WEBIFC = ROOT / "tests" / "webifc"
CASES = {
    "octagon": ("gediminas", "tls", ExportOptions(sensor="TLS")),
    "octagon-crs": ("gediminas", "tls", ExportOptions(sensor="TLS", crs="EPSG:3346")),
    "hexagon-crs": ("hexagon", "als", ExportOptions(sensor="ALS", crs="EPSG:3346", wall_thickness_m=0.8)),
    "compliant-name": ("hexagon", "als", ExportOptions(pset_name="HBIM_Symmetry")),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def export(request, tmp_path_factory):
    preset, sensor, opts = CASES[request.param]
    syn, _, rep = analysed(preset, sensor)
    out = tmp_path_factory.mktemp(request.param)
    paths = export_all(Report.from_dict(rep), out, opts, points=syn.points)
    return rep, opts, paths


def _ifc(paths):
    import ifcopenshell

    return ifcopenshell.open(str(paths["model.ifc"]))


def test_express_rules(export):
    rep, opts, paths = export
    res = subprocess.run([sys.executable, "-m", "ifcopenshell.validate", "--rules", "--json", str(paths["model.ifc"])],
                         capture_output=True, text=True, timeout=300)
    issues = [json.loads(line) for line in res.stdout.splitlines() if line.strip().startswith("{")]
    assert res.returncode == 0 and not issues, (res.stdout[-2000:], res.stderr[-2000:])


def test_header_units_structure(export):
    rep, opts, paths = export
    f = _ifc(paths)
    assert f.schema == "IFC4"
    assert any("ViewDefinition" in d for d in f.header.file_description.description)
    units = {u.UnitType: u for u in f.by_type("IfcUnitAssignment")[0].Units}
    assert units["LENGTHUNIT"].Name == "METRE" and units["LENGTHUNIT"].Prefix is None
    assert units["PLANEANGLEUNIT"].is_a("IfcConversionBasedUnit") and units["PLANEANGLEUNIT"].Name == "degree"
    assert len(f.by_type("IfcBuilding")) == 1 and len(f.by_type("IfcSite")) == 1
    storeys = f.by_type("IfcBuildingStorey")
    assert [s.Name for s in storeys] == [f"Segment {s['index']}" for s in rep["segments"]]
    for st, seg in zip(storeys, rep["segments"]):
        assert st.Elevation == pytest.approx(seg["z_bottom_m"] - rep["preprocessing"]["origin"][2])
        contained = [e for r in st.ContainsElements for e in r.RelatedElements]
        assert sum(e.is_a("IfcWall") for e in contained) == rep["n_sides"]
        assert sum(e.is_a("IfcBuildingElementProxy") and e.ObjectType == AXIS_OBJECT_TYPE for e in contained) == 1
    # local coordinates: nothing far from the origin
    for pt in f.by_type("IfcCartesianPoint"):
        assert max(abs(c) for c in pt.Coordinates) < 1000
    for pl in f.by_type("IfcCartesianPointList3D"):
        assert np.abs(np.array(pl.CoordList)).max() < 1000
    ctx = [c for c in f.by_type("IfcGeometricRepresentationContext") if not c.is_a("IfcGeometricRepresentationSubContext")][0]
    a = math.radians(rep["cardinal_angle_deg"]) - 2 * math.pi * rep["cardinal_shift"] / rep["n_sides"]
    assert ctx.TrueNorth.DirectionRatios == pytest.approx((-math.sin(a), math.cos(a)))
    if opts.crs:
        (mc,) = f.by_type("IfcMapConversion")
        assert mc.TargetCRS.Name == opts.crs
        assert [mc.Eastings, mc.Northings, mc.OrthogonalHeight] == rep["preprocessing"]["origin"]
    else:
        assert not f.by_type("IfcMapConversion")
    lib = f.by_type("IfcProjectLibrary")
    # the set and its Uncertainty set (spec 19), each for the building, the axes and the walls
    temps = f.by_type("IfcPropertySetTemplate")
    assert len(lib) == 1 and len(temps) == 6
    assert sorted(t.Name for t in temps) == sorted([opts.pset_name] * 3 + [opts.pset_name + "Uncertainty"] * 3)


def _psets(f, name):
    out = {}
    for el in f.by_type("IfcBuilding") + f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy"):
        for rel in el.IsDefinedBy:
            if rel.is_a("IfcRelDefinesByProperties") and rel.RelatingPropertyDefinition.Name == name:
                out[el.GlobalId] = (el, {p.Name: p.NominalValue for p in rel.RelatingPropertyDefinition.HasProperties})
    return out


def _expected(rep, opts, get_values=None):
    """(entity, element name, {property: value}) from the typed report and the spec's conversions."""
    from service.pset import values

    get_values = get_values or values
    typed = Report.from_dict(rep)
    exp = [("IfcBuilding", None, get_values("building", {"report": typed, "sensor": opts.sensor,
                                                         "version": typed.software["version"]}))]
    trans = {t.lower: t for t in typed.transitions}
    for seg in typed.segments:
        exp.append(("IfcBuildingElementProxy", f"Axis {seg.index}",
                    get_values("axis", {"segment": seg, "transition": trans.get(seg.index)})))
        for w in seg.walls:
            exp.append(("IfcWall", f"Wall {seg.index}-{w.label}", get_values("wall", {"segment": seg, "wall": w})))
    return exp


def test_every_value_equals_the_report(export):
    rep, opts, paths = export
    f = _ifc(paths)
    got = {el.Name if not el.is_a("IfcBuilding") else None: vals for el, vals in _psets(f, opts.pset_name).values()}
    measure = {(p.on, p.name): p.measure for p in PROPS}
    on_of = {"IfcBuilding": "building", "IfcBuildingElementProxy": "axis", "IfcWall": "wall"}
    for entity, name, values in _expected(rep, opts):
        have = got[name]
        assert set(have) == set(values), (name, set(values) ^ set(have))
        for k, v in values.items():
            nv = have[k]
            assert nv.is_a() == measure[(on_of[entity], k)], (name, k, nv.is_a())
            if isinstance(v, str):
                assert nv.wrappedValue == v
            else:
                assert nv.wrappedValue == pytest.approx(v, rel=1e-12, abs=1e-15), (name, k)
    # spot-check the unit conversions against the report itself
    seg = rep["segments"][0]
    axis = got[f"Axis {seg['index']}"]
    assert axis["AxisDisplacementPerMetre"].wrappedValue == pytest.approx(seg["axis"]["dl_mm_per_m"] / 1000)
    if rep["transitions"]:
        assert axis["TransitionDx"].wrappedValue == pytest.approx(rep["transitions"][0]["t_mm"][0] / 1000)
    top_axis = got[f"Axis {rep['segments'][-1]['index']}"]
    assert "TransitionDx" not in top_axis
    wall = got[f"Wall {seg['index']}-{seg['walls'][0]['label']}"]
    assert wall["EdgeLengthDeviationRelativeBottom"].wrappedValue == pytest.approx(seg["walls"][0]["dl_bot_pct"] / 100)


def test_wall_quantities_and_common(export):
    rep, opts, paths = export
    f = _ifc(paths)
    import ifcopenshell.util.element as ue

    for wall in f.by_type("IfcWall"):
        ps = ue.get_psets(wall)
        assert ps["Pset_WallCommon"]["IsExternal"] is True
        q = ps["Qto_WallBaseQuantities"]
        assert 0.5 < q["Height"] < 20 and 0.5 < q["Length"] < 20
        assert q["GrossSideArea"] == pytest.approx(q["Height"] * q["Length"], rel=0.05)


def test_ids_passes_and_catches_broken_copies(export, tmp_path):
    import ifcopenshell
    from ifctester import ids

    rep, opts, paths = export
    spec_path = TEMPLATE_DIR / "Pset_HBIMSymmetry.ids" if opts.pset_name == "Pset_HBIMSymmetry" else paths[f"{opts.pset_name}.ids"]
    doc = ids.open(str(spec_path), validate=True)
    f = _ifc(paths)
    doc.validate(f)
    assert all(s.status for s in doc.specifications), [(s.name, len(s.failed_entities)) for s in doc.specifications]
    # a length written as a label
    g = ifcopenshell.open(str(paths["model.ifc"]))
    _, vals = next(iter(v for v in _psets(g, opts.pset_name).values() if v[0].is_a("IfcWall")))
    prop = next(p for rel in g.by_type("IfcPropertySingleValue") for p in [rel] if p.Name == "PlaneFitRMS")
    prop.NominalValue = g.createIfcLabel("0.003")
    doc = ids.open(str(spec_path))
    doc.validate(g)
    assert not all(s.status for s in doc.specifications)
    # a missing property
    h = ifcopenshell.open(str(paths["model.ifc"]))
    pset = next(p for p in h.by_type("IfcPropertySet") if p.Name == opts.pset_name and any(x.Name == "WallLabel" for x in p.HasProperties))
    pset.HasProperties = [x for x in pset.HasProperties if x.Name != "NormalDeviation"]
    doc = ids.open(str(spec_path))
    doc.validate(h)
    assert not all(s.status for s in doc.specifications)


def test_geometry_kernel_closes_every_solid(export):
    import ifcopenshell.geom

    rep, opts, paths = export
    f = _ifc(paths)
    settings = ifcopenshell.geom.settings()
    elements = f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy")
    assert len(elements) == len(rep["segments"]) * (rep["n_sides"] + 1)
    for el in elements:
        shape = ifcopenshell.geom.create_shape(settings, el)
        v = np.array(shape.geometry.verts).reshape(-1, 3)
        tri = np.array(shape.geometry.faces).reshape(-1, 3)
        assert len(tri) >= 4, el.Name
        # closed: after welding coincident vertices every edge has exactly two triangles
        key = np.round(v / 1e-6).astype(np.int64)
        _, weld = np.unique(key, axis=0, return_inverse=True)
        t = weld.ravel()[tri]
        edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert (counts == 2).all(), el.Name
        vol = np.einsum("ij,ij->i", v[tri[:, 0]], np.cross(v[tri[:, 1]], v[tri[:, 2]])).sum() / 6
        assert vol > 0, el.Name  # outward orientation


def test_web_ifc_reads_every_property_and_meshes_everything(export):
    if shutil.which("node") is None or not (WEBIFC / "node_modules" / "web-ifc").is_dir():
        pytest.fail("web-ifc is not installed: run `make setup` (npm ci in tests/webifc)")
    rep, opts, paths = export
    res = subprocess.run(["node", str(WEBIFC / "read_ifc.js"), str(paths["model.ifc"])], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    data = json.loads(res.stdout)
    f = _ifc(paths)
    ours = _psets(f, opts.pset_name)
    theirs = {p["guid"]: p for p in data["psets"] if p["name"] == opts.pset_name}
    assert set(theirs) == set(ours)
    for guid, (el, vals) in ours.items():
        other = theirs[guid]
        assert other["entity"].upper() == el.is_a().upper()
        assert set(other["props"]) == set(vals)
        for k, nv in vals.items():
            typ, value = other["props"][k]
            assert typ == nv.is_a().upper(), (el.Name, k, typ)
            if isinstance(nv.wrappedValue, str):
                assert value == nv.wrappedValue
            else:
                assert value == pytest.approx(nv.wrappedValue, rel=1e-9, abs=1e-12)
    for el in f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy"):
        assert data["meshes"].get(el.GlobalId, 0) >= 4, el.Name


def test_usd_attributes_equal_the_report_and_validate(export):
    from pxr import Usd, UsdGeom

    rep, opts, paths = export
    for p in (paths["scene.usda"], paths["scene.usdz"]):
        assert validate_usd(p) == [], p
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Z"
    assert stage.GetDefaultPrim().GetPath() == "/Tower"

    def same(attr, v, where):
        got = attr.Get()
        if v is None:
            assert not attr.HasAuthoredValue(), where
        elif isinstance(v, str):
            assert got == v, where
        elif isinstance(v, (list, tuple)):
            assert np.allclose(np.array(got, dtype=float), v, rtol=1e-12, atol=1e-12), where
        else:
            assert got == pytest.approx(v, rel=1e-12, abs=1e-15), where

    for seg in rep["segments"]:
        ax = stage.GetPrimAtPath(f"/Tower/Segment_{seg['index']}/Axis")
        assert ax.IsA(UsdGeom.BasisCurves)
        for k in AXIS_KEYS:
            same(ax.GetAttribute(f"hbim:{k}"), seg["axis"][k], (seg["index"], k))
        for w in seg["walls"]:
            prim = stage.GetPrimAtPath(f"/Tower/Segment_{seg['index']}/Walls/Wall_{w['eta']}")
            assert prim.IsA(UsdGeom.Mesh)
            for k in WALL_KEYS:
                same(prim.GetAttribute(f"hbim:{k}"), w[k], (seg["index"], w["eta"], k))
            assert len(UsdGeom.Mesh(prim).GetDisplayColorAttr().Get()) == 1
    for t in rep["transitions"]:
        prim = stage.GetPrimAtPath(f"/Tower/Transitions/T_{t['lower']}_{t['upper']}")
        same(prim.GetAttribute("hbim:t_mm"), t["t_mm"], "t_mm")
    cloud = UsdGeom.Points(stage.GetPrimAtPath("/Tower/Cloud"))
    assert 0 < len(cloud.GetPointsAttr().Get()) <= 100_000


def test_compliant_name_everywhere(tmp_path):
    syn, _, rep = analysed("hexagon", "als")
    opts = ExportOptions(pset_name="HBIM_Symmetry", crs="EPSG:3346")
    paths = export_all(Report.from_dict(rep), tmp_path, opts, points=syn.points)
    assert set(paths) == {"report.json", "model.ifc", "HBIM_Symmetry.ids", "scene.usda", "scene.usdz"}
    for name, p in paths.items():
        if p.suffix == ".usdz":
            continue
        assert "Pset_HBIMSymmetry" not in p.read_text(errors="replace"), name
    assert opts.pset_name in paths["model.ifc"].read_text()


def test_deterministic_global_ids(tmp_path):
    syn, _, rep = analysed("hexagon", "als")
    a = export_all(Report.from_dict(rep), tmp_path / "a", ExportOptions())
    b = export_all(Report.from_dict(rep), tmp_path / "b", ExportOptions())
    assert a["model.ifc"].read_bytes() == b["model.ifc"].read_bytes()
    import ifcopenshell

    ids = [e.GlobalId for e in ifcopenshell.open(str(a["model.ifc"])).by_type("IfcRoot")]
    assert len(set(ids)) == len(ids)


def test_committed_templates_are_current(tmp_path):
    """ifc_templates/ holds exactly what the generator writes (regenerate: hbim-symmetry templates)."""
    from service.ifc_templates import write_templates

    ifc_p, ids_p = write_templates(tmp_path)
    assert ifc_p.read_text() == (TEMPLATE_DIR / ifc_p.name).read_text()
    assert ids_p.read_text() == (TEMPLATE_DIR / ids_p.name).read_text()
    f = build_template_file()
    by = {(t.Name, t.ApplicableEntity): t for t in f.by_type("IfcPropertySetTemplate")}
    for on, entity in (("building", "IfcBuilding"), ("axis", "IfcBuildingElementProxy"), ("wall", "IfcWall")):
        assert [(t.Name, t.PrimaryMeasureType) for t in by[("Pset_HBIMSymmetry", entity)].HasPropertyTemplates] == [
            (p.name, p.measure) for p in props(on)]
        assert [(t.Name, t.PrimaryMeasureType) for t in by[("Pset_HBIMSymmetryUncertainty", entity)].HasPropertyTemplates] \
            == [(p.name, p.measure) for p in sigma_props(on)]
