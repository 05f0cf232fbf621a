"""Realistic scans: TLS from a few ground stations (ledge shadows, oblique tops, range
and incidence noise), occluded patches, a neighbouring building, bushes and trees, damaged
corners and bulging walls, UAV LiDAR drowning the walls in ground and roofs
(``analysis.simulate.scenarios``), each analysed with ``auto`` and with the true bounds.

Every quantity must be within the tolerance table (tests/tolerances.py), except
where the scenario's own reference limit exceeds half the tolerance: then within twice that
limit. The limit is computed here: an ideal analysis of the same scan, least squares on each
wall's true (noise-free, deformed) points with unseen walls imputed as the analysis imputes
them (``analysis.simulate.synthetic.reference_estimate``). It is zero for plane walls seen whole; a
3 mm bulge or a wall hidden behind a neighbour raises it (printed on failure: the limits).
"""

from __future__ import annotations

import pytest
from tolerances import TOL, allowed, errors

from analysis import simulate as ss

SCENARIOS = sorted(ss.scenarios())
NEIGHBOURS = [n for n, (_, scene, _) in ss.scenarios().items() if scene.neighbour is not None]
BOUND_TOL_M = 0.05  # interior bounds within 5 cm of the truth, and the right count


def _col(name: str) -> int:
    return 1 if isinstance(ss.scenarios()[name][2], ss.ALS) else 0


@pytest.mark.parametrize("auto", [False, True], ids=["manual", "auto"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_every_quantity_within_tolerance(scans, name, auto):
    syn, truth, reference = scans.scan(name)
    limits = errors(reference, truth)
    ok = allowed(_col(name), limits)
    rep = scans.report(name, auto)
    worst = errors(rep, truth)
    failed = {k: (round(v, 6), round(ok[k], 6)) for k, v in worst.items() if v > ok[k]}
    assert not failed, (
        f"{name} ({'auto' if auto else 'manual'}): error > allowed {failed}; "
        f"reference limits {dict((k, round(v, 6)) for k, v in limits.items())}"
    )
    assert set(worst) >= set(TOL) - {"hz_deg", "ds_deg"}  # (those two only where dv, dn are large enough)


@pytest.mark.parametrize("name", SCENARIOS)
def test_auto_finds_the_segments(scans, name):
    syn = scans.scan(name)[0]
    rep = scans.report(name, True)
    found = rep["segmentation"]["bounds_m"]
    true = syn.spec.bounds.tolist()
    assert len(found) == len(true), (found, true)
    assert max(abs(a - b) for a, b in zip(found[1:-1], true[1:-1])) <= BOUND_TOL_M, (found, true)


@pytest.mark.parametrize("name", NEIGHBOURS)
def test_a_neighbouring_facade_is_dropped_with_a_warning(scans, name):
    """The building 0.5-3 m from the tower is no wall of it: the analysis succeeds (no "not a
    tower") and says what it left out."""
    for auto in (False, True):
        rep = scans.report(name, auto)
        strays = [w for w in rep["warnings"] if w["code"] == "stray_plane"]
        assert strays, rep["warnings"]
        assert all("not part of the tower's regular polygon" in w["message"] for w in strays)


def test_warnings_name_the_walls_they_concern(scans):
    rep = scans.report("tls-neighbour", False)
    imputed = [(s["index"], w["eta"]) for s in rep["segments"] for w in s["walls"] if w["status"] == "imputed"]
    assert imputed  # the wall behind the neighbour's house is unseen at its foot
    warned = {(w["segment"], w["wall"]) for w in rep["warnings"] if w["code"] == "wall_imputed"}
    assert warned == set(imputed)
    for w in rep["warnings"]:
        assert set(w) == {"code", "message", "segment", "wall"} and w["message"]
