"""The accuracy contract shared by the accuracy tests and the realistic-scan tests:
the tolerance table, and the largest error of every toleranced quantity of a
report against a truth (both dicts in the report.json layout)."""

from __future__ import annotations

import numpy as np

from analysis.quantities import at


def angle_diff(a: float, b: float) -> float:
    """|a - b| for angles in degrees, wrapped."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


# quantity: (TLS tolerance, ALS tolerance), units as in the report
TOL = {
    "cardinal_angle_deg": (0.01, 0.05),
    "dv_deg": (0.005, 0.03),
    "hz_deg": (2.0, 15.0),
    "dl_mm_per_m": (0.1, 0.5),
    "t_mm": (1.0, 5.0),
    "dn_deg": (0.02, 0.1),
    "ds_deg": (3.0, 20.0),
    "dl_m": (0.003, 0.01),
    "dm_m": (0.002, 0.008),
    "delta_deg": (0.02, 0.08),
    "dz_m": (0.002, 0.008),
}


# a tolerance applies only where the quantity is defined well enough to be measured
ONLY_IF = {"hz_deg": ("dv_deg", 0.05), "ds_deg": ("dn_deg", 0.2)}


def family(key: str) -> str:
    """The tolerance row of a report key: dl_bot_m -> dl_m, dz_top_left_m -> dz_m."""
    return "_".join(p for p in key.split("_") if p not in ("bot", "top", "left", "right"))


def _diff(q, est, true) -> float:
    if q.size > 1:
        return max(abs(a - b) for a, b in zip(est, true))
    return angle_diff(est, true) if q.wraps else abs(est - true)


def errors(rep: dict, tr: dict) -> dict[str, float]:
    """Largest error of every toleranced quantity of the table over all segments, walls and
    transitions, against the exact-plane truth."""
    worst: dict[str, float] = {}

    def put(level: str, est: dict, true: dict):
        for q in at(level):
            if not q.truth or family(q.key) not in TOL:
                continue
            cond = ONLY_IF.get(q.key)
            if cond and true[cond[0]] < cond[1]:
                continue
            worst[family(q.key)] = max(worst.get(family(q.key), 0.0), _diff(q, est[q.key], true[q.key]))

    put("tower", rep, tr)
    assert len(rep["segments"]) == len(tr["segments"])
    for se, st in zip(rep["segments"], tr["segments"]):
        put("axis", se["axis"], st["axis"])
        assert [w["eta"] for w in se["walls"]] == list(range(len(st["walls"])))
        for we, wt in zip(se["walls"], st["walls"]):
            assert we["label"] == wt["label"]
            put("wall", we, wt)
    assert len(rep["transitions"]) == len(tr["transitions"])
    for te, tt in zip(rep["transitions"], tr["transitions"]):
        put("transition", te, tt)
    return worst


def allowed(tol_col: int, limits: dict[str, float]) -> dict[str, float]:
    """Issue 5's rule: the tolerance, or twice the scenario's own reference limit (least
    squares on each wall's true points) where that limit exceeds half the tolerance."""
    return {k: (2 * limits[k] if limits.get(k, 0.0) > TOL[k][tol_col] / 2 else TOL[k][tol_col]) for k in TOL}


def zscores(rep: dict, truth: dict) -> dict[str, list[float]]:
    """Normalised errors (estimate - truth) / sigma of every estimate the truth knows (spec 19),
    by report key; a vector quantity contributes each component (a plane its normal's)."""
    out: dict[str, list[float]] = {}

    def put(level: str, est: dict, true: dict):
        for q in at(level):
            if not (q.truth and q.sigma) or est.get(q.key) is None or est.get(q.sigma_key) is None:
                continue
            cond = ONLY_IF.get(q.key)  # an azimuth of a lean or a slope too small to have one
            if true.get(q.key) is None or (cond and true[cond[0]] < cond[1]):
                continue
            e, s, t = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (est[q.key], est[q.sigma_key], true[q.key]))
            diff = (e - t + 180.0) % 360.0 - 180.0 if q.wraps else e - t
            if q.key == "plane":  # its F0 offset d is a coordinate; the normal is the estimate
                diff, s = diff[:3], s[:3]
            out.setdefault(q.key, []).extend((diff / s).tolist())

    put("tower", rep, truth)
    for se, st in zip(rep["segments"], truth["segments"]):
        put("axis", se["axis"], st["axis"])
        for we, wt in zip(se["walls"], st["walls"]):
            put("wall", we, wt)
    for te, tt in zip(rep["transitions"], truth["transitions"]):
        put("transition", te, tt)
    return out


def calibration(rep: dict, truth: dict) -> tuple[float, float, dict[str, float]]:
    """(RMS of all z, share of |z| > 4, RMS per key) of a report against its truth."""
    z = zscores(rep, truth)
    allz = np.concatenate([np.asarray(v) for v in z.values()])
    return (
        float(np.sqrt(np.mean(allz**2))),
        float(np.mean(np.abs(allz) > 4)),
        {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in z.items()},
    )
