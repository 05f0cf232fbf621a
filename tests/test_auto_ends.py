"""``auto`` never loses a segment in silence (issue 18): terrestrial surveys of a tall octagon
from 3-4 ground stations 22-30 m out (the top segment, 3 m, seen obliquely and at a fraction
of the density below it), at the scanner's density and at a half and a fifth of it, find
every segment, or say in an ``unanalysed_wall`` warning what they left out; a top segment
whose walls are unseen on most sides is left out with that warning instead of failing the
analysis. The other new classes (N = 4 and 5 leaning, curtain walls, the far and sparse
ground surveys) are in the scenarios' matrix (tests/test_realistic.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from analysis import simulate as ss
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.simulate.scenarios import ground_surveys

BOUND_TOL_M = 0.05  # the issue's, for interior bounds at the scanner's density
HALF, FIFTH = 750.0, 300.0  # density_10m of the sparser surveys (the scanner's: 1500)


def _analysed(spec, scene, sensor):
    syn = ss.simulate(spec, scene, sensor)
    return analyze(syn.points, AnalysisParams(n_sides=spec.n_sides))


def _found_or_warned(rep, spec) -> str:
    found = np.asarray(rep.segmentation["bounds_m"])
    if len(found) == len(spec.bounds):
        return "found"
    assert any(w.code == "unanalysed_wall" for w in rep.warnings), (found, [w.code for w in rep.warnings])
    return "warned"


@pytest.mark.parametrize("density", [None, HALF, FIFTH], ids=["scanner", "half", "fifth"])
def test_every_ground_survey_finds_the_top_or_says_so(density):
    kw = {} if density is None else {"density_10m": density}
    outcome = []
    for name, (spec, scene, sensor) in ground_surveys(**kw).items():
        rep = _analysed(spec, scene, sensor)
        outcome.append(_found_or_warned(rep, spec))
        found = np.asarray(rep.segmentation["bounds_m"])
        if density is None:
            assert len(found) == len(spec.bounds), (name, found)
            assert np.abs(found[1:-1] - spec.bounds[1:-1]).max() <= BOUND_TOL_M, (name, found)
    # measured: every survey finds all four segments, even at a fifth of the density
    assert outcome.count("found") == len(outcome)


def test_a_top_seen_from_one_side_is_left_out_with_a_warning():
    """Five of the top segment's eight walls hidden: too few to imply the rest (spec 20). With
    manual bounds that is an error; auto analyses the three segments below and warns."""
    spec, scene, sensor = ss.scenarios()["ground-far"]
    scene = replace(scene, hidden=tuple(ss.Hidden(3, j) for j in range(5)))
    rep = _analysed(spec, scene, sensor)
    assert np.allclose(rep.segmentation["bounds_m"], spec.bounds[:-1], atol=BOUND_TOL_M)
    (w,) = [w for w in rep.warnings if w.code == "unanalysed_wall"]
    assert "above the analysed top" in w.message and "unseen" in w.message and "segment 4" in w.message


def test_a_parapet_is_not_a_segment_but_is_named():
    """Wall points above the top on two walls only (a parapet's remains, scaffolding): not a
    segment; the warning gives the heights and the walls."""
    from analysis.detect.extent import beyond_end

    rng = np.random.default_rng(3)
    z = np.r_[rng.uniform(0, 10, 4000), rng.uniform(10.2, 11.5, 200)]
    wall = np.r_[rng.integers(0, 8, 4000), rng.choice([2, 3], 200)]
    b = beyond_end(z, wall, 8, 10.0, "top")
    assert b is not None and b.walls == (2, 3) and not b.is_segment(8, 1.0)
    assert b.reach == pytest.approx(11.5, abs=0.01) and b.total == 200
    full = beyond_end(z, np.r_[wall[:4000], rng.integers(0, 8, 200)], 8, 10.0, "top")
    assert full.is_segment(8, 1.0) and full.outer == pytest.approx(11.5, abs=0.1)


def test_a_window_under_a_transition_does_not_move_it():
    """The curtain-walls scene at another seed: windows in the third segment's walls, just
    under its top, stopped the half-density reading of 6 of 8 walls there, their step points
    agreed 0.5 m too low and auto put the transition at 133.01 m for 133.5 (every quantity of
    the top segment beyond its sigma, z RMS 12, no warning). Read across the windows, every
    interior bound is within 5 cm."""
    spec, scene, sensor = ss.scenarios()["curtain-walls"]
    rep = _analysed(spec, replace(scene, seed=scene.seed + 100), replace(sensor, seed=sensor.seed + 100))
    found = np.asarray(rep.segmentation["bounds_m"])
    assert len(found) == len(spec.bounds), found
    assert np.abs(found[1:-1] - spec.bounds[1:-1]).max() <= BOUND_TOL_M, found


def test_a_top_fixed_by_one_wall_is_as_uncertain_as_its_distance_to_the_next():
    """The sparse-top ground survey at another seed: one wall's top read 11 cm high (its
    sparse edge blurred by the roof) and fixed the tower's top alone, with a sigma of 3 mm
    (the floor: one wall has no scatter) and no warning; z of the top 36. One wall alone is
    now as uncertain as half its distance to the next wall's end: ``uncertain_end`` says so
    and the top's sigma covers its error."""
    spec, scene, sensor = ss.scenarios()["ground-sparse-top"]
    syn = ss.simulate(spec, replace(scene, seed=scene.seed + 200), replace(sensor, seed=sensor.seed + 200))
    rep = analyze(syn.points, AnalysisParams(n_sides=spec.n_sides))
    assert any(w.code == "uncertain_end" and "top" in w.message for w in rep.warnings), rep.warnings
    top = rep.segments[-1].axis
    assert abs(top.top[2] - spec.bounds[-1]) <= 4 * top.top_sigma[2], (top.top[2], top.top_sigma[2])
