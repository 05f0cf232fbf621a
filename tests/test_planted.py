"""Planted parameters of a perfectly regular tower, recovered without the truth code.

For a tower with no per-wall perturbation the spec quantities follow from the planted lean,
taper, rotation and offset in closed form, so this checks the pipeline (and the synthetic
truth) against plain geometry rather than against itself."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import angle_diff

from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.simulate import synthetic as sy
from analysis.simulate.truth import truth as truth_of

ROT, TILT, TILT_AZ, TAPER, OFFSET = 10.0, 0.3, 40.0, 0.8, (0.02, -0.03)


@pytest.fixture(scope="module")
def planted():
    spec = sy.TowerSpec(
        n_sides=8,
        rotation_deg=ROT,
        segments=(
            sy.SegmentSpec(5.0, 5.2, TAPER, TILT, TILT_AZ),
            sy.SegmentSpec(4.0, 4.8, TAPER, TILT, TILT_AZ, OFFSET),
        ),
    )
    syn = sy.generate(spec, sy.Sampling.tls(seed=3))
    rep = analyze(syn.points, AnalysisParams(segment_bounds=tuple(spec.bounds))).to_dict()
    return syn, rep, truth_of(syn)


def test_orientation_and_axis(planted):
    syn, rep, tr = planted
    assert rep["cardinal_angle_deg"] == pytest.approx(ROT, abs=0.01)
    for seg in rep["segments"]:
        ax = seg["axis"]
        assert ax["dv_deg"] == pytest.approx(TILT, abs=0.005)
        # lean at math azimuth TILT_AZ, turned by -theta, then measured clockwise from north
        assert angle_diff(ax["hz_deg"], 90.0 - (TILT_AZ - ROT)) < 2.0
        assert ax["dl_mm_per_m"] == pytest.approx(1000 * math.tan(math.radians(TILT)), abs=0.1)
    # the truth code agrees with the closed form too
    assert tr["cardinal_angle_deg"] == pytest.approx(ROT, abs=1e-9)
    assert tr["segments"][0]["axis"]["dv_deg"] == pytest.approx(TILT, abs=1e-3)


def test_walls_of_a_regular_frustum(planted):
    syn, rep, _ = planted
    for seg in rep["segments"]:
        assert [w["label"] for w in seg["walls"]] == ["E", "NE", "N", "NW", "W", "SW", "S", "SE"]
        for w in seg["walls"]:
            assert w["dn_deg"] == pytest.approx(TAPER, abs=0.02)
            assert angle_diff(w["ds_deg"], 0.0) < 3.0  # leans straight inward
            for k in ("dl_bot_m", "dl_top_m", "dm_bot_m", "dm_top_m", "dz_bot_left_m", "dz_top_right_m"):
                assert abs(w[k]) < 0.003, (k, w[k])


def test_transition_is_the_planted_offset(planted):
    syn, rep, _ = planted
    (t,) = rep["transitions"]
    c, s = math.cos(math.radians(-ROT)), math.sin(math.radians(-ROT))
    expect = [1000 * (c * OFFSET[0] - s * OFFSET[1]), 1000 * (s * OFFSET[0] + c * OFFSET[1]), 0.0]
    assert np.allclose(t["t_mm"], expect, atol=1.0)


def test_reference_prism(planted):
    syn, rep, _ = planted
    # circumradius of the bottom polygon: apothem / cos(pi/8), rounded up to 0.5 m
    r_true = 5.2 / math.cos(math.pi / 8)
    assert rep["reference_radius_m"] == math.ceil(r_true / 0.5) * 0.5
    assert rep["side_length_m"] == pytest.approx(2 * rep["reference_radius_m"] * math.sin(math.pi / 8))
    assert rep["apothem_m"] == pytest.approx(rep["reference_radius_m"] * math.cos(math.pi / 8))
