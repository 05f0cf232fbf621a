"""The cross-check of auto bounds (issue 18): every auto analysis refits with each transition
moved up by its own sigma, and a quantity that moves beyond its sigma is named in an
``unstable_bounds`` warning with the transition. On a scan whose transitions are clean steps
nothing moves; with a transition known only to decimetres (its sigma forced up) the check
names it and what moved."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import simulate as ss
from analysis.params import AnalysisParams
from analysis.pipeline import analyze, stability


@pytest.fixture(scope="module")
def scan():
    spec, scene, sensor = ss.scenarios()["dodecagon-combined"]
    return spec, ss.simulate(spec, scene, sensor).points


def _unstable(rep):
    return [w for w in rep.warnings if w.code == "unstable_bounds"]


def test_clean_steps_are_stable(scan):
    spec, points = scan
    rep = analyze(points, AnalysisParams(n_sides=spec.n_sides))
    assert len(rep.segments) == len(spec.bounds) - 1
    assert _unstable(rep) == [], [w.message for w in _unstable(rep)]


def test_a_bound_known_to_decimetres_is_named_with_what_moved(scan, monkeypatch):
    spec, points = scan
    monkeypatch.setattr(stability, "transition_sigma", lambda plane, pts: 0.4)
    rep = analyze(points, AnalysisParams(n_sides=spec.n_sides))
    warned = _unstable(rep)
    assert {w.segment for w in warned} <= {1, 2} and warned, [w.message for w in rep.warnings]
    for w in warned:
        i = w.segment
        z = rep.segments[i - 1].z_top_m
        assert f"transition {i}-{i + 1} (auto, at {z:.3f} m)" in w.message
        assert "bound +400.0 mm" in w.message
        assert "sigma" in w.message and "segment_bounds" in w.message


def test_manual_bounds_and_no_bootstrap_are_not_checked(scan, monkeypatch):
    spec, points = scan
    monkeypatch.setattr(stability, "transition_sigma", lambda plane, pts: 0.4)
    manual = analyze(points, AnalysisParams(n_sides=spec.n_sides, segment_bounds=list(map(float, spec.bounds))))
    assert _unstable(manual) == []
    off = analyze(points, AnalysisParams(n_sides=spec.n_sides, uncertainty="off"))
    assert _unstable(off) == []


def test_a_transition_sigma_is_its_steps_scatter_over_their_count():
    up = np.array([0.0, 0.0, 1.0])
    z = np.array([0.0, 0.01, -0.01, 0.02, -0.02, 0.0, 0.01, -0.01])
    pts = np.c_[np.cos(np.arange(8)), np.sin(np.arange(8)), 5.0 + z]
    scatter = np.sqrt(np.sum(z**2) / (8 - 3))
    assert stability.transition_sigma((up, -5.0), pts) == pytest.approx(scatter / np.sqrt(8))
    assert stability.transition_sigma((up, -5.0), None) == stability.STEP_SIGMA_FLOOR_M
