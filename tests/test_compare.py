"""Comparison of two analyses (spec section 15)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.compare.c2c import c2c_nn
from analysis.compare.differences import compare_reports
from analysis.errors import InputError
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.results import Report


def test_a_report_against_itself_is_zero(analysed):
    _, _, rep = analysed("gediminas", "tls")
    cmp = compare_reports(Report.from_dict(rep), Report.from_dict(rep))
    assert cmp["cardinal_angle_deg"] == 0

    def diffs(d):
        return [v for k, v in d.items() if k not in ("eta", "label") and not k.endswith(("_sigma", "_significant"))]

    for s in cmp["segments"]:
        assert all(v in (0.0, None) for v in diffs(s["axis"]))
        for w in s["walls"]:
            assert all(v in (0.0, None) for v in diffs(w))
        assert all(st["mean_abs"] in (0.0, None) for st in s["walls_summary"].values())


def test_tls_against_als_of_one_tower(analysed):
    syn_t, tr, tls = analysed("gediminas", "tls")
    syn_a, _, als = analysed("gediminas", "als")
    cmp = compare_reports(Report.from_dict(tls), Report.from_dict(als))
    assert abs(cmp["cardinal_angle_deg"]) < 0.05
    for s in cmp["segments"]:
        assert abs(s["axis"]["dv_deg"]) < 0.05
        assert s["walls_summary"]["dn_deg"]["mean_abs"] < 0.1
        assert s["walls_summary"]["dl_bot_m"]["n"] == 8
    c2c = c2c_nn(syn_t.points, Report.from_dict(tls), syn_a.points, Report.from_dict(als)).stats
    assert c2c["from"] == "b" and c2c["points"] == len(syn_a.points)
    assert c2c["fraction_within"] > 0.75 and c2c["median_m"] < 0.03


def test_harmonization_undoes_a_rigid_motion(analysed):
    """The same cloud moved and turned: in their cardinal frames the two copies coincide."""
    syn, _, rep = analysed("hexagon", "tls")
    a = np.radians(5.0)
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    centre = np.array([*syn.spec.origin[:2], 0.0])
    moved = (syn.points - centre) @ rot.T + centre + [12.0, -7.0, 3.0]
    rep2 = analyze(moved, AnalysisParams(n_sides=6, segment_bounds=tuple(syn.spec.bounds + 3.0)))
    c2c = c2c_nn(syn.points, Report.from_dict(rep), moved, rep2).stats
    assert c2c["fraction_within"] > 0.99 and c2c["median_m"] < 0.002


def test_different_structures_are_refused(analysed):
    _, _, octo = analysed("gediminas", "tls")
    _, _, hexa = analysed("hexagon", "als")
    with pytest.raises(InputError, match="N = 8"):
        compare_reports(Report.from_dict(octo), Report.from_dict(hexa))
