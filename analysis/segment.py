"""Segmentation of the tower into vertical modules (spec sections 1, 6).

Manual bounds give horizontal transition planes z = z_i. ``auto`` finds where the walls step
in or change inclination from the apothem profile: for every wall direction and thin height
slice, the 90th percentile of the points' distance along the wall normal (robust to windows,
partial occlusion and ledges, which lie inside the outer surface). Each segment is a linear
function of height per wall; the breakpoints are found by dynamic programming, their number
by a penalised cost, their heights refined on 1 cm slices, per wall too. The transition plane
is the PCA plane through the N per-wall step points (spec section 6).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis._geometry import fit_plane
from analysis.errors import NotATowerError, ParameterError, TooFewPointsError
from analysis.wall_planes import COARSE_THRESHOLD_M, candidate_planes, orientation, rough_centre

COARSE_DZ = 0.05
FINE_DZ = 0.01
MIN_SEGMENT_M = 1.0
MAX_BREAKS = 8
MIN_STEP_M = 0.01  # smallest step-in of the walls taken as a segment limit
MIN_TILT_CHANGE = np.tan(np.radians(0.25))  # smallest change of wall inclination (RMS over walls)
QUANTILE = 0.9


@dataclass(frozen=True)
class Segmentation:
    """Centred-frame segment structure: bounds (S+1,) heights of the segment limits at the
    tower centre; planes: S-1 transition planes (n (3,) pointing up, d)."""

    bounds: np.ndarray
    planes: list
    mode: str
    info: dict = field(default_factory=dict)

    def assign(self, points: np.ndarray) -> np.ndarray:
        """Segment index (M,) of each point, -1 outside [z_0, z_S]."""
        z = points[:, 2]
        idx = np.zeros(len(points), dtype=np.int32)
        for n, d in self.planes:
            idx += (points @ n + d >= 0).astype(np.int32)
        idx[(z < self.bounds[0]) | (z > self.bounds[-1])] = -1
        return idx


def manual_segments(points: np.ndarray, bounds: np.ndarray) -> Segmentation:
    """Horizontal transition planes at the given (centred) heights."""
    z = points[:, 2]
    inside = (z >= bounds[0]) & (z <= bounds[-1])
    if not inside.any():
        raise ParameterError(
            "segment_bounds lie entirely outside the cloud's heights; give heights in the cloud's own coordinates."
        )
    planes = [(np.array([0.0, 0.0, 1.0]), -float(b)) for b in bounds[1:-1]]
    return Segmentation(bounds=np.asarray(bounds, dtype=float), planes=planes, mode="manual")


def _profile(points: np.ndarray, centre: np.ndarray, theta0: float, n_sides: int, z_lo: float, dz: float, n_sl: int):
    """Quantile of the apothem distance per (slice, wall): values (n_sl, N) and counts."""
    step = 2 * np.pi / n_sides
    q = points[:, :2] - centre
    az = np.arctan2(q[:, 1], q[:, 0])
    j = np.mod(np.rint((az - theta0) / step).astype(np.int64), n_sides)
    ang = theta0 + j * step
    v = q[:, 0] * np.cos(ang) + q[:, 1] * np.sin(ang)
    s = np.floor((points[:, 2] - z_lo) / dz).astype(np.int64)
    ok = (s >= 0) & (s < n_sl)
    key = s[ok] * n_sides + j[ok]
    v = v[ok]
    order = np.lexsort((v, key))
    ks, vs = key[order], v[order]
    n_g = n_sl * n_sides
    cnt = np.bincount(ks, minlength=n_g)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    pick = start + np.floor(QUANTILE * np.maximum(cnt - 1, 0)).astype(np.int64)
    val = np.full(n_g, np.nan)
    has = cnt > 0
    val[has] = vs[pick[has]]
    return val.reshape(n_sl, n_sides), cnt.reshape(n_sl, n_sides)


def _despike(val: np.ndarray, valid: np.ndarray, sigma: float, width: int = 9) -> np.ndarray:
    """Validity mask without isolated outlier slices: the ground beside the base, the mixed
    slice at a step, a stray cluster. A running median (which keeps true steps sharp) is the
    reference; slices farther than max(6 sigma, 5 mm) from it are dropped."""
    from scipy.ndimage import median_filter

    filled = np.where(valid, val, np.nan)
    # nan-aware running median via a large sentinel trick is brittle; fill gaps with the
    # column's median first (they are re-masked below)
    col_med = np.nanmedian(np.where(valid, val, np.nan), axis=0)
    filled = np.where(valid, val, np.where(np.isfinite(col_med), col_med, 0.0)[None, :])
    med = median_filter(filled, size=(width, 1), mode="mirror")
    limit = max(6 * sigma, 0.005)
    keep = valid & (np.abs(val - med) <= limit)
    # The slices that straddle a step mix the lower wall, the ledge and the upper wall: a
    # monotone ramp that a median keeps. Drop both slices of every jump between neighbours.
    jump = np.abs(np.diff(filled, axis=0)) > limit
    keep[:-1] &= ~jump
    keep[1:] &= ~jump
    return keep


def _noise(val: np.ndarray, valid: np.ndarray) -> float:
    """Robust noise of a profile from its first differences (a few jumps do not matter)."""
    dv = np.diff(val, axis=0)[valid[1:] & valid[:-1]]
    return float(1.4826 * np.median(np.abs(dv - np.median(dv))) / np.sqrt(2)) if dv.size else 0.0


def _prefix(z: np.ndarray, val: np.ndarray, valid: np.ndarray):
    w = valid.astype(float)
    v = np.where(valid, val, 0.0)
    zz = z[:, None] * w
    cols = [w, zz, zz * z[:, None], v, v * v, zz * v]
    return [np.vstack([np.zeros((1, val.shape[1])), np.cumsum(c, axis=0)]) for c in cols]


def _rss(pre, a, b):
    """RSS (broadcast over a, b and walls) of per-wall linear fits on slices [a, b)."""
    s0, sz, szz, sv, svv, szv = (p[b] - p[a] for p in pre)
    with np.errstate(invalid="ignore", divide="ignore"):
        czz = szz - sz * sz / s0
        czv = szv - sz * sv / s0
        cvv = svv - sv * sv / s0
        r = cvv - np.where(czz > 1e-12, czv * czv / czz, 0.0)
    return np.where(s0 >= 3, np.maximum(r, 0.0), 0.0).sum(axis=-1)


def _line(pre, a: int, b: int):
    """Per-wall least-squares (slope, intercept) (N,), (N,) on slices [a, b); NaN where a
    wall has fewer than 3 valid slices."""
    s0, sz, szz, sv, svv, szv = (p[b] - p[a] for p in pre)
    with np.errstate(invalid="ignore", divide="ignore"):
        czz = szz - sz * sz / s0
        slope = (szv - sz * sv / s0) / czz
        icpt = (sv - slope * sz) / s0
    bad = (s0 < 3) | ~(czz > 1e-12)
    return np.where(bad, np.nan, slope), np.where(bad, np.nan, icpt)


def _effects(pre, z_edges: np.ndarray, cuts: list[int]) -> list[tuple[float, float]]:
    """(mean jump of the apothem over the walls (m), RMS change of wall slope) at every
    interior cut of the slice partition ``cuts`` (first and last included)."""
    out = []
    for k in range(1, len(cuts) - 1):
        a, b, c = cuts[k - 1], cuts[k], cuts[k + 1]
        s1, i1 = _line(pre, a, b)
        s2, i2 = _line(pre, b, c)
        zb = z_edges[b]
        jump = (s2 * zb + i2) - (s1 * zb + i1)
        ok = np.isfinite(jump)
        if not ok.any():
            out.append((0.0, 0.0))
            continue
        out.append((float(np.mean(jump[ok])), float(np.sqrt(np.mean((s2[ok] - s1[ok]) ** 2)))))
    return out


def _best_split(pre, a: int, c: int, lo: int, hi: int) -> int:
    cand = np.arange(max(lo, a + 2), min(hi, c - 2) + 1)
    if len(cand) == 0:
        return (lo + hi) // 2
    cost = _rss(pre, np.full(len(cand), a), cand) + _rss(pre, cand, np.full(len(cand), c))
    # Splits inside a gap of dropped slices cost the same: take the middle of the tie.
    ties = cand[cost <= cost.min() + 1e-12 * max(1.0, abs(cost.min()))]
    return int(ties[len(ties) // 2])


def _extent(zw: np.ndarray, bin_m: float = 0.01, ref_m: float = 1.0) -> tuple[float, float]:
    """Bottom and top of the walls from the heights (K,) of wall points: where the density
    of wall points falls to half of its value over the nearest ``ref_m`` of wall. Noise
    blurs the edge symmetrically, so its half-density height is unbiased, unlike an extreme
    percentile (pulled out by the noise, the roof and the ground)."""
    lo, hi = np.percentile(zw, [0.05, 99.95])
    n_b = max(int(np.ceil((hi - lo) / bin_m)), 1)
    hist = np.bincount(np.clip(((zw - lo) / bin_m).astype(np.int64), 0, n_b - 1), minlength=n_b).astype(float)
    k = 5
    smooth = np.convolve(hist, np.ones(k) / k, mode="same")
    r = max(int(ref_m / bin_m), 3)
    ref_bot = np.median(smooth[k : k + r]) if n_b > k + r else smooth.max()
    ref_top = np.median(smooth[-k - r : -k]) if n_b > k + r else smooth.max()
    above = np.flatnonzero(smooth >= 0.5 * ref_bot)
    below = np.flatnonzero(smooth >= 0.5 * ref_top)
    z0 = lo + (above[0] if above.size else 0) * bin_m
    z1 = lo + ((below[-1] + 1) if below.size else n_b) * bin_m
    return float(z0), float(z1)


def auto_segments(points: np.ndarray, n_sides: int, rng: np.random.Generator, *, threshold: float | None = None) -> Segmentation:
    """Find the tower's vertical extent and its segments from centred points (M, 3)."""
    m = len(points)
    sub = points if m <= 300_000 else points[np.sort(rng.choice(m, 300_000, replace=False))]
    centre = rough_centre(sub)
    thr = threshold if threshold is not None else COARSE_THRESHOLD_M
    cands = candidate_planes(sub, centre, n_sides, thr, rng, max_planes=4 * n_sides + 8)
    if len(cands) < n_sides:
        raise NotATowerError(
            f"found {len(cands)} near-vertical planes, fewer than the {n_sides} walls of one segment: "
            "the cloud does not look like a polygonal tower with this n_sides."
        )
    theta0 = orientation(cands, n_sides)
    step = 2 * np.pi / n_sides
    # wall points: near a candidate plane facing their own sector (no points on the planes'
    # infinite extensions, such as the ground beside the tower)
    nrm = np.array([c[0] for c in cands])
    dd = np.array([c[1] for c in cands])
    kc = np.mod(np.rint((np.arctan2(nrm[:, 1], nrm[:, 0]) - theta0) / step).astype(int), n_sides)
    q = sub[:, :2] - centre
    kp = np.mod(np.rint((np.arctan2(q[:, 1], q[:, 0]) - theta0) / step).astype(int), n_sides)
    near = np.abs(sub @ nrm.T + dd) < thr
    on_wall = (near & (kp[:, None] == kc[None, :])).any(axis=1)
    if on_wall.sum() < 50 * n_sides:
        raise NotATowerError(f"too few points lie on wall planes of a regular {n_sides}-gon to find the tower.")
    zw = sub[on_wall, 2]
    z_lo, z_hi = _extent(zw)
    if z_hi - z_lo < MIN_SEGMENT_M:
        raise NotATowerError(f"the walls found span only {z_hi - z_lo:.2f} m in height: not a tower.")
    prof_pts = points if m <= 2_000_000 else points[np.sort(rng.choice(m, 2_000_000, replace=False))]
    # coarse profile and DP
    n_sl = int(np.ceil((z_hi - z_lo) / COARSE_DZ))
    val, cnt = _profile(prof_pts, centre, theta0, n_sides, z_lo, COARSE_DZ, n_sl)
    valid = (cnt >= 5) & np.isfinite(val)
    sigma = _noise(val, valid)
    valid = _despike(val, valid, sigma)
    zc = z_lo + (np.arange(n_sl) + 0.5) * COARSE_DZ
    pre = _prefix(zc, val, valid)
    min_len = max(3, int(round(MIN_SEGMENT_M / COARSE_DZ)))
    a_idx = np.arange(n_sl + 1)[:, None]
    b_idx = np.arange(n_sl + 1)[None, :]
    cost = _rss(pre, np.broadcast_to(a_idx, (n_sl + 1, n_sl + 1)), np.broadcast_to(b_idx, (n_sl + 1, n_sl + 1)))
    cost = np.where(b_idx - a_idx >= min_len, cost, np.inf)
    k_max = int(min(MAX_BREAKS, n_sl // min_len - 1))
    f = [cost[0].copy()]
    back = []
    for _ in range(max(k_max, 0)):
        tot = f[-1][:, None] + cost
        arg = np.argmin(tot, axis=0)
        f.append(tot[arg, np.arange(n_sl + 1)])
        back.append(arg)
    total = [fk[n_sl] for fk in f]
    n_valid = max(int(valid.sum()), 2)
    walls_eff = max(1, int(valid.any(axis=0).sum()))
    pen = max(sigma**2 * (2 * walls_eff + 1) * np.log(n_valid) * 3.0, 2e-4 * walls_eff)
    def solution(k: int) -> list[int]:
        out, b = [], n_sl
        for kk in range(k, 0, -1):
            b = int(back[kk - 1][b])
            out.append(b)
        return sorted(out)

    # The largest number of breaks whose every break is a real change of the walls (a step
    # of at least MIN_STEP_M in the mean apothem, or an inclination change of at least
    # MIN_TILT_CHANGE), and whose cost gain beats the noise penalty. Smooth departures from
    # straight walls (uneven coverage, bulges) are not segment limits.
    z_edges = z_lo + np.arange(n_sl + 1) * COARSE_DZ
    k_best, breaks = 0, []
    for k in range(len(total) - 1, 0, -1):
        if not np.isfinite(total[k]) or total[0] - total[k] <= pen * k:
            continue
        cand = solution(k)
        eff = _effects(pre, z_edges, [0, *cand, n_sl])
        if all(abs(j) >= MIN_STEP_M or sl >= MIN_TILT_CHANGE for j, sl in eff):
            k_best, breaks = k, cand
            break
    import os
    if os.environ.get("HBIM_DEBUG_SEG"):
        print("DEBUG", "sigma", sigma, "pen", pen, "totals", [float(t) for t in total], "k", k_best, "breaks", breaks, "n_sl", n_sl, "valid", valid.sum(), valid.shape)
        for k in range(1, len(total)):
            print("DEBUG k", k, solution(k), _effects(pre, z_edges, [0, *solution(k), n_sl]))
        print("DEBUG invalid rows", np.flatnonzero(~valid.all(axis=1))[:50])
    # refine on 1 cm slices
    n_fs = int(np.ceil((z_hi - z_lo) / FINE_DZ))
    fval, fcnt = _profile(prof_pts, centre, theta0, n_sides, z_lo, FINE_DZ, n_fs)
    fvalid = (fcnt >= 3) & np.isfinite(fval)
    fvalid = _despike(fval, fvalid, _noise(fval, fvalid), width=15)
    zf = z_lo + (np.arange(n_fs) + 0.5) * FINE_DZ
    fpre = _prefix(zf, fval, fvalid)
    r = int(COARSE_DZ / FINE_DZ)
    edges_c = [0] + breaks + [n_sl]
    fine_breaks = []
    for k, bc in enumerate(breaks):
        a, c = edges_c[k] * r, edges_c[k + 2] * r
        fine_breaks.append(_best_split(fpre, a, min(c, n_fs), bc * r - 2 * r, bc * r + 2 * r))
    planes, bounds_mid, per_wall = [], [], []
    for k, fb in enumerate(fine_breaks):
        a = fine_breaks[k - 1] if k > 0 else 0
        c = fine_breaks[k + 1] if k + 1 < len(fine_breaks) else n_fs
        zb_glob = z_lo + fb * FINE_DZ
        pts3 = []
        for j in range(n_sides):
            pj = [p[:, j : j + 1] for p in fpre]
            if fvalid[max(a, fb - 50) : fb, j].sum() < 5 or fvalid[fb : min(c, fb + 50), j].sum() < 5:
                continue
            bj = _best_split(pj, a, c, fb - 10, fb + 10)
            zb = z_lo + bj * FINE_DZ
            lo_vals = fval[max(a, bj - 30) : bj, j]
            rad = float(np.nanmedian(lo_vals)) if np.isfinite(lo_vals).any() else 0.0
            ang = theta0 + j * step
            pts3.append([centre[0] + rad * np.cos(ang), centre[1] + rad * np.sin(ang), zb])
        per_wall.append([p[2] for p in pts3])
        n_up = np.array([0.0, 0.0, 1.0])
        d = -zb_glob
        if len(pts3) >= 3:
            nn, d_fit, _ = fit_plane(np.array(pts3))
            if nn[2] < 0:
                nn, d_fit = -nn, -d_fit
            if nn[2] > np.cos(np.radians(10.0)):
                n_up, d = nn, d_fit
        planes.append((n_up, float(d)))
        bounds_mid.append(float(-(n_up[0] * centre[0] + n_up[1] * centre[1] + d) / n_up[2]))
    bounds = np.array([z_lo, *bounds_mid, z_hi])
    if np.any(np.diff(bounds) <= 0):
        raise TooFewPointsError("automatic segmentation produced overlapping segments; give segment_bounds by hand.")
    return Segmentation(bounds=bounds, planes=planes, mode="auto",
                        info={"breaks_found": len(planes), "profile_noise_m": float(sigma),
                              "step_heights_per_wall": per_wall})
