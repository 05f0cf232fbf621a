"""Incomplete walls (spec section 20): coverage and status of every wall, imputed
planes from the regular polygon, the IFC and USD fields, and a clear failure when too few walls
of a segment are seen to imply the rest."""

from __future__ import annotations

import ifcopenshell
import ifcopenshell.util.element as ue
import numpy as np
import pytest
from pxr import Usd

from analysis import simulate as ss
from analysis.errors import HiddenWallsError
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.results import Report
from service.export import export_all
from service.export.options import ExportOptions


def _run(walls, segment=1, partial=None):
    spec, scene, sensor = ss.hidden_walls(walls, segment)
    if partial is not None:  # a wall seen on its lowest fifth only
        scene = ss.Scene(hidden=(*scene.hidden, ss.Hidden(segment, partial, v=(0.2, 1.0))), seed=scene.seed)
    syn = ss.simulate(spec, scene, sensor)
    return syn, analyze(syn.points, AnalysisParams(segment_bounds=tuple(spec.bounds)))


@pytest.fixture(scope="module")
def one_hidden():
    return _run((3,))


def _wall(rep: Report, seg: int, status: str):
    return [w for w in rep.segments[seg].walls if w.status == status]


def test_one_hidden_wall_is_imputed_and_flagged(one_hidden, tmp_path):
    syn, rep = one_hidden
    imputed = _wall(rep, 1, "imputed")
    assert len(imputed) == 1 and imputed[0].coverage < 0.05
    assert all(w.status == "measured" for s in rep.segments for w in s.walls if w is not imputed[0])
    w = imputed[0]
    assert w.rms_m is None and w.inliers == 0
    # its sigmas are the implied plane's: the scatter of a wall about the polygon, not zero,
    # and larger than a measured wall's
    measured = _wall(rep, 1, "measured")
    assert w.dn_deg_sigma > 3 * np.median([m.dn_deg_sigma for m in measured])
    assert w.dz_bot_left_m_sigma > 3 * np.median([m.dz_bot_left_m_sigma for m in measured])
    warned = [x for x in rep.warnings if x.code == "wall_imputed"]
    assert [(x.segment, x.wall) for x in warned] == [(2, w.eta)] and w.label in warned[0].message
    # IFC and USD say so too
    paths = export_all(rep, tmp_path, ExportOptions(datasheet_pdf="off"), points=syn.points)

    f = ifcopenshell.open(str(paths["model.ifc"]))
    statuses = {el.Name: ue.get_psets(el)["Pset_HBIMSymmetry"] for el in f.by_type("IfcWall")}
    assert statuses[f"Wall 2-{w.label}"]["MeasurementStatus"] == "imputed"
    assert statuses[f"Wall 2-{w.label}"]["Coverage"] == pytest.approx(w.coverage)
    assert sum(p["MeasurementStatus"] == "imputed" for p in statuses.values()) == 1
    stage = Usd.Stage.Open(str(paths["scene.usda"]))
    prim = stage.GetPrimAtPath(f"/Tower/Segment_2/Walls/Wall_{w.eta}")
    assert prim.GetAttribute("hbim:status").Get() == "imputed"


def test_two_hidden_walls_still_work():
    _, rep = _run((2, 5))
    assert len(_wall(rep, 1, "imputed")) == 2
    assert len([x for x in rep.warnings if x.code == "wall_imputed"]) == 2


def test_a_partly_seen_wall_is_partial():
    _, rep = _run((), partial=6)
    part = _wall(rep, 1, "partial")
    assert len(part) == 1 and 0.05 <= part[0].coverage < 0.5
    assert part[0].rms_m is not None and part[0].inliers > 0
    assert any(x.code == "wall_partial" and x.wall == part[0].eta for x in rep.warnings)


def test_half_the_walls_hidden_fails_naming_them():
    with pytest.raises(HiddenWallsError) as exc:
        _run((0, 1, 2, 3))
    msg = exc.value.message
    assert "segment 2" in msg and "at least 5 of the 8" in msg
    assert msg.count("deg (") == 4  # the four walls, by azimuth and compass name
