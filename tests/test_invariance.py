"""Invariants: moving the cloud changes only the coordinates; turning it about Z changes only
the cardinal angle; the same input gives the same report byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import angle_diff

from analysis.params import AnalysisParams
from analysis.pipeline import analyze

COORD_KEYS = {
    "bottom",
    "top",
    "plane",
    "point",
    "bounds_m",
    "z_bottom_m",
    "z_top_m",
    "origin",
    "z_min_m",
    "z_max_m",
    "step_heights_per_wall_m",
    "breaks_left_out_m",
    "tower_id",
    "plane_sigma",
    "plane_point",
}  # (the F0 offset d and its sigma move with the cloud)


# The centred points are float32 (0.5 um per ulp at 5 m from the origin). Adding 1e6 m
# re-rounds the float64 input at 1.2e-10 m, which flips about 1e-4 of the centroids by one
# float32 ulp; measured on this tower the worst quantity moves by 4.2e-6 of itself (a sigma of
# 2e-5 m by 9e-11 m). With float64 points the bound was 1e-6.
SHIFT_REL = 1e-5


def _flatten(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flatten(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(obj, list) and obj and isinstance(obj[0], (dict, list)):
        for i, v in enumerate(obj):
            yield from _flatten(v, f"{prefix}[{i}]")
    else:
        yield prefix, obj


@pytest.fixture(scope="module")
def small(tower):
    syn, _ = tower("hexagon", "tls", 11)
    return syn


def _params(syn, shift_z=0.0):
    return AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=tuple(syn.spec.bounds + shift_z))


def test_shift_by_a_million_metres_changes_only_coordinates(small):
    a = analyze(small.points, _params(small)).to_dict()
    shift = np.array([1e6, -1e6, 1e3])
    b = analyze(small.points + shift, _params(small, shift[2])).to_dict()
    fa, fb = dict(_flatten(a)), dict(_flatten(b))
    assert fa.keys() == fb.keys()
    for key, va in fa.items():
        leaf = key.split(".")[-1].split("[")[0]
        vb = fb[key]
        if leaf in COORD_KEYS or key.startswith("parameters.segment_bounds") or key.startswith("input"):
            continue
        if isinstance(va, float) or (isinstance(va, list) and va and isinstance(va[0], float)):
            assert vb == pytest.approx(va, rel=SHIFT_REL, abs=1e-9), key
        else:
            assert va == vb, key
    # coordinates move by exactly the shift
    for sa, sb in zip(a["segments"], b["segments"]):
        assert np.allclose(np.array(sb["axis"]["bottom"]) - sa["axis"]["bottom"], shift, atol=1e-6)
        for wa, wb in zip(sa["walls"], sb["walls"]):
            assert np.allclose(np.array(wb["plane_point"]) - wa["plane_point"], shift, atol=1e-6)


def test_turn_about_z_changes_only_the_cardinal_angle(small):
    a = analyze(small.points, _params(small)).to_dict()
    alpha = np.radians(7.0)
    c, s = np.cos(alpha), np.sin(alpha)
    centre = np.array([small.spec.origin[0], small.spec.origin[1], 0.0])
    q = small.points - centre
    rot = np.column_stack([c * q[:, 0] - s * q[:, 1], s * q[:, 0] + c * q[:, 1], q[:, 2]]) + centre
    b = analyze(rot, _params(small)).to_dict()
    assert angle_diff(b["cardinal_angle_deg"], a["cardinal_angle_deg"] + 7.0) < 0.01
    for sa, sb in zip(a["segments"], b["segments"]):
        # hz is measured in the cardinal frame: the turn cancels
        assert angle_diff(sa["axis"]["hz_deg"], sb["axis"]["hz_deg"]) < 2.0
        assert sb["axis"]["dv_deg"] == pytest.approx(sa["axis"]["dv_deg"], abs=0.005)
        for wa, wb in zip(sa["walls"], sb["walls"]):
            assert wa["label"] == wb["label"]
            assert wb["dn_deg"] == pytest.approx(wa["dn_deg"], abs=0.02)
            assert wb["dl_bot_m"] == pytest.approx(wa["dl_bot_m"], abs=0.003)
            assert wb["dz_top_left_m"] == pytest.approx(wa["dz_top_left_m"], abs=0.002)
    for ta, tb in zip(a["transitions"], b["transitions"]):
        assert np.allclose(ta["t_mm"], tb["t_mm"], atol=1.0)


def test_same_input_same_report_bytes(small):
    p = _params(small)
    assert analyze(small.points, p).to_json() == analyze(small.points.copy(), p).to_json()


def test_seed_changes_only_random_steps(small):
    """The seed reaches the random steps (RANSAC): another seed moves some wall fits, by less
    than the tolerances; nothing else changes (a seed that is ignored fails the first check)."""
    a = analyze(small.points, _params(small)).to_dict()
    b = analyze(small.points, _params(small).with_(seed=5)).to_dict()
    assert (a["parameters"]["seed"], b["parameters"]["seed"]) == (0, 5)
    fa, fb = dict(_flatten(a)), dict(_flatten(b))
    moved = [k for k in fa if k != "parameters.seed" and fa[k] != fb[k]]
    assert moved, "seed 5 gives the report of seed 0: the seed does not reach RANSAC"
    assert a["cardinal_angle_deg"] == pytest.approx(b["cardinal_angle_deg"], abs=0.01)
    for sa, sb in zip(a["segments"], b["segments"]):
        for wa, wb in zip(sa["walls"], sb["walls"]):
            assert wb["dn_deg"] == pytest.approx(wa["dn_deg"], abs=0.02)
            assert wb["dl_bot_m"] == pytest.approx(wa["dl_bot_m"], abs=0.003)
