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
from analysis.wall_planes import candidate_planes, coarse_threshold, orientation, rough_centre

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

    def assign(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Segment index (M,) of each point, -1 outside [z_0 - margin, z_S + margin]."""
        z = points[:, 2]
        idx = np.zeros(len(points), dtype=np.int32)
        for n, d in self.planes:
            idx += (points @ n + d >= 0).astype(np.int32)
        idx[(z < self.bounds[0] - margin) | (z > self.bounds[-1] + margin)] = -1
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
    return np.where(bad, np.nan, slope), np.where(bad, np.nan, icpt), np.where(bad, np.nan, czz)


def _effects(pre, z_edges: np.ndarray, cuts: list[int], sigma: float) -> list[tuple[float, float, float]]:
    """(mean jump of the apothem over the walls (m), RMS change of wall slope, the RMS change
    that profile noise ``sigma`` alone gives) at every interior cut of ``cuts``."""
    out = []
    for k in range(1, len(cuts) - 1):
        a, b, c = cuts[k - 1], cuts[k], cuts[k + 1]
        s1, i1, c1 = _line(pre, a, b)
        s2, i2, c2 = _line(pre, b, c)
        zb = z_edges[b]
        jump = (s2 * zb + i2) - (s1 * zb + i1)
        ok = np.isfinite(jump)
        if not ok.any():
            out.append((0.0, 0.0, np.inf))
            continue
        noise = sigma * np.sqrt(np.mean(1 / c1[ok] + 1 / c2[ok]))
        out.append((float(np.mean(jump[ok])), float(np.sqrt(np.mean((s2[ok] - s1[ok]) ** 2))), float(noise)))
    return out


def _best_split(pre, a: int, c: int, lo: int, hi: int) -> int:
    cand = np.arange(max(lo, a + 2), min(hi, c - 2) + 1)
    if len(cand) == 0:
        return (lo + hi) // 2
    cost = _rss(pre, np.full(len(cand), a), cand) + _rss(pre, cand, np.full(len(cand), c))
    # Splits inside a gap of dropped slices cost the same: take the middle of the tie.
    ties = cand[cost <= cost.min() + 1e-12 * max(1.0, abs(cost.min()))]
    return int(ties[len(ties) // 2])


def half_density_edge(z: np.ndarray, inner: tuple[float, float], outer: float, bin_m: float = 0.01) -> float | None:
    """Height where the density of the heights ``z`` falls to half of its median over the
    ``inner`` interval, searching from ``inner`` towards ``outer`` (above or below it).

    Noise blurs a surface's edge symmetrically, so its half-density height is unbiased, unlike
    an extreme value (pulled out by the noise, the roof and the ground). None when the inner
    interval holds too few points."""
    up = outer > inner[1]
    lo = min(inner[0], outer)
    hi = max(inner[1], outer)
    n_b = max(int(np.ceil((hi - lo) / bin_m)), 1)
    sel = (z >= lo) & (z < hi)
    hist = np.bincount(((z[sel] - lo) / bin_m).astype(np.int64).clip(0, n_b - 1), minlength=n_b).astype(float)
    smooth = np.convolve(hist, np.ones(5) / 5, mode="same")
    i0, i1 = int((inner[0] - lo) / bin_m), int(np.ceil((inner[1] - lo) / bin_m))
    ref = float(np.median(smooth[i0:i1])) if i1 > i0 else 0.0
    if ref * (i1 - i0) < 20:
        return None
    # The wall ends where its density halves, or where it doubles: a roof or the ground meeting
    # the wall adds a band of points that are not wall.
    off = (smooth < 0.5 * ref) | (smooth > 2.0 * ref)
    if up:
        beyond = np.flatnonzero(off[i1:])
        return lo + (i1 + (beyond[0] if beyond.size else n_b - i1)) * bin_m
    beyond = np.flatnonzero(off[:i0])
    return lo + ((beyond[-1] + 1) if beyond.size else 0) * bin_m


def _extent(zw: np.ndarray) -> tuple[float, float]:
    """Bottom and top (m) of the walls from the heights (K,) of wall points."""
    lo, hi = np.percentile(zw, [0.05, 99.95])
    mid_lo, mid_hi = np.percentile(zw, [5, 95])
    r = min(1.0, 0.25 * (mid_hi - mid_lo))
    z0 = half_density_edge(zw, (mid_lo, mid_lo + r), lo - 0.05)
    z1 = half_density_edge(zw, (mid_hi - r, mid_hi), hi + 0.05)
    return (float(lo) if z0 is None else z0), (float(hi) if z1 is None else z1)


def _refine_transition(sub: np.ndarray, zb: float, z_below: float, z_above: float, n_sides: int,
                       rng: np.random.Generator, threshold: float | None):
    """Per-wall step points (K, 3) of one transition from the wall planes on both sides.

    A step (the upper wall set in by more than twice the inlier threshold): the mean of the
    half-density top of the lower wall's inliers and bottom of the upper wall's. An
    inclination change (the planes meet): the height of their intersection line at the wall
    centre. None when either side cannot be fitted."""
    from analysis.wall_planes import fit_wall_planes

    margin = 0.15
    lo_sel = (sub[:, 2] > max(z_below, zb - 3.0)) & (sub[:, 2] < zb - margin)
    up_sel = (sub[:, 2] > zb + margin) & (sub[:, 2] < min(z_above, zb + 3.0))
    try:
        low = fit_wall_planes(sub[lo_sel], n_sides, rng, threshold=threshold, what="transition")
        upp = fit_wall_planes(sub[up_sel], n_sides, rng, threshold=threshold, what="transition")
    except Exception:  # too few points near a short segment: keep the profile's estimate
        return None
    thr = max(low.threshold_m, upp.threshold_m)
    centre = rough_centre(sub[lo_sel | up_sel])
    win = (sub[:, 2] > zb - 1.2) & (sub[:, 2] < zb + 1.2)
    near = sub[win]
    pts = []
    az_up = np.arctan2(upp.normals[:, 1], upp.normals[:, 0])
    for j in range(n_sides):
        nl, dl = low.normals[j], low.d[j]
        k = int(np.argmin(np.abs(np.angle(np.exp(1j * (az_up - np.arctan2(nl[1], nl[0])))))))
        nu, du = upp.normals[k], upp.d[k]
        # the wall centre at height zb: from the rough centre along the wall's normal
        nh = nl[:2] / np.linalg.norm(nl[:2])
        s = -(nl[:2] @ centre + nl[2] * zb + dl) / (nl[:2] @ nh)
        q = np.array([*(centre + s * nh), zb])
        gap = nu @ q + du
        if abs(gap) > 2 * thr:
            dist_l = np.abs(near @ nl + dl)
            dist_u = np.abs(near @ nu + du)
            side = (near[:, :2] - centre) @ nh > 0.5 * s
            zl = near[(dist_l < thr) & side, 2]
            zu = near[(dist_u < thr) & side, 2]
            top = half_density_edge(zl, (zb - 1.0, zb - 0.25), zb + 0.5)
            bot = half_density_edge(zu, (zb + 0.25, zb + 1.0), zb - 0.5)
            if top is None or bot is None:
                continue
            zj = 0.5 * (top + bot)
        else:
            w = np.cross(nl, nu)
            if np.linalg.norm(w[:2]) < 1e-9 or np.linalg.norm(w) < np.sin(np.radians(0.05)):
                continue
            a = np.array([nl, nu, w])
            p0 = np.linalg.solve(a, np.array([-dl, -du, w @ q]))
            t = ((q[:2] - p0[:2]) @ w[:2]) / (w[:2] @ w[:2])
            zj = p0[2] + t * w[2]
        if abs(zj - zb) < 0.3:
            pts.append([q[0], q[1], zj])
    return np.array(pts) if len(pts) >= 3 else None


def auto_segments(points: np.ndarray, n_sides: int, rng: np.random.Generator, *, threshold: float | None = None) -> Segmentation:
    """Find the tower's vertical extent and its segments from centred points (M, 3)."""
    m = len(points)
    sub = points if m <= 300_000 else points[np.sort(rng.choice(m, 300_000, replace=False))]
    centre = rough_centre(sub)
    thr = threshold if threshold is not None else coarse_threshold(sub, centre, n_sides)
    cands = candidate_planes(sub, centre, n_sides, thr, rng, max_planes=6 * n_sides + 8, min_share=0.015)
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
    breaks: list[int] = []
    for k in range(len(total) - 1, 0, -1):
        if not np.isfinite(total[k]) or total[0] - total[k] <= pen * k:
            continue
        cand = solution(k)
        eff = _effects(pre, z_edges, [0, *cand, n_sl], sigma)
        if all(abs(j) >= max(MIN_STEP_M, 4 * sigma) or sl >= max(MIN_TILT_CHANGE, 3 * nz) for j, sl, nz in eff):
            breaks = cand
            break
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
    glob = [z_lo + fb * FINE_DZ for fb in fine_breaks]
    for k, zb in enumerate(glob):
        z_below = glob[k - 1] if k > 0 else z_lo
        z_above = glob[k + 1] if k + 1 < len(glob) else z_hi
        pts3 = _refine_transition(sub, zb, z_below, z_above, n_sides, rng, threshold)
        n_up, d = np.array([0.0, 0.0, 1.0]), -zb
        if pts3 is not None:
            per_wall.append(pts3[:, 2].tolist())
            nn, d_fit, _ = fit_plane(pts3)
            if nn[2] < 0:
                nn, d_fit = -nn, -d_fit
            if nn[2] > np.cos(np.radians(10.0)):
                n_up, d = nn, d_fit
            else:
                d = -float(np.mean(pts3[:, 2]))
        else:
            per_wall.append([])
        planes.append((n_up, float(d)))
        bounds_mid.append(float(-(n_up[0] * centre[0] + n_up[1] * centre[1] + d) / n_up[2]))
    bounds = np.array([z_lo, *bounds_mid, z_hi])
    if np.any(np.diff(bounds) <= 0):
        raise TooFewPointsError("automatic segmentation produced overlapping segments; give segment_bounds by hand.")
    return Segmentation(bounds=bounds, planes=planes, mode="auto",
                        info={"breaks_found": len(planes), "profile_noise_m": float(sigma),
                              "step_heights_per_wall": per_wall})
