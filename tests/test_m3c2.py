"""Comparisons that measure the tower, not the sampling (spec 15): the registration with its
covariance, M3C2 with a level of detection that includes it, the patches that changed, and
the BCF topics on the walls' GlobalIds.

Nothing changed (TLS against ALS, and two TLS scans with their own noise and sampling, of
three towers N = 6, 8, 12): the median M3C2 distance within 2 mm, the registration within 3
sigma of the truth (the identity), the significant share that of a 95 % level of detection.
A second epoch with planted changes (a wall 5 mm out, a 2 m x 2 m bulge of 10 mm, a segment
tilted 0.05 deg): the changed core points flagged, the patches' medians and centres where the
changes were planted, a BCF topic on each planted patch's wall that resolves in model.ifc.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.compare.clouds import compare_clouds
from analysis.compare.registration import register
from analysis.errors import PairError
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.results import Report
from analysis.simulate import synthetic as sy
from analysis.simulate.changes import Bulge, SegmentTilt, WallMove, displaced, displacement

# the bounds for a pair with nothing changed
MAX_MEDIAN_M = 0.002
MAX_SIGNIFICANT = 0.05
REGISTRATION_SIGMAS = 3.0
# ... and for planted changes
MIN_CHANGED_FLAGGED = 0.90
PATCH_MEDIAN_TOL_M = 0.0015
PATCH_CENTRE_TOL_M = 0.25
# core points whose planted motion is at least this are "changed" (2.5 LoD95 of a TLS pair), at
# most UNCHANGED_M "unchanged"; those within a cylinder's reach of a change (RIM_M) are neither
# (their cylinders hold moved and unmoved points: a resolution effect, not a false alarm)
CHANGED_M, UNCHANGED_M, RIM_M = 0.0025, 1e-9, 0.5
MOVE, BULGE = WallMove(3, 2, 0.005), Bulge(1, 5, 0.5, 2.5, 2.0, 2.0, 0.010)


def significant_bound(k: int) -> float:
    """The share of core points beyond their LoD95 that a nothing-changed pair may show: 5 %,
    plus three binomial standard errors of K core points. A level of detection at 95 % flags 5 %
    of unchanged core points by its definition, so a bound of exactly 5 % fails every other
    pair however honest the LoD (the issue's ``at most 5 %`` is that bound: the standard error
    lets it hold for a calibrated LoD, and fails one that is too small by a tenth)."""
    return MAX_SIGNIFICANT + 3 * math.sqrt(MAX_SIGNIFICANT * (1 - MAX_SIGNIFICANT) / k)


@pytest.fixture(scope="module")
def pairs(analysed):
    done = {}

    def get(preset: str, kind: str):
        if (preset, kind) not in done:
            syn_a, _, ra = analysed(preset, "tls")
            syn_b, _, rb = analysed(preset, "als") if kind == "als" else analysed(preset, "tls", seed=8)
            ra, rb = Report.from_dict(ra), Report.from_dict(rb)
            done[(preset, kind)] = (ra, rb, compare_clouds(syn_a.points.copy(), ra, syn_b.points.copy(), rb))
        return done[(preset, kind)]

    return get


@pytest.mark.parametrize("preset", ["hexagon", "gediminas", "dodecagon"])
@pytest.mark.parametrize("kind", ["als", "tls"])
def test_nothing_changed_is_not_flagged(pairs, preset, kind):
    _, _, cc = pairs(preset, kind)
    m = cc.m3c2_dict()
    assert m["measured"] > 2000
    assert abs(m["median_m"]) <= MAX_MEDIAN_M
    assert m["significant_fraction"] <= significant_bound(m["measured"]), m["significant_fraction"]
    reg = cc.registration
    z = np.r_[reg.rotation_vector, reg.translation] / np.sqrt(np.diag(reg.covariance))
    assert np.all(np.abs(z) <= REGISTRATION_SIGMAS), z
    assert not reg.unconstrained and all(r.used for r in reg.residuals)
    # the LoD includes the registration's uncertainty, and is what Lague's spread terms give
    d = cc.distances
    assert np.all(d.lod95[np.isfinite(d.lod95)] >= 1.95 * d.registration[np.isfinite(d.lod95)])


def test_point_to_plane_c2c_measures_the_noise_not_the_spacing(pairs):
    """Spec 15's C2C is at the sparser cloud's noise (ALS 2 cm: a mean |d| of sqrt(2/pi) 2 cm),
    its signed median near 0; the paper's nearest-neighbour statistic is twice it, the spacing."""
    _, _, cc = pairs("gediminas", "als")
    st, nn = cc.c2c.stats, cc.c2c_nn
    assert st["mean_m"] == pytest.approx(math.sqrt(2 / math.pi) * 0.02, rel=0.15)
    assert abs(st["signed_median_m"]) < 0.001
    assert nn["mean_m"] > 1.5 * st["mean_m"]


@pytest.fixture(scope="module")
def planted(analysed):
    syn_a, _, rep_a = analysed("gediminas", "tls")
    spec = syn_a.spec
    tilt = SegmentTilt(2, 0.05, spec.segments[1].tilt_azimuth_deg)
    changes = [MOVE, BULGE, tilt]
    fresh = sy.generate(spec, sy.Sampling.tls(seed=9))  # a new scan: its own noise and sampling
    pb = displaced(fresh, fresh.points, changes)
    ra = Report.from_dict(rep_a)
    rb = analyze(pb, AnalysisParams(n_sides=8, segment_bounds=tuple(spec.bounds)))
    cc = compare_clouds(syn_a.points.copy(), ra, pb, rb)
    core = cc.distances.core
    truth = displacement(syn_a, core.xyz, core.normal, changes)
    return syn_a, ra, rb, cc, truth


def _near_change(core, truth: np.ndarray) -> np.ndarray:
    """(K,) core points within RIM_M of a changed one (same wall, PCSE distance)."""
    moved = np.abs(truth) > UNCHANGED_M
    out = np.zeros(len(truth), dtype=bool)
    for s, e in set(zip(core.segment[moved], core.eta[moved])):
        on = (core.segment == s) & (core.eta == e)
        src = np.c_[core.x_pcse[on & moved], core.y_pcse[on & moved]]
        dst = np.c_[core.x_pcse[on], core.y_pcse[on]]
        near = (np.linalg.norm(dst[:, None] - src[None], axis=2) <= RIM_M).any(axis=1)
        out[np.flatnonzero(on)[near]] = True
    return out


def test_planted_changes_are_significant_and_nothing_else(planted):
    _, _, _, cc, truth = planted
    d = cc.distances
    ok = np.isfinite(d.distance)
    changed = ok & (np.abs(truth) >= CHANGED_M)
    unchanged = ok & (np.abs(truth) <= UNCHANGED_M) & ~_near_change(d.core, truth)
    assert changed.sum() > 300 and unchanged.sum() > 2000
    assert d.significant[changed].mean() >= MIN_CHANGED_FLAGGED
    assert d.significant[unchanged].mean() <= significant_bound(int(unchanged.sum()))
    # the changed walls are left out of the registration, which still holds the rest
    left_out = {(r.segment, r.eta) for r in cc.registration.residuals if not r.used}
    assert {(2, e) for e in range(8)} <= left_out and len(left_out) <= 11


def _planted_centre(syn, segment: int, wall: int, u: float, z_m: float) -> np.ndarray:
    """F0 of the point ``u`` along wall ``wall`` of a segment (its geometry index j) at ``z_m``
    above the segment's bottom."""
    from analysis.core.geometry import line_at_z

    geo = syn.geometry
    i = segment - 1
    z = geo.bounds[i] + z_m
    p, v = sy.edges_at(geo.normals[i], geo.d[i], geo.bounds[i])
    left, right = line_at_z(p[wall - 1], v[wall - 1], z), line_at_z(p[wall], v[wall], z)
    return left + u * (right - left) + np.asarray(syn.spec.origin)


def _patch_on(cc, ra: Report, syn, segment: int, wall: int):
    """The largest reported patch on the geometry's wall j of a segment (matched by normal)."""
    normal = syn.geometry.normals[segment - 1][wall]
    eta = int(np.argmax([np.dot(w.plane[:3], normal) for w in ra.segments[segment - 1].walls]))
    on = [p for p in cc.reported_patches() if (p.segment, p.eta) == (segment, eta)]
    assert on, f"no patch on segment {segment} wall eta {eta}"
    return max(on, key=lambda p: p.area_m2)


def test_patches_where_the_changes_were_planted(planted):
    syn, ra, _, cc, truth = planted
    moved = _patch_on(cc, ra, syn, MOVE.segment, MOVE.wall)
    assert moved.median_m == pytest.approx(MOVE.offset_m, abs=PATCH_MEDIAN_TOL_M) and moved.sign == 1
    mid = (syn.geometry.bounds[MOVE.segment] - syn.geometry.bounds[MOVE.segment - 1]) / 2
    assert np.linalg.norm(np.array(moved.centre) - _planted_centre(syn, MOVE.segment, MOVE.wall, 0.5, mid)) <= 0.5
    bulge = _patch_on(cc, ra, syn, BULGE.segment, BULGE.wall)
    assert bulge.median_m == pytest.approx(BULGE.depth_m, abs=PATCH_MEDIAN_TOL_M)
    centre = _planted_centre(syn, BULGE.segment, BULGE.wall, BULGE.u, BULGE.z_m)
    assert np.linalg.norm(np.array(bulge.centre) - centre) <= PATCH_CENTRE_TOL_M
    assert bulge.area_m2 == pytest.approx(BULGE.width_m * BULGE.height_m, rel=0.5)
    # every patch of the tilted segment: its median is the planted motion's over its cells
    for p in cc.reported_patches():
        assert p.median_m == pytest.approx(float(np.median(truth[p.index])), abs=PATCH_MEDIAN_TOL_M)
        assert abs(p.median_m) > 2 * p.sigma_m


def test_bcf_topics_on_the_planted_walls_resolve_in_the_model(planted, tmp_path):
    """changes.bcfzip read back with bcf-client: a topic per reported patch, on its wall's
    GlobalId, with a viewpoint; the GlobalIds are IfcWalls of A's model.ifc named as the topic
    says, and of B's model too (one tower id)."""
    import ifcopenshell
    from bcf.v2.bcfxml import BcfXml

    from service.export.bcf import topic_title, write_bcf
    from service.export.ifc.model import write_ifc

    syn, ra, rb, cc, _ = planted
    path = write_bcf(cc, ra, tmp_path / "changes.bcfzip", ("epoch 1", "epoch 2"))
    models = [ifcopenshell.open(str(write_ifc(r, tmp_path / f"{k}.ifc"))) for k, r in (("a", ra), ("b", rb))]
    bcf = BcfXml.load(path)
    topics = list(bcf.topics.values())
    assert len(topics) == len(cc.reported_patches()) > 3
    titles = {p.title for p in (t.topic for t in topics)}
    for patch in (_patch_on(cc, ra, syn, MOVE.segment, MOVE.wall), _patch_on(cc, ra, syn, BULGE.segment, BULGE.wall)):
        assert topic_title(patch) in titles
    for t in topics:
        (vp,) = t.viewpoints.values()
        (comp,) = vp.visualization_info.components.selection.component
        seg, label = t.topic.title.split(":")[0].removeprefix("wall ").split(", segment ")[::-1]
        for model in models:
            wall = model.by_guid(comp.ifc_guid)
            assert wall.is_a("IfcWall") and wall.Name == f"Wall {seg}-{label}"
        assert vp.visualization_info.perspective_camera is not None


def test_scans_of_two_towers_are_a_bad_pair(analysed):
    """Two octagons of different geometry: the walls agree with no rigid motion."""
    _, _, tls = analysed("gediminas", "tls")
    spec, _ = sy.preset("gediminas")
    other = sy.TowerSpec(
        n_sides=8,
        segments=tuple(sy.SegmentSpec(s.height_m, s.apothem_m * 0.8, 2 * s.taper_deg) for s in spec.segments),
        seed=5,
    )
    syn = sy.generate(other, sy.Sampling.tls())
    rep = analyze(syn.points, AnalysisParams(n_sides=8, segment_bounds=tuple(other.bounds)))
    with pytest.raises(PairError, match="sigma") as exc:
        register(Report.from_dict(tls), rep)
    assert exc.value.code == "bad_pair"


def test_plumb_walls_leave_the_height_unconstrained():
    """One segment of plumb walls says nothing about the height: the registration keeps the
    paper's shift there, with its sigma (mm, from the two P'_min), and warns; it fixes the rest
    to a few hundredths of a millimetre."""
    spec = sy.TowerSpec(n_sides=6, segments=(sy.SegmentSpec(6.0, 3.8, 0.0),))
    a, b = (sy.generate(spec, sy.Sampling.tls(seed=s)) for s in (7, 8))
    params = AnalysisParams(n_sides=6, segment_bounds=tuple(spec.bounds))
    ra, rb = analyze(a.points, params), analyze(b.points, params)
    cc = compare_clouds(a.points.copy(), ra, b.points.copy(), rb)
    assert cc.registration.unconstrained == ("translation z",)
    sig = np.sqrt(np.diag(cc.registration.covariance))
    assert sig[5] > 0.001 and sig[3:5].max() < 1e-4
    (warning,) = [w for w in cc.warnings if w["code"] == "registration_unconstrained"]
    assert "translation z" in warning["message"]
