"""Comparison of two analyses of one object: TLS vs ALS, or two epochs (spec section 15).

Parameter differences B - A (angles wrapped to (-180, 180]) for every quantity of sections
3, 5, 12, 13 and 14, with per segment the mean and standard deviation of the absolute
differences; and, given both clouds, their cloud-to-cloud distances after each is brought
into its own cardinal frame by one rigid (6-parameter Helmert, no scale) transform.
"""

from __future__ import annotations

import numpy as np

from analysis._geometry import rotation_to_z, wrap_deg
from analysis.errors import InputError
from analysis.orient import cardinal_rotation
from analysis.quantities import by_key, scalar_estimates
from analysis.results import Report

AXIS_QUANTITIES = tuple(q.key for q in scalar_estimates("axis"))
WALL_QUANTITIES = tuple(q.key for q in scalar_estimates("wall"))
WRAPS = {lv: {k for k, q in by_key(lv).items() if q.wraps} for lv in ("tower", "axis", "wall")}


def _diff(level: str, key: str, a, b):
    if a is None or b is None:
        return None
    d = b - a
    return float(wrap_deg(d)) if key in WRAPS[level] else float(d)


def _stats(values: list) -> dict:
    v = np.abs(np.array([x for x in values if x is not None], dtype=float))
    if v.size == 0:
        return {"mean_abs": None, "std_abs": None, "n": 0}
    return {"mean_abs": float(v.mean()), "std_abs": float(v.std()), "n": int(v.size)}


def compare_reports(a: Report, b: Report) -> dict:
    """Differences B - A of two typed reports with the same N and the same number of segments,
    for every scalar estimate of the quantity table."""
    if a.n_sides != b.n_sides:
        raise InputError(f"the analyses have N = {a.n_sides} and N = {b.n_sides}: compare the same polygon.")
    if len(a.segments) != len(b.segments):
        raise InputError(f"the analyses have {len(a.segments)} and {len(b.segments)} segments: analyse both "
                         "with the same segment_bounds.")
    out = {"n_sides": a.n_sides, **{q.key: _diff("tower", q.key, getattr(a, q.key), getattr(b, q.key))
                                    for q in scalar_estimates("tower")},
           "segments": [], "transitions": []}
    for sa, sb in zip(a.segments, b.segments):
        axis = {k: _diff("axis", k, getattr(sa.axis, k), getattr(sb.axis, k)) for k in AXIS_QUANTITIES}
        walls = []
        for wa, wb in zip(sa.walls, sb.walls):
            walls.append({"eta": wa.eta, "label": wa.label,
                          **{k: _diff("wall", k, getattr(wa, k), getattr(wb, k)) for k in WALL_QUANTITIES}})
        summary = {k: _stats([w[k] for w in walls]) for k in WALL_QUANTITIES}
        out["segments"].append({"index": sa.index, "axis": axis, "walls": walls, "walls_summary": summary})
    for ta, tb in zip(a.transitions, b.transitions):
        out["transitions"].append({"lower": ta.lower, "upper": ta.upper,
                                   "t_mm": [float(y - x) for x, y in zip(ta.t_mm, tb.t_mm)]})
    return out


def cardinal_transform(report: Report) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) of the rigid map p -> R (p - P'_min): segment 1's verticalization,
    then the cardinal R_Z (spec section 15's harmonization)."""
    seg1 = report.segments[0].axis
    r = cardinal_rotation(np.radians(report.cardinal_angle_deg), report.cardinal_shift, report.n_sides) @ rotation_to_z(
        np.asarray(seg1.direction, dtype=float))
    return r, np.asarray(seg1.bottom, dtype=float)


def cloud_distances(points_a: np.ndarray, report_a: Report, points_b: np.ndarray, report_b: Report, *,
                    threshold_m: float = 0.05, seed: int = 0) -> dict:
    """Nearest-neighbour distances from the sparser cloud to the denser one (the denser
    subsampled to the sparser's count), both in their cardinal frames; statistics of the
    distances within ``threshold_m`` and the fraction of points within it."""
    from scipy.spatial import cKDTree

    ra, ta = cardinal_transform(report_a)
    rb, tb = cardinal_transform(report_b)
    ca = (points_a - ta) @ ra.T
    cb = (points_b - tb) @ rb.T
    sparse, dense = (ca, cb) if len(ca) <= len(cb) else (cb, ca)
    rng = np.random.default_rng(seed)
    if len(dense) > len(sparse):
        dense = dense[np.sort(rng.choice(len(dense), len(sparse), replace=False))]
    d, _ = cKDTree(dense).query(sparse, k=1, workers=-1)
    within = d <= threshold_m
    dw = d[within]
    stats = {"mean_m": None, "median_m": None, "rms_m": None, "std_m": None}
    if dw.size:
        stats = {"mean_m": float(dw.mean()), "median_m": float(np.median(dw)), "rms_m": float(np.sqrt(np.mean(dw**2))),
                 "std_m": float(dw.std())}
    return {"threshold_m": threshold_m, "points": int(len(sparse)), "fraction_within": float(within.mean()), **stats,
            "from": "a" if len(ca) <= len(cb) else "b"}
