"""IFC4 and USD exports checked by independent tools (issue: IFC4 with Pset_HBIMSymmetry and a
USD scene; federate, clash-check, re-link): ifcopenshell.validate --rules, ifctester
with our IDS, web-ifc (node), the ifcopenshell geometry kernel (closed, outward, no shared
volume, quantities), pyproj, and pxr's UsdValidation."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import zipfile
from dataclasses import asdict, field, fields, make_dataclass, replace

import ifcopenshell
import ifcopenshell.geom
import ifcopenshell.util.element as ue
import ifcopenshell.validate
import numpy as np
import pytest
from contract import default_artifacts
from helpers import ROOT
from ifctester import ids
from pxr import Usd, UsdGeom, UsdShade
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.results import Report, WallResult
from service.export import colours, export_all
from service.export.georef import base_origin
from service.export.ifc.model import AXIS_COLOUR, IMPUTED_TRANSPARENCY
from service.export.ifc.pset import AXIS_OBJECT_TYPE, PROPS, props, sigma_props
from service.export.ifc.pset import values as pset_values
from service.export.ifc.templates import TEMPLATE_DIR, VIEW_DEFINITION, build_template_file, write_templates
from service.export.options import ExportOptions
from service.export.usd import AXIS_KEYS, IMPUTED_OPACITY, WALL_KEYS, validate_usd

WEBIFC = ROOT / "tests" / "webifc"
CASES = {
    "octagon": ("gediminas", "tls", ExportOptions(sensor="TLS")),
    "octagon-crs": ("gediminas", "tls", ExportOptions(sensor="TLS", crs="EPSG:3346")),
    "hexagon-crs": (
        "hexagon",
        "als",
        ExportOptions(sensor="ALS", crs="EPSG:3346", wall_thickness=0.8, colour_parameter="dl_bot_m"),
    ),
    "compliant-name": ("hexagon", "als", ExportOptions(pset_name="HBIM_Symmetry")),
}

# the model files are what most tests here read: their exports print no PDF
NO_PDF = ExportOptions(datasheet_pdf="off")


# the quick tier exports one case (the octagon); the other three are the validators' tier
@pytest.fixture(
    scope="module",
    params=[pytest.param(name, marks=() if name == "octagon" else pytest.mark.validators) for name in sorted(CASES)],
)
def export(analysed, request, tmp_path_factory):
    preset, sensor, opts = CASES[request.param]
    syn, _, rep = analysed(preset, sensor)
    out = tmp_path_factory.mktemp(request.param)
    # the model files are what these tests read: no PDF (test_compliant_name_everywhere prints one)
    paths = export_all(Report.from_dict(rep), out, replace(opts, datasheet_pdf="off"), points=syn.points)
    return rep, opts, paths


def _ifc(paths):

    return ifcopenshell.open(str(paths["model.ifc"]))


@pytest.mark.validators
def test_express_rules(export):
    rep, opts, paths = export
    res = subprocess.run(
        [sys.executable, "-m", "ifcopenshell.validate", "--rules", "--json", str(paths["model.ifc"])],
        capture_output=True,
        text=True,
        timeout=300,
    )
    issues = [json.loads(line) for line in res.stdout.splitlines() if line.strip().startswith("{")]
    assert res.returncode == 0 and not issues, (res.stdout[-2000:], res.stderr[-2000:])


def test_header_units_structure(export):
    rep, opts, paths = export
    f = _ifc(paths)
    assert f.schema == "IFC4"
    assert f.header.file_description.description == (f"ViewDefinition [{VIEW_DEFINITION}]",)
    assert VIEW_DEFINITION == "ReferenceView_V1.2"
    units = {u.UnitType: u for u in f.by_type("IfcUnitAssignment")[0].Units}
    assert units["LENGTHUNIT"].Name == "METRE" and units["LENGTHUNIT"].Prefix is None
    assert units["PLANEANGLEUNIT"].is_a("IfcConversionBasedUnit") and units["PLANEANGLEUNIT"].Name == "degree"
    assert len(f.by_type("IfcBuilding")) == 1 and len(f.by_type("IfcSite")) == 1
    storeys = f.by_type("IfcBuildingStorey")
    assert [s.Name for s in storeys] == [f"Segment {s['index']}" for s in rep["segments"]]
    # spec 16 (corrected): the origin is the tower's base, storey 1 at Elevation 0, each storey
    # at its height above the base (was: relative to the cloud's bounding-box centre)
    assert storeys[0].Elevation == 0.0
    for st, seg in zip(storeys, rep["segments"]):
        assert st.Elevation == pytest.approx(seg["z_bottom_m"] - rep["segments"][0]["z_bottom_m"], abs=1e-9)
        contained = [e for r in st.ContainsElements for e in r.RelatedElements]
        assert sum(e.is_a("IfcWall") for e in contained) == rep["n_sides"]
        assert sum(e.is_a("IfcBuildingElementProxy") and e.ObjectType == AXIS_OBJECT_TYPE for e in contained) == 1
    # local coordinates: nothing far from the origin
    for pt in f.by_type("IfcCartesianPoint"):
        assert max(abs(c) for c in pt.Coordinates) < 100
    for pl in f.by_type("IfcCartesianPointList3D"):
        assert np.abs(np.array(pl.CoordList)).max() < 100
    ctx = [
        c for c in f.by_type("IfcGeometricRepresentationContext") if not c.is_a("IfcGeometricRepresentationSubContext")
    ][0]
    origin = base_origin(Report.from_dict(rep))
    if opts.crs:
        (mc,) = f.by_type("IfcMapConversion")
        assert mc.TargetCRS.Name == opts.crs
        assert [mc.Eastings, mc.Northings, mc.OrthogonalHeight] == origin.tolist()
        assert (mc.XAxisAbscissa, mc.XAxisOrdinate, mc.Scale) == (1.0, 0.0, 1.0)
        crs = mc.TargetCRS
        assert crs.GeodeticDatum.startswith("Lithuania 1994") and crs.MapUnit.Name == "METRE"
        site = f.by_type("IfcSite")[0]
        assert len(site.RefLatitude) == 4 and site.RefElevation == origin[2]
    else:
        # spec 16 (corrected): north is the grid's +Y, never the cardinal orientation
        assert not f.by_type("IfcMapConversion")
        assert ctx.TrueNorth.DirectionRatios == (0.0, 1.0)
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

    get_values = get_values or pset_values
    typed = Report.from_dict(rep)
    exp = [
        (
            "IfcBuilding",
            None,
            get_values(
                "building",
                {
                    "report": typed,
                    "sensor": opts.sensor,
                    "version": typed.software["version"],
                    "origin": base_origin(typed),
                    "colour": (opts.colour_parameter, *colours.legend(typed, opts.colour_parameter)),
                },
            ),
        )
    ]
    trans = {t.lower: t for t in typed.transitions}
    for seg in typed.segments:
        exp.append(
            (
                "IfcBuildingElementProxy",
                f"Axis {seg.index}",
                get_values("axis", {"segment": seg, "transition": trans.get(seg.index)}),
            )
        )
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


def test_ids_passes_and_catches_broken_copies(export, tmp_path):

    rep, opts, paths = export
    spec_path = (
        TEMPLATE_DIR / "Pset_HBIMSymmetry.ids"
        if opts.pset_name == "Pset_HBIMSymmetry"
        else paths[f"{opts.pset_name}.ids"]
    )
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
    pset = next(
        p
        for p in h.by_type("IfcPropertySet")
        if p.Name == opts.pset_name and any(x.Name == "WallLabel" for x in p.HasProperties)
    )
    pset.HasProperties = [x for x in pset.HasProperties if x.Name != "NormalDeviation"]
    doc = ids.open(str(spec_path))
    doc.validate(h)
    assert not all(s.status for s in doc.specifications)


# Two convex solids whose largest inscribed ball (Chebyshev radius) in their intersection is
# below this share at most a slab 2 * CHEBYSHEV_EPS_M thick: with wall faces under 100 m^2 that
# is < 2e-7 m^3, well inside the 1e-6 m^3 bound of the overlap test.
CHEBYSHEV_EPS_M = 1e-9
OVERLAP_MAX_M3 = 1e-6
QUANTITY_REL = 1e-3  # Width and volumes against the kernel's solid: 0.1 %


def _kernel_shapes(f):
    """{element name: (verts (V, 3) world, triangles (T, 3))} from the ifcopenshell kernel."""

    settings = ifcopenshell.geom.settings()
    settings.set("use-world-coords", True)
    out = {}
    for el in f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy"):
        shape = ifcopenshell.geom.create_shape(settings, el)
        out[el.Name] = (np.array(shape.geometry.verts).reshape(-1, 3), np.array(shape.geometry.faces).reshape(-1, 3))
    return out


def _mesh_volume(v, tri) -> float:
    return float(np.einsum("ij,ij->i", v[tri[:, 0]], np.cross(v[tri[:, 1]], v[tri[:, 2]])).sum() / 6)


def _intersection_volume(va, vb) -> float:
    """Volume (m^3) shared by the convex hulls of two vertex sets: the half-space intersection
    of both hulls' faces around its Chebyshev centre (scipy), 0 when it has no interior."""

    hs = np.vstack([ConvexHull(va).equations, ConvexHull(vb).equations])  # A x + b <= 0
    a, b = hs[:, :3], hs[:, 3]
    res = linprog(
        [0, 0, 0, -1],
        A_ub=np.hstack([a, np.linalg.norm(a, axis=1)[:, None]]),
        b_ub=-b,
        bounds=[(None, None)] * 3 + [(0, None)],
    )
    if res.status != 0 or res.x[3] < CHEBYSHEV_EPS_M:
        return 0.0
    return float(ConvexHull(HalfspaceIntersection(hs, res.x[:3]).intersections).volume)


def test_geometry_kernel_closes_every_solid(export):
    rep, opts, paths = export
    shapes = _kernel_shapes(_ifc(paths))
    assert len(shapes) == len(rep["segments"]) * (rep["n_sides"] + 1)
    for name, (v, tri) in shapes.items():
        assert len(tri) >= 4, name
        # closed: after welding coincident vertices every edge has exactly two triangles
        key = np.round(v / 1e-6).astype(np.int64)
        _, weld = np.unique(key, axis=0, return_inverse=True)
        t = weld.ravel()[tri]
        edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        _, counts = np.unique(edges, axis=0, return_counts=True)
        assert (counts == 2).all(), name
        assert _mesh_volume(v, tri) > 0, name  # outward orientation


def test_wall_solids_form_a_ring_without_shared_volume(export):
    """Spec 16: the walls of a segment meet on the bisector planes of their corners. Per pair
    the kernel's solids share < 1e-6 m^3, and the walls fill the ring between the outer and
    the inner frustum exactly (no gap, since the inner faces meet)."""

    rep, opts, paths = export
    shapes = _kernel_shapes(_ifc(paths))
    worst = 0.0
    for seg in rep["segments"]:
        walls = [shapes[f"Wall {seg['index']}-{w['label']}"] for w in seg["walls"]]
        for v, tri in walls:  # each wall solid is convex: its hull is itself
            assert ConvexHull(v).volume == pytest.approx(_mesh_volume(v, tri), rel=1e-9)
        for j in range(len(walls)):
            for k in range(j + 1, len(walls)):
                worst = max(worst, _intersection_volume(walls[j][0], walls[k][0]))
        allv = np.unique(np.round(np.vstack([v for v, _ in walls]), 9), axis=0)  # the kernel repeats vertices
        hull = ConvexHull(allv)
        inner = np.delete(allv, hull.vertices, axis=0)
        ring = hull.volume - ConvexHull(inner).volume
        assert sum(_mesh_volume(v, t) for v, t in walls) == pytest.approx(ring, rel=1e-6), seg["index"]
    assert worst < OVERLAP_MAX_M3, worst


def test_wall_quantities_equal_the_kernels_solid(export):

    rep, opts, paths = export
    f = _ifc(paths)
    shapes = _kernel_shapes(f)
    origin = base_origin(Report.from_dict(rep))
    planes = {f"Wall {s['index']}-{w['label']}": w["plane"] for s in rep["segments"] for w in s["walls"]}
    for wall in f.by_type("IfcWall"):
        ps = ue.get_psets(wall)
        assert ps["Pset_WallCommon"]["IsExternal"] is True
        q = ps["Qto_WallBaseQuantities"]
        assert 0.5 < q["Height"] < 20 and 0.5 < q["Length"] < 20
        assert q["GrossSideArea"] == pytest.approx(q["Height"] * q["Length"], rel=0.05)
        v, tri = shapes[wall.Name]
        vol = _mesh_volume(v, tri)
        assert q["GrossVolume"] == pytest.approx(vol, rel=QUANTITY_REL)
        assert q["NetVolume"] == pytest.approx(vol, rel=QUANTITY_REL)
        # Width: how far the solid reaches inside the fitted (outer) plane
        pl = np.array(planes[wall.Name])
        depth = -(v @ pl[:3] + pl[3] + pl[:3] @ origin)
        assert depth.min() == pytest.approx(0.0, abs=1e-6)
        assert q["Width"] == opts.wall_thickness
        assert depth.max() == pytest.approx(q["Width"], rel=QUANTITY_REL)


def test_presentation_styles_layers_material(export):
    """Every wall has a surface style from the colour map, axes the fixed axis colour; layers
    and the material (spec 16), read back by ifcopenshell's own geometry kernel."""

    rep, opts, paths = export
    f = _ifc(paths)
    typed = Report.from_dict(rep)
    rng = colours.legend(typed, opts.colour_parameter)
    walls = {f"Wall {s.index}-{w.label}": w for s in typed.segments for w in s.walls}
    settings = ifcopenshell.geom.settings()
    for el in f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy"):
        shape = ifcopenshell.geom.create_shape(settings, el)
        (mat,) = {tuple(round(c, 6) for c in m.diffuse.components) for m in shape.geometry.materials}
        want = (
            colours.srgb(colours.wall_t(walls[el.Name], opts.colour_parameter, rng))
            if el.is_a("IfcWall")
            else AXIS_COLOUR
        )
        assert mat == pytest.approx(want, abs=1e-6), el.Name
    layers = {la.Name: la for la in f.by_type("IfcPresentationLayerAssignment")}
    assert set(layers) == {"HBIM-Walls", "HBIM-Axes"}
    assert len(layers["HBIM-Walls"].AssignedItems) == len(f.by_type("IfcWall"))
    for wall in f.by_type("IfcWall"):
        assert ue.get_material(wall).Name == "Masonry (scanned outer surface)"
    b = ue.get_psets(f.by_type("IfcBuilding")[0])[opts.pset_name]
    assert (b["ColourParameter"], b["ColourMin"], b["ColourMax"]) == (opts.colour_parameter, *rng)


@pytest.mark.validators
def test_web_ifc_reads_every_property_and_meshes_everything(export):
    if shutil.which("node") is None or not (WEBIFC / "node_modules" / "web-ifc").is_dir():
        pytest.fail("web-ifc is not installed: run `make setup` (npm ci in tests/webifc)")
    rep, opts, paths = export
    res = subprocess.run(
        ["node", str(WEBIFC / "read_ifc.js"), str(paths["model.ifc"])], capture_output=True, text=True, timeout=300
    )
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

    typed = Report.from_dict(rep)
    rng = colours.legend(typed, opts.colour_parameter)
    walls = {f"Wall {s.index}-{w.label}": w for s in typed.segments for w in s.walls}
    for el in f.by_type("IfcWall") + f.by_type("IfcBuildingElementProxy"):
        assert data["meshes"].get(el.GlobalId, 0) >= 4, el.Name
        # the surface styles, as web-ifc reads them
        want = (
            colours.srgb(colours.wall_t(walls[el.Name], opts.colour_parameter, rng))
            if el.is_a("IfcWall")
            else AXIS_COLOUR
        )
        assert data["colours"][el.GlobalId] == pytest.approx([*want, 1.0], abs=1e-6), el.Name


def test_usd_attributes_equal_the_report_and_validate(export):

    rep, opts, paths = export
    for p in (paths["scene.usda"], paths["scene.usdz"]):
        assert validate_usd(p) == [], p
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Z"
    assert stage.GetDefaultPrim().GetPath() == "/Tower"
    o = base_origin(Report.from_dict(rep))
    tower = stage.GetPrimAtPath("/Tower")
    assert np.array(tower.GetAttribute("hbim:local_origin").Get()) == pytest.approx(o, abs=0)
    assert tower.GetAttribute("hbim:crs").Get() == opts.crs  # None (unauthored) without a CRS

    def local(k, v):
        """Spec 17: coordinates on the stage are in the IFC's local frame (the report's are F0)."""
        if k in ("bottom", "top") and v is not None:
            return (np.array(v) - o).tolist()
        if k == "plane":
            return [*v[:3], v[3] + float(np.dot(v[:3], o))]
        return v

    def same(attr, v, where):
        got = attr.Get()
        if v is None:
            assert not attr.HasAuthoredValue(), where
        elif isinstance(v, str):
            assert got == v, where
        elif isinstance(v, (list, tuple)):
            assert np.allclose(np.array(got, dtype=float), v, rtol=1e-12, atol=1e-9), where
        else:
            assert got == pytest.approx(v, rel=1e-12, abs=1e-15), where

    ifc_ids = {el.Name: el.GlobalId for el in _ifc(paths).by_type("IfcElement")}
    for seg in rep["segments"]:
        ax = stage.GetPrimAtPath(f"/Tower/Segment_{seg['index']}/Axis")
        assert ax.IsA(UsdGeom.BasisCurves)
        for k in AXIS_KEYS:
            same(ax.GetAttribute(f"hbim:{k}"), local(k, seg["axis"][k]), (seg["index"], k))
        assert ax.GetAttribute("hbim:ifc_global_id").Get() == ifc_ids[f"Axis {seg['index']}"]
        for w in seg["walls"]:
            prim = stage.GetPrimAtPath(f"/Tower/Segment_{seg['index']}/Walls/Wall_{w['eta']}")
            assert prim.IsA(UsdGeom.Mesh)
            for k in WALL_KEYS:
                same(prim.GetAttribute(f"hbim:{k}"), local(k, w[k]), (seg["index"], w["eta"], k))
            assert len(UsdGeom.Mesh(prim).GetDisplayColorAttr().Get()) == 1
            assert prim.GetAttribute("hbim:ifc_global_id").Get() == ifc_ids[f"Wall {seg['index']}-{w['label']}"]
    for t in rep["transitions"]:
        prim = stage.GetPrimAtPath(f"/Tower/Transitions/T_{t['lower']}_{t['upper']}")
        same(prim.GetAttribute("hbim:t_mm"), t["t_mm"], "t_mm")
    cloud = UsdGeom.Points(stage.GetPrimAtPath("/Tower/Cloud"))
    assert 0 < len(cloud.GetPointsAttr().Get()) <= 100_000


def _surface(prim):
    """The UsdPreviewSurface shader of the material bound to ``prim``."""

    mat, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    assert mat, prim.GetPath()
    shader = mat.ComputeSurfaceSource()[0]
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface", prim.GetPath()
    return shader


def test_usd_materials_and_extents(export):
    """Spec 17: UsdPreviewSurface materials on every wall, axis, transition and the prism (its
    translucency as opacity), the wall colour the IFC's in linear RGB; every Mesh and
    BasisCurves has an authored extent that holds its points (and the curve widths)."""

    rep, opts, paths = export
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    typed = Report.from_dict(rep)
    rng = colours.legend(typed, opts.colour_parameter)
    for seg in typed.segments:
        for w in seg.walls:
            sh = _surface(stage.GetPrimAtPath(f"/Tower/Segment_{seg.index}/Walls/Wall_{w.eta}"))
            want = colours.linear_rgb(colours.wall_t(w, opts.colour_parameter, rng))
            assert tuple(sh.GetInput("diffuseColor").Get()) == pytest.approx(want, abs=1e-6)
            assert sh.GetInput("opacity").Get() == (0.4 if getattr(w, "status", "measured") == "imputed" else 1.0)
    assert _surface(stage.GetPrimAtPath("/Tower/ReferencePrism")).GetInput("opacity").Get() == pytest.approx(0.25)
    checked = 0
    for prim in stage.Traverse():
        if not (prim.IsA(UsdGeom.Mesh) or prim.IsA(UsdGeom.BasisCurves)):
            continue
        _surface(prim)
        g = UsdGeom.PointBased(prim)
        ext = np.array(g.GetExtentAttr().Get())
        assert g.GetExtentAttr().HasAuthoredValue() and ext.shape == (2, 3), prim.GetPath()
        pts = np.array(g.GetPointsAttr().Get())
        assert (pts >= ext[0] - 1e-6).all() and (pts <= ext[1] + 1e-6).all(), prim.GetPath()
        checked += 1
    assert checked == len(typed.segments) * (typed.n_sides + 1) + len(typed.transitions) + 1


def test_usdz_is_reproducible_and_holds_usdc(analysed, tmp_path):
    """Spec 17: the .usdz holds the stage as usdc (data 64-byte aligned, stored), and two runs
    give the same bytes."""

    syn, _, rep = analysed("hexagon", "als")
    a = export_all(Report.from_dict(rep), tmp_path / "a", NO_PDF, points=syn.points)["scene.usdz"]
    b = export_all(Report.from_dict(rep), tmp_path / "b", NO_PDF, points=syn.points)["scene.usdz"]
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as zf:
        (info,) = zf.infolist()
        assert info.filename == "scene.usdc" and info.compress_type == zipfile.ZIP_STORED
        assert zf.read(info).startswith(b"PXR-USDC")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra)
        assert start % 64 == 0
    assert validate_usd(a) == []


def test_compliant_name_everywhere(analysed, tmp_path):
    syn, _, rep = analysed("hexagon", "als")
    opts = ExportOptions(pset_name="HBIM_Symmetry", crs="EPSG:3346")
    paths = export_all(Report.from_dict(rep), tmp_path, opts, points=syn.points)
    assert set(paths) == default_artifacts("HBIM_Symmetry")
    for name, p in paths.items():
        if p.suffix in (".usdz", ".pdf"):
            continue
        if p.suffix == ".html":  # the IFC is inside as base64: the page names the set it reads
            assert "Pset_HBIMSymmetry" not in p.read_text().split('id="hbim-ifc"')[0], name
            continue
        assert "Pset_HBIMSymmetry" not in p.read_text(errors="replace"), name
    assert opts.pset_name in paths["model.ifc"].read_text()


def test_deterministic_global_ids(analysed, tmp_path):
    syn, _, rep = analysed("hexagon", "als")
    a = export_all(Report.from_dict(rep), tmp_path / "a", NO_PDF)
    b = export_all(Report.from_dict(rep), tmp_path / "b", NO_PDF)
    assert a["model.ifc"].read_bytes() == b["model.ifc"].read_bytes()

    ids = [e.GlobalId for e in ifcopenshell.open(str(a["model.ifc"])).by_type("IfcRoot")]
    assert len(set(ids)) == len(ids)


def test_committed_templates_are_current(tmp_path):
    """ifc_templates/ holds exactly what the generator writes (regenerate: hbim-symmetry templates)."""

    written = write_templates(tmp_path)
    assert len(written) == 4  # templates, IDS, Revit shared parameters, Revit import mapping
    for path in written:
        assert path.read_bytes() == (TEMPLATE_DIR / path.name).read_bytes(), path.name
    f = build_template_file()
    by = {(t.Name, t.ApplicableEntity): t for t in f.by_type("IfcPropertySetTemplate")}
    for on, entity in (("building", "IfcBuilding"), ("axis", "IfcBuildingElementProxy"), ("wall", "IfcWall")):
        assert [(t.Name, t.PrimaryMeasureType) for t in by[("Pset_HBIMSymmetry", entity)].HasPropertyTemplates] == [
            (p.name, p.measure) for p in props(on)
        ]
        assert [
            (t.Name, t.PrimaryMeasureType) for t in by[("Pset_HBIMSymmetryUncertainty", entity)].HasPropertyTemplates
        ] == [(p.name, p.measure) for p in sigma_props(on)]


def test_imputed_walls_are_translucent(analysed, tmp_path):
    """Spec 20: a wall whose status is "imputed" (no plane fitted from data) is drawn
    translucent in the IFC (surface style transparency) and the USD (material opacity). The
    report's WallResult gets ``status`` with the coverage step; a subclass plants it here."""

    _, _, rep = analysed("hexagon", "als")
    report = Report.from_dict(rep)
    if "status" in {f.name for f in fields(WallResult)}:
        Wall = WallResult
    else:
        Wall = make_dataclass(
            "Wall", [("status", str, field(default="measured"))], bases=(WallResult,), frozen=True, kw_only=True
        )
    seg = report.segments[0]
    walls = [Wall(**{**asdict(w), "status": "imputed" if w.eta == 2 else "measured"}) for w in seg.walls]
    report = replace(report, segments=[replace(seg, walls=walls), *report.segments[1:]])
    paths = export_all(report, tmp_path, NO_PDF)
    f = _ifc(paths)
    for wall in f.by_type("IfcWall"):
        (styled,) = wall.Representation.Representations[0].Items[0].StyledByItem
        shading = styled.Styles[0].Styles[0]
        want = IMPUTED_TRANSPARENCY if wall.Name == f"Wall 1-{walls[2].label}" else 0.0
        assert shading.Transparency == want, wall.Name
        assert ue.get_psets(wall)  # still a complete wall
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    for w in walls:
        op = _surface(stage.GetPrimAtPath(f"/Tower/Segment_1/Walls/Wall_{w.eta}")).GetInput("opacity").Get()
        assert op == pytest.approx(IMPUTED_OPACITY if w.eta == 2 else 1.0)
    assert validate_usd(paths["scene.usda"]) == []


def test_without_the_bootstrap_every_model_is_written_without_sigmas(tower, tmp_path):
    """uncertainty off: the report's sigmas are null, vectors included ([null, null, null]
    for an axis end); the IFC and the USD leave every absent sigma out instead of failing,
    and what they write validates."""
    syn, _ = tower("hexagon", "als", 7)
    params = AnalysisParams(n_sides=6, segment_bounds=tuple(syn.spec.bounds), uncertainty="off")
    rep = analyze(syn.points, params).to_dict()
    assert rep["segments"][0]["axis"]["bottom_sigma"] == [None, None, None]
    paths = export_all(Report.from_dict(rep), tmp_path, NO_PDF)
    f = _ifc(paths)
    logger = ifcopenshell.validate.json_logger()
    ifcopenshell.validate.validate(f, logger)
    assert logger.statements == []
    assert f.by_type("IfcWall") and all(ue.get_psets(w).get("Pset_HBIMSymmetry") for w in f.by_type("IfcWall"))
    for el in f.by_type("IfcProduct"):
        sigmas = ue.get_psets(el).get("Pset_HBIMSymmetryUncertainty", {})
        assert set(sigmas) <= {"id"}, (el.Name, sigmas)
    assert validate_usd(paths["scene.usda"]) == []
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    authored = {a.GetName() for p in stage.Traverse() for a in p.GetAttributes() if a.HasAuthoredValue()}
    assert not {a for a in authored if a.startswith("hbim:") and a.endswith("_sigma")}
    assert {"viewer.html", "datasheet.html"} <= set(paths)
