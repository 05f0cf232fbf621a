"""Every spec quantity against the exact-plane truth of synthetic towers (issue table).

Towers: octagon (4 segments), hexagon (2), dodecagon (3); coordinates near (582000, 6061000);
ledges, windows, ground, roof and outliers; TLS-like towers are occluded (scanner stations,
range thinning, a hidden patch on the top segment)."""

from __future__ import annotations

import pytest
from helpers import angle_diff
from tolerances import TOL, errors

from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.simulate import synthetic as sy
from analysis.simulate.truth import truth as truth_of

CASES = [("gediminas", "tls"), ("gediminas", "als"), ("hexagon", "tls"), ("hexagon", "als"), ("dodecagon", "tls")]


@pytest.mark.parametrize("preset,sensor", CASES)
def test_every_quantity_within_tolerance(analysed, preset, sensor):
    syn, tr, rep = analysed(preset, sensor)
    assert rep["n_sides"] == syn.spec.n_sides
    assert rep["reference_radius_m"] == tr["reference_radius_m"]
    assert rep["side_length_m"] == pytest.approx(tr["side_length_m"], abs=1e-12)
    assert rep["apothem_m"] == pytest.approx(tr["apothem_m"], abs=1e-12)
    col = 0 if sensor == "tls" else 1
    worst = errors(rep, tr)
    failed = {k: (v, TOL[k][col]) for k, v in worst.items() if v > TOL[k][col]}
    assert not failed, f"{preset}/{sensor}: error > tolerance: {failed}"
    assert set(worst) >= set(TOL) - ({"hz_deg"} if all(s["axis"]["dv_deg"] < 0.05 for s in tr["segments"]) else set())


@pytest.mark.parametrize("preset,sensor", [("gediminas", "tls"), ("hexagon", "als"), ("dodecagon", "tls")])
def test_auto_segmentation_finds_the_steps(analysed, preset, sensor):
    syn, tr, rep = analysed(preset, sensor, auto=True)
    found = rep["segmentation"]["bounds_m"]
    true = syn.spec.bounds.tolist()
    assert rep["segmentation"]["mode"] == "auto"
    assert len(found) == len(true), (found, true)
    for zf, zt in zip(found[1:-1], true[1:-1]):
        assert abs(zf - zt) <= 0.05, (found, true)
    # the analysis on the found segments is still right where the bounds do not matter much
    assert angle_diff(rep["cardinal_angle_deg"], tr["cardinal_angle_deg"]) <= TOL["cardinal_angle_deg"][sensor == "als"]
    for se, st in zip(rep["segments"], tr["segments"]):
        assert abs(se["axis"]["dv_deg"] - st["axis"]["dv_deg"]) <= 2 * TOL["dv_deg"][sensor == "als"]


def _ngon(n: int, apothem: float):

    return sy.TowerSpec(
        n_sides=n,
        rotation_deg=7.0,
        jitter_azimuth_deg=0.2,
        jitter_apothem_m=0.01,
        segments=(
            sy.SegmentSpec(5.0, apothem, 0.5, 0.2, 60.0),
            sy.SegmentSpec(4.0, apothem - 0.35, 0.7, 0.1, 200.0, (0.01, 0.02)),
        ),
    )


@pytest.mark.many_sides
@pytest.mark.parametrize("n,apothem", [(3, 4.0), (4, 4.2), (5, 4.3), (16, 6.2)])
def test_other_numbers_of_sides(n, apothem):
    """Triangle, square, pentagon and 16-gon towers (TLS-like): every quantity in tolerance."""

    spec = _ngon(n, apothem)
    syn = sy.generate(spec, sy.Sampling.tls())
    rep = analyze(syn.points, AnalysisParams(n_sides=n, segment_bounds=tuple(spec.bounds))).to_dict()
    worst = errors(rep, truth_of(syn))
    failed = {k: (v, TOL[k][0]) for k, v in worst.items() if v > TOL[k][0]}
    assert not failed, failed


@pytest.mark.many_sides
def test_32_sides_runs_and_orients():
    """A 32-gon (1.4 m facets): neighbouring walls 11 deg apart. Orientation, axis and wall
    inclinations stay within the TLS tolerances; the edge quantities, which intersect nearly
    parallel planes, are ~1.2x the 8-gon tolerance (3.5 mm against 3 mm), so they are checked at
    that (stated) level."""

    spec = _ngon(32, 7.1)
    syn = sy.generate(spec, sy.Sampling.tls())
    rep = analyze(syn.points, AnalysisParams(n_sides=32, segment_bounds=tuple(spec.bounds))).to_dict()
    worst = errors(rep, truth_of(syn))
    for k in ("cardinal_angle_deg", "dv_deg", "dl_mm_per_m", "t_mm", "dn_deg", "ds_deg", "dz_m", "delta_deg"):
        assert worst[k] <= TOL[k][0], (k, worst[k])
    assert worst["dl_m"] <= 0.005 and worst["dm_m"] <= 0.003


@pytest.mark.many_sides
@pytest.mark.parametrize("seed", [7, 1])
def test_auto_makes_no_segment_under_a_metre_on_many_narrow_walls(seed):
    """A noisy ALS scan of a 16-gon (1.6 m walls): the profile also proposed a course 0.42 m
    under the ledge, which its walls confirmed, and auto made a third, 0.42 m segment, without a
    warning. A segment is at least 1 m tall: the weaker break is left out (and reported), the
    two true segments are found, their limits within 5 cm."""
    spec = _ngon(16, 4.0)
    syn = sy.generate(spec, sy.Sampling.als(seed=seed))
    rep = analyze(syn.points, AnalysisParams(n_sides=16)).to_dict()
    bounds = rep["segmentation"]["bounds_m"]
    assert len(bounds) == len(spec.bounds), bounds
    assert abs(bounds[1] - spec.bounds[1]) <= 0.05, bounds
    assert min(bounds[k + 1] - bounds[k] for k in range(len(bounds) - 1)) >= 1.0
    assert all(abs(z - spec.bounds[1]) < 1.0 for z in rep["segmentation"]["breaks_left_out_m"])
