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


def _best_split(pre, a: int, c: int, lo: int, hi: int) -> int:
    cand = np.arange(max(lo, a + 2), min(hi, c - 2) + 1)
    if len(cand) == 0:
        return (lo + hi) // 2
    cost = _rss(pre, np.full(len(cand), a), cand) + _rss(pre, cand, np.full(len(cand), c))
    return int(cand[np.argmin(cost)])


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
    z_lo, z_hi = np.percentile(zw, [0.1, 99.9])
    if z_hi - z_lo < MIN_SEGMENT_M:
        raise NotATowerError(f"the walls found span only {z_hi - z_lo:.2f} m in height: not a tower.")
    prof_pts = points if m <= 2_000_000 else points[np.sort(rng.choice(m, 2_000_000, replace=False))]
    # coarse profile and DP
    n_sl = int(np.ceil((z_hi - z_lo) / COARSE_DZ))
    val, cnt = _profile(prof_pts, centre, theta0, n_sides, z_lo, COARSE_DZ, n_sl)
    valid = (cnt >= 5) & np.isfinite(val)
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
    # noise of the profile from first differences (robust to the few jumps)
    dv = np.diff(val, axis=0)[valid[1:] & valid[:-1]]
    sigma = 1.4826 * np.median(np.abs(dv - np.median(dv))) / np.sqrt(2) if dv.size else 0.0
    n_valid = max(int(valid.sum()), 2)
    walls_eff = max(1, int(valid.any(axis=0).sum()))
    pen = max(sigma**2 * (2 * walls_eff + 1) * np.log(n_valid) * 3.0, 2e-4 * walls_eff)
    k_best = 0
    for k in range(1, len(total)):
        if np.isfinite(total[k]) and total[k_best] - total[k] > pen * (k - k_best):
            k_best = k
    breaks = []
    b = n_sl
    for k in range(k_best, 0, -1):
        b = int(back[k - 1][b])
        breaks.append(b)
    breaks = sorted(breaks)
    # refine on 1 cm slices
    n_fs = int(np.ceil((z_hi - z_lo) / FINE_DZ))
    fval, fcnt = _profile(prof_pts, centre, theta0, n_sides, z_lo, FINE_DZ, n_fs)
    fvalid = (fcnt >= 3) & np.isfinite(fval)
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
