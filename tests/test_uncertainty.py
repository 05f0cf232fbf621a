"""The uncertainty of every number (spec section 19).

Honest: over every quantity of a tower, z = (estimate - truth) / sigma has an RMS within
0.6-1.6 and fewer than 1 % beyond |z| = 4, on realistic TLS and ALS scans of N = 6, 8 and 12
towers. And it is what it says: the spread of each estimate over 20 re-scans of one tower
(the same layout, new points and noise) agrees with its reported sigma within 30 %.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from tolerances import calibration

from analysis import simulate as ss
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.quantities import at
from analysis.simulate import synthetic as sy
from analysis.simulate.truth import truth as truth_of

CALIBRATION = ["tls-stations", "hexagon-combined", "dodecagon-combined", "als-dense", "hexagon-als", "dodecagon-als"]
Z_RMS = (0.6, 1.6)
Z_BEYOND_4 = 0.01
RESCANS = 20
SPREAD_RATIO = (0.7, 1.3)  # spread over the re-scans / reported sigma, pooled per quantity


@pytest.mark.parametrize("name", CALIBRATION)
def test_sigmas_are_honest_on_realistic_scans(scans, name):
    syn, truth, _ = scans.scan(name)
    rms, beyond, per_key = calibration(scans.report(name, False), truth)
    assert Z_RMS[0] <= rms <= Z_RMS[1], (name, rms, per_key)
    assert beyond < Z_BEYOND_4, (name, beyond, per_key)


def test_sigmas_are_honest_on_the_presets():
    for preset, sensor in (("gediminas", "tls"), ("hexagon", "als")):
        spec, _ = sy.preset(preset)
        syn = sy.generate(spec, (sy.Sampling.als if sensor == "als" else sy.Sampling.tls)())
        rep = analyze(syn.points, AnalysisParams(n_sides=spec.n_sides, segment_bounds=tuple(spec.bounds))).to_dict()
        rms, beyond, per_key = calibration(rep, truth_of(syn))
        assert Z_RMS[0] <= rms <= Z_RMS[1] and beyond < Z_BEYOND_4, (preset, sensor, rms, beyond, per_key)


def _estimates(rep: dict):
    """(element, key) -> (value, sigma) of every scalar estimate of a report."""
    out = {}

    def put(level, obj, tag):
        for q in at(level):
            if q.sigma and q.size == 1 and obj.get(q.key) is not None and obj.get(q.sigma_key) is not None:
                out[(tag, q.key, q.wraps)] = (obj[q.key], obj[q.sigma_key])

    put("tower", rep, "tower")
    for s in rep["segments"]:
        put("axis", s["axis"], f"s{s['index']}")
        for w in s["walls"]:
            put("wall", w, f"s{s['index']}w{w['eta']}")
    return out


@pytest.fixture(scope="module")
def rescans():
    """20 re-scans of one realistic hexagonal tower: the same stations and scene, new points."""
    spec, _ = sy.preset("hexagon")
    scene, sensor = ss.Scene(ground_radius_m=6.0), ss.TLS(stations=5, density_10m=800.0)
    params = AnalysisParams(n_sides=6, segment_bounds=tuple(spec.bounds))
    return [
        _estimates(analyze(ss.simulate(spec, dataclasses.replace(scene, draw=k), sensor).points, params).to_dict())
        for k in range(RESCANS)
    ]


def test_sigma_is_the_spread_of_a_rescan(rescans):
    pooled: dict[str, list] = {}
    for key in rescans[0]:
        vals = np.array([r[key][0] for r in rescans if key in r])
        sigs = np.array([r[key][1] for r in rescans if key in r])
        if len(vals) < RESCANS:
            continue
        dev = (vals - vals[0] + 180.0) % 360.0 - 180.0 if key[2] else vals - vals.mean()
        pooled.setdefault(key[1], []).append((np.var(dev, ddof=1), np.mean(sigs**2)))
    ratios = {k: float(np.sqrt(np.mean([a for a, _ in v]) / np.mean([b for _, b in v]))) for k, v in pooled.items()}
    assert len(ratios) >= 20, ratios
    bad = {k: round(r, 2) for k, r in ratios.items() if not SPREAD_RATIO[0] <= r <= SPREAD_RATIO[1]}
    assert not bad, (bad, ratios)


def test_every_estimate_has_a_positive_sigma_and_the_report_is_reproducible():
    spec, _ = sy.preset("hexagon")
    syn = sy.generate(spec, sy.Sampling.tls(density=600.0))
    params = AnalysisParams(n_sides=6, segment_bounds=tuple(spec.bounds))
    a = analyze(syn.points, params)
    assert a.to_json() == analyze(syn.points.copy(), params).to_json()
    rep = a.to_dict()
    assert rep["uncertainty_method"] and "bootstrap" in rep["uncertainty_method"]
    for (tag, key, _), (_value, sigma) in _estimates(rep).items():
        assert sigma > 0, (tag, key)
    for s in rep["segments"]:
        for w in s["walls"]:
            assert all(v > 0 for v in w["plane_sigma"])


def test_uncertainty_off_writes_no_sigma():
    spec, _ = sy.preset("hexagon")
    syn = sy.generate(spec, sy.Sampling.tls(density=600.0))
    rep = analyze(syn.points, AnalysisParams(n_sides=6, segment_bounds=tuple(spec.bounds), uncertainty="off")).to_dict()
    assert rep["uncertainty_method"] is None
    assert rep["cardinal_angle_deg_sigma"] is None
    for s in rep["segments"]:
        assert s["axis"]["dv_deg_sigma"] is None and all(w["dz_top_left_m_sigma"] is None for w in s["walls"])
