"""Placing and re-linking the IFC (spec 16): true north from pyproj's meridian
convergence, the local origin at the tower's base giving back the input coordinates, the
CRS taken from a LAS file, and GlobalIds that survive a re-scan (TLS vs ALS)."""

from __future__ import annotations

import dataclasses
import json
import math

import ifcopenshell
import ifcopenshell.util.element as ue
import laspy
import numpy as np
import pyproj
import pytest
from pxr import Usd

from analysis.errors import ParameterError
from analysis.results import Report
from service.cli import main
from service.export import export_all
from service.export.ifc.model import element_guid
from service.export.options import ExportOptions

ORIGIN_TOL_M = 1e-3  # spec: the base point's input coordinates back to 1 mm
NORTH_TOL = 1e-9  # TrueNorth components against pyproj's convergence
# the model files are what these tests read: no PDF
NO_PDF = ExportOptions(datasheet_pdf="off")
TLS_OPTS, ALS_OPTS = ExportOptions(sensor="TLS", datasheet_pdf="off"), ExportOptions(sensor="ALS", datasheet_pdf="off")


def _ifc(path):

    return ifcopenshell.open(str(path))


def _context(f):
    return next(
        c for c in f.by_type("IfcGeometricRepresentationContext") if not c.is_a("IfcGeometricRepresentationSubContext")
    )


def _building_props(f, pset_name="Pset_HBIMSymmetry"):

    return ue.get_psets(f.by_type("IfcBuilding")[0])[pset_name]


@pytest.fixture(scope="module")
def octagon_crs(analysed, tmp_path_factory):
    syn, _, rep = analysed("gediminas", "tls")
    out = tmp_path_factory.mktemp("octagon-crs")
    paths = export_all(Report.from_dict(rep), out, ExportOptions(crs="EPSG:3346", datasheet_pdf="off"))
    return rep, _ifc(paths["model.ifc"])


def test_true_north_is_pyprojs_meridian_convergence(octagon_crs):
    """TrueNorth = geographic north in model coordinates: the grid's +Y turned by pyproj's
    convergence at the origin; checked also by projecting a step due north."""

    rep, f = octagon_crs
    (mc,) = f.by_type("IfcMapConversion")
    crs = pyproj.CRS("EPSG:3346")
    lon, lat = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True).transform(mc.Eastings, mc.Northings)
    gamma = math.radians(pyproj.Proj(crs).get_factors(lon, lat).meridian_convergence)
    north = _context(f).TrueNorth.DirectionRatios
    assert north == pytest.approx((-math.sin(gamma), math.cos(gamma)), abs=NORTH_TOL)
    assert abs(math.degrees(gamma)) > 0.5  # the demo sits 1.3 deg east of LKS94's meridian: not trivial
    # an independent look: the grid direction of a short step along the meridian
    x1, y1 = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(lon, lat + 1e-5)
    step = np.array([x1 - mc.Eastings, y1 - mc.Northings])
    assert north == pytest.approx(step / np.linalg.norm(step), abs=1e-6)
    # the site's latitude and longitude are the origin's
    site = f.by_type("IfcSite")[0]
    dms = lambda v: v[0] + v[1] / 60 + v[2] / 3600 + v[3] / 3600e6  # noqa: E731
    assert dms(site.RefLatitude) == pytest.approx(lat, abs=1e-8)
    assert dms(site.RefLongitude) == pytest.approx(lon, abs=1e-8)
    assert _building_props(f)["CardinalOrientationAngle"] == pytest.approx(rep["cardinal_angle_deg"])


def test_local_origin_gives_back_the_base_point(octagon_crs):
    """Axis 1's bottom point in the model, plus LocalOriginX/Y/Z and through IfcMapConversion,
    is the report's P'_min in the input coordinates (to 1 mm); storey 1 at Elevation 0."""
    rep, f = octagon_crs
    axis1 = next(e for e in f.by_type("IfcBuildingElementProxy") if e.Name == "Axis 1")
    rep_axis = next(r for r in axis1.Representation.Representations if r.RepresentationIdentifier == "Axis")
    storey = next(s for s in f.by_type("IfcBuildingStorey") if s.Name == "Segment 1")
    assert storey.Elevation == 0.0
    local = np.array(rep_axis.Items[0].Points[0].Coordinates) + [0, 0, storey.Elevation]
    b = _building_props(f)
    origin = np.array([b["LocalOriginX"], b["LocalOriginY"], b["LocalOriginZ"]])
    want = np.array(rep["segments"][0]["axis"]["bottom"])
    assert np.abs(local + origin - want).max() < ORIGIN_TOL_M
    (mc,) = f.by_type("IfcMapConversion")
    c, s = mc.XAxisAbscissa, mc.XAxisOrdinate
    e = mc.Eastings + mc.Scale * (c * local[0] - s * local[1])
    n = mc.Northings + mc.Scale * (s * local[0] + c * local[1])
    assert np.abs(np.array([e, n, mc.OrthogonalHeight + local[2]]) - want).max() < ORIGIN_TOL_M
    assert np.abs(local[:2]).max() <= 0.005 + 1e-12  # the base point itself, to the centimetre rounding


def _ids(path) -> dict[tuple[str, str], str]:
    """{(class, name or owner/set): GlobalId} of every rooted entity with a readable role."""
    f = _ifc(path)
    out = {}
    for e in f.by_type("IfcRoot"):
        if e.is_a("IfcRelDefinesByProperties"):
            key = f"{e.RelatedObjects[0].Name}/{e.RelatingPropertyDefinition.Name}"
        elif e.is_a("IfcPropertySetDefinition"):
            key = f"{e.DefinesOccurrence[0].RelatedObjects[0].Name}/{e.Name}" if e.DefinesOccurrence else e.Name
        else:
            key = e.Name or ""
        out[(e.is_a(), key)] = e.GlobalId
    return out


def test_tls_and_als_scans_keep_every_global_id(analysed, tmp_path):
    """The same hexagon scanned by TLS and ALS (other extents, densities, noise): with the same
    tower_id every entity's GlobalId is the same; with the default tower_id too, since the two
    base points round to the same 10 m."""
    _, _, tls = analysed("hexagon", "tls")
    _, _, als = analysed("hexagon", "als")
    a, b = Report.from_dict(tls), Report.from_dict(als)
    assert np.abs(np.array(a.segments[0].axis.bottom) - als["segments"][0]["axis"]["bottom"]).max() < 0.5
    assert a.tower_id == b.tower_id  # the default
    for name, (ra, rb) in {
        "default": (a, b),
        "given": (
            dataclasses.replace(a, tower_id="Hexagon tower, Vilnius"),
            dataclasses.replace(b, tower_id="Hexagon tower, Vilnius"),
        ),
    }.items():
        ia = _ids(export_all(ra, tmp_path / f"{name}-tls", TLS_OPTS)["model.ifc"])
        ib = _ids(export_all(rb, tmp_path / f"{name}-als", ALS_OPTS)["model.ifc"])
        elements = {
            k
            for k in ia
            if k[0]
            in ("IfcWall", "IfcBuildingElementProxy", "IfcBuildingStorey", "IfcBuilding", "IfcSite", "IfcProject")
        }
        assert len(elements) == 2 * 7 + 2 + 3
        assert ia == ib, name
    # another tower gets other ids
    ic = _ids(export_all(dataclasses.replace(a, tower_id="another"), tmp_path / "other", NO_PDF)["model.ifc"])
    assert not set(ic.values()) & {v for k, v in ia.items() if k[0] == "IfcWall"}


def test_las_with_a_crs_is_georeferenced_without_the_option(tower, tmp_path):
    """A LAS file whose header names EPSG:3346 (a WKT VLR) gives IfcMapConversion and
    IfcProjectedCRS without --crs; --tower-id reaches the GlobalIds."""

    syn, _ = tower("hexagon", "als")
    header = laspy.LasHeader(point_format=3, version="1.4")
    header.scales, header.offsets = np.array([0.001] * 3), np.floor(syn.points.min(axis=0))
    header.add_crs(pyproj.CRS("EPSG:3346"))
    las = laspy.LasData(header)
    las.x, las.y, las.z = syn.points[:, 0], syn.points[:, 1], syn.points[:, 2]
    las.write(str(tmp_path / "scan.las"))
    bounds = ",".join(f"{z:.3f}" for z in syn.spec.bounds)
    out = tmp_path / "out"
    assert (
        main(
            [
                "analyze",
                str(tmp_path / "scan.las"),
                "--out",
                str(out),
                "--n-sides",
                "6",
                "--segment-bounds",
                bounds,
                "--tower-id",
                "T-1",
                "-q",
            ]
        )
        == 0
    )
    f = _ifc(out / "model.ifc")
    (mc,) = f.by_type("IfcMapConversion")
    assert mc.TargetCRS.Name == "EPSG:3346" and mc.TargetCRS.GeodeticDatum.startswith("Lithuania 1994")
    rep = Report.from_dict(json.loads((out / "report.json").read_text()))
    assert rep.tower_id == "T-1" and rep.input["crs"] == "EPSG:3346"
    wall = f.by_type("IfcWall")[0]
    assert wall.GlobalId == element_guid(rep, "IfcWall", wall.Name)

    assert Usd.Stage.Open(str(out / "scene.usda")).GetPrimAtPath("/Tower").GetAttribute("hbim:crs").Get() == "EPSG:3346"


def test_an_unusable_crs_in_the_input_leaves_the_origin_only(analysed, tmp_path):
    """A CRS code in the file that PROJ does not know: no map conversion, LocalOriginX/Y/Z still
    there, TrueNorth +Y; the same code given as the option is the user's error."""

    _, _, rep = analysed("hexagon", "als")
    report = dataclasses.replace(Report.from_dict(rep), input={**rep["input"], "crs": "EPSG:999999"})
    f = _ifc(export_all(report, tmp_path, NO_PDF)["model.ifc"])
    assert not f.by_type("IfcMapConversion") and _context(f).TrueNorth.DirectionRatios == (0.0, 1.0)
    assert _building_props(f)["LocalOriginX"] == pytest.approx(rep["segments"][0]["axis"]["bottom"][0], abs=0.005)
    with pytest.raises(ParameterError):
        ExportOptions(crs="EPSG:999999")
    with pytest.raises(ParameterError):
        ExportOptions(crs="EPSG:4326")  # geographic: the model needs a grid in metres
