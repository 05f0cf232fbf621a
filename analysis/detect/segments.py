"""Segmentation of the tower into vertical modules (spec sections 1, 6, 20).

Manual bounds give horizontal transition planes z = z_i. ``auto`` finds where the walls step
in or change inclination from the apothem profile of the walls themselves: for every wall
direction and thin height slice, the median distance along the wall normal of the points on
that wall's plane patches (:mod:`analysis.detect.tower`: the ground, vegetation, roofs, ledges,
window recesses and a neighbouring facade are not on them). Each segment is a linear function
of height per wall; the breakpoints are found by dynamic programming, their number by a
penalised cost, and a break counts only where the walls seen on both sides of it step in or
change inclination: walls that merely stop being seen (occlusion) leave no break.

Each transition is then read per wall from local planes below and above it. Where the upper
wall is set back, the transition is the upper edge of the lower wall (paper section 2.3: from
the ground the ledge hides the foot of the wall above it); where it overhangs, the foot of the
upper wall; where only the inclination changes, the planes' intersection. The transition plane
is the PCA plane through the per-wall step points (spec section 6), outlying walls left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.detect.extent import Beyond, beyond_end, walls_extent
from analysis.detect.planes import coarse_threshold
from analysis.detect.transitions import MIN_TILT_CHANGE, real_breaks
from analysis.errors import NotATowerError, ParameterError, TooFewPointsError

COARSE_DZ = 0.05
FINE_DZ = 0.01
MIN_SEGMENT_M = 1.0
MAX_EXTENSIONS = 3  # an end moves out over at most this many continuations (each a run of carried slices)
EXTENSION_BREAK_M = 0.3  # a moved end is a candidate break unless the profile has one this close
MAX_BREAKS = 8
# entries (a, b, wall) of the break search's cost computed at once: its six moment sums and their
# temporaries are one float64 array each (8 MB at 2^20). All at once, a 36 m tower's 725 coarse
# slices x 8 walls made 160 MB of them, the analysis's peak of memory with `auto`
COST_BLOCK = 1 << 20
MIN_STEP_M = 0.01  # smallest step-in of the walls taken as a segment limit
QUANTILE = 0.5  # the profile's statistic: the median of the wall patches' points (clutter is already out)
PROFILE_POINTS = 2_000_000  # the profile is built from at most this many points
PROFILE_MIN_POINTS = 5  # a profile slice's median is read from at least this many points of a wall
FILL_FACTORS = (2, 4, 8)  # empty slices are filled from slices this many times as tall (10-40 cm)


@dataclass(frozen=True)
class Segmentation:
    """Centred-frame segment structure: bounds (S+1,) heights of the segment limits at the
    tower centre; planes: S-1 transition planes (n (3,) pointing up, d); steps: per transition
    the per-wall step points (K, 3) its plane was fitted to (``auto``), or None."""

    bounds: np.ndarray
    planes: list
    mode: str
    info: dict = field(default_factory=dict)
    steps: list = field(default_factory=list)
    beyond: list[tuple[Beyond, bool]] = field(default_factory=list)  # auto: what lay beyond each end, taken or not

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
    return Segmentation(
        bounds=np.asarray(bounds, dtype=float), planes=planes, mode="manual", steps=[None] * len(planes)
    )


@dataclass(frozen=True)
class _WallProfile:
    """The wall patches' points as the break search slices them: per point its wall ``j``,
    its distance ``v`` along that wall's normal from the centre and its height ``z``, and the
    points' order by ``v``, which every slicing shares (the search slices the same points
    five times: 5 cm, its coarser fills, 1 cm)."""

    j: np.ndarray
    v: np.ndarray
    z: np.ndarray
    by_v: np.ndarray
    n_sides: int
    z_lo: float

    @staticmethod
    def of(points, wall_dir, centre, theta0: float, n_sides: int, z_lo: float) -> "_WallProfile":
        step = 2 * np.pi / n_sides
        sel = wall_dir >= 0
        j = wall_dir[sel].astype(np.int64)
        q = points[sel, :2] - centre
        ang = theta0 + j * step
        v = q[:, 0] * np.cos(ang) + q[:, 1] * np.sin(ang)
        return _WallProfile(j, v, points[sel, 2], np.argsort(v), n_sides, z_lo)

    def at(self, dz: float, n_sl: int):
        """Median distance along the wall normal per (slice of ``dz``, wall): values (n_sl, N)
        and counts. The points by slice and wall, then by value: the order by value, then a
        stable sort of the groups (a radix sort where they fit 16 bits; a lexsort of both took
        0.14-0.19 s a slicing of 1M points)."""
        n_sides = self.n_sides
        s = np.floor((self.z - self.z_lo) / dz).astype(np.int64)
        ok = (s >= 0) & (s < n_sl)
        key = s * n_sides + self.j
        n_g = n_sl * n_sides
        by_v = self.by_v[ok[self.by_v]]
        k = key[by_v]
        order = by_v[np.argsort(k.astype(np.int16) if n_g <= np.iinfo(np.int16).max else k, kind="stable")]
        ks, vs = key[order], self.v[order]
        cnt = np.bincount(ks, minlength=n_g)
        start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        pick = start + np.floor(QUANTILE * np.maximum(cnt - 1, 0)).astype(np.int64)
        val = np.full(n_g, np.nan)
        has = cnt > 0
        val[has] = vs[pick[has]]
        return val.reshape(n_sl, n_sides), cnt.reshape(n_sl, n_sides)


def _filled(val: np.ndarray, valid: np.ndarray, prof: _WallProfile) -> tuple[np.ndarray, np.ndarray]:
    """The coarse profile with its empty slices filled from coarser ones (2, 4, 8 slices
    wide) where those hold PROFILE_MIN_POINTS: a wall seen obliquely from the ground (a top
    segment at a quarter of the density below it) leaves most 5 cm slices with fewer points
    than a median needs, and a profile without them sees no step there."""
    val, valid, own = val.copy(), valid.copy(), valid.copy()
    n_sl = len(val)
    for f in FILL_FACTORS:
        if valid.all():
            break
        coarse, cnt = prof.at(COARSE_DZ * f, -(-n_sl // f))
        ok = (cnt >= PROFILE_MIN_POINTS) & np.isfinite(coarse)
        rows = np.arange(n_sl) // f
        dense = np.zeros(ok.shape, dtype=bool)
        np.logical_or.at(dense, rows, own)
        # a coarse slice that holds a slice of its own is at an edge (a step, an occluded band),
        # where its median would blur the edge: only a wall that is sparse throughout is filled
        take = ~valid & ok[rows] & ~dense[rows]
        val[take] = coarse[rows][take]
        valid |= take
    return val, valid


def _despike(val: np.ndarray, valid: np.ndarray, sigma: float, width: int = 9) -> np.ndarray:
    """Validity mask without isolated outlier slices: the ground beside the base, the mixed
    slice at a step, a stray cluster. A running median (which keeps true steps sharp) is the
    reference; slices farther than max(6 sigma, 5 mm) from it are dropped."""
    # fill the gaps with the column's median first (they are re-masked below); a column with no
    # valid slice (a wall never seen) gets 0
    seen = valid.any(axis=0)
    col_med = np.zeros(val.shape[1])
    if seen.any():
        col_med[seen] = np.nanmedian(np.where(valid[:, seen], val[:, seen], np.nan), axis=0)
    filled = np.where(valid, val, col_med[None, :])
    # here, not at the top: scipy.ndimage is 0.2 s of the CLI's start, and only the automatic
    # segmentation needs it
    from scipy.ndimage import median_filter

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


def _penalty(sigma: float, n_valid: int, walls_eff: int) -> float:
    """Cost a break must save (BIC-like: 2 parameters per wall and the break's height, times
    log of the slices, with a factor 3 of margin), and at least 2e-4 m^2 per wall so that a
    noise-free profile does not break on rounding."""
    return max(sigma**2 * (2 * walls_eff + 1) * np.log(n_valid) * 3.0, 2e-4 * walls_eff)


def _cost_matrix(pre, n_sl: int, min_len: int) -> np.ndarray:
    """(n_sl + 1, n_sl + 1) the RSS of the walls' line fits on slices [a, b), inf where the
    run is shorter than ``min_len``: rows of a in blocks of about COST_BLOCK entries."""
    cost = np.empty((n_sl + 1, n_sl + 1))
    b_idx = np.arange(n_sl + 1)[None, :]
    rows = max(1, COST_BLOCK // ((n_sl + 1) * pre[0].shape[1]))
    for a0 in range(0, n_sl + 1, rows):
        a_idx = np.arange(a0, min(a0 + rows, n_sl + 1))[:, None]
        shape = (len(a_idx), n_sl + 1)
        block = _rss(pre, np.broadcast_to(a_idx, shape), np.broadcast_to(b_idx, shape))
        cost[a_idx[:, 0]] = np.where(b_idx - a_idx >= min_len, block, np.inf)
    return cost


def _coarse_breaks(val: np.ndarray, valid: np.ndarray, sigma: float, z_lo: float) -> list[int]:
    """Slice indices of the breaks of a coarse profile (n_sl, N): the largest number of breaks
    whose every break is a real change of the walls seen on both sides (a step of at least
    MIN_STEP_M in the mean apothem, or an inclination change of at least MIN_TILT_CHANGE,
    beyond the profile noise) and whose cost gain beats the penalty. Smooth departures from
    straight walls (uneven coverage, bulges) are not segment limits."""
    n_sl = len(val)
    zc = z_lo + (np.arange(n_sl) + 0.5) * COARSE_DZ
    pre = _prefix(zc, val, valid)
    min_len = max(3, int(round(MIN_SEGMENT_M / COARSE_DZ)))
    cost = _cost_matrix(pre, n_sl, min_len)
    k_max = int(min(MAX_BREAKS, n_sl // min_len - 1))
    f, back = [cost[0].copy()], []
    for _ in range(max(k_max, 0)):
        tot = f[-1][:, None] + cost
        arg = np.argmin(tot, axis=0)
        f.append(tot[arg, np.arange(n_sl + 1)])
        back.append(arg)
    total = [fk[n_sl] for fk in f]
    pen = _penalty(sigma, max(int(valid.sum()), 2), max(1, int(valid.any(axis=0).sum())))
    z_edges = z_lo + np.arange(n_sl + 1) * COARSE_DZ

    def solution(k: int) -> list[int]:
        out, b = [], n_sl
        for kk in range(k, 0, -1):
            b = int(back[kk - 1][b])
            out.append(b)
        return sorted(out)

    for k in range(len(total) - 1, 0, -1):
        if not np.isfinite(total[k]) or total[0] - total[k] <= pen * k:
            continue
        cand = solution(k)
        eff = _effects(pre, z_edges, [0, *cand, n_sl], sigma)
        if all(abs(j) >= max(MIN_STEP_M, 4 * sigma) or sl >= max(MIN_TILT_CHANGE, 3 * nz) for j, sl, nz in eff):
            return cand
    return []


def _fine_breaks(prof: _WallProfile, z_hi: float, breaks: list[int]) -> list[float]:
    """The coarse breaks refined on 1 cm slices of the profile (heights, m)."""
    z_lo = prof.z_lo
    n_fs = int(np.ceil((z_hi - z_lo) / FINE_DZ))
    fval, fcnt = prof.at(FINE_DZ, n_fs)
    fvalid = (fcnt >= 3) & np.isfinite(fval)
    fvalid = _despike(fval, fvalid, _noise(fval, fvalid), width=15)
    zf = z_lo + (np.arange(n_fs) + 0.5) * FINE_DZ
    fpre = _prefix(zf, fval, fvalid)
    r = int(COARSE_DZ / FINE_DZ)
    n_sl = int(np.ceil((z_hi - z_lo) / COARSE_DZ))
    edges_c = [0] + breaks + [n_sl]
    out = []
    for k, bc in enumerate(breaks):
        a, c = edges_c[k] * r, edges_c[k + 2] * r
        out.append(z_lo + _best_split(fpre, a, min(c, n_fs), bc * r - 2 * r, bc * r + 2 * r) * FINE_DZ)
    return out


def auto_segments(
    points: np.ndarray,
    n_sides: int,
    rng: np.random.Generator,
    *,
    wall_dir: np.ndarray,
    tower,
    threshold: float | None = None,
) -> Segmentation:
    """Find the tower's vertical extent and its segments from centred points (M, 3), the
    polygon direction ``wall_dir`` (M,) of each point's wall patch (-1: clutter) and the
    tower's polygon (:class:`analysis.detect.tower.Tower`)."""
    on = wall_dir >= 0
    if on.sum() < 50 * n_sides:
        raise NotATowerError(f"too few points lie on wall planes of a regular {n_sides}-gon to find the tower.")
    z_lo, z_hi = walls_extent(points[on, 2], wall_dir[on], n_sides)
    (z_lo, z_hi), beyond = _continued(points[on, 2], wall_dir[on], n_sides, (z_lo, z_hi))
    if z_hi - z_lo < MIN_SEGMENT_M:
        raise NotATowerError(f"the walls found span only {z_hi - z_lo:.2f} m in height: not a tower.")
    m = len(points)
    pick = slice(None) if m <= PROFILE_POINTS else np.sort(rng.choice(m, PROFILE_POINTS, replace=False))
    prof_pts, prof_dir = points[pick], wall_dir[pick]
    centre = np.median(tower.band_centre, axis=0)
    n_sl = int(np.ceil((z_hi - z_lo) / COARSE_DZ))
    prof = _WallProfile.of(prof_pts, prof_dir, centre, tower.theta0, n_sides, z_lo)
    val, cnt = prof.at(COARSE_DZ, n_sl)
    valid = (cnt >= PROFILE_MIN_POINTS) & np.isfinite(val)
    sigma = _noise(val, valid)
    val, valid = _filled(val, valid, prof)
    valid = _despike(val, valid, sigma)
    breaks = _coarse_breaks(val, valid, sigma, z_lo)
    glob = _with_extension_breaks(_fine_breaks(prof, z_hi, breaks), beyond)
    thr = (
        threshold
        if threshold is not None
        else coarse_threshold(points[on][:: max(1, int(on.sum()) // 100_000)], centre, n_sides)
    )
    glob, refined, fitted, left_out = real_breaks(
        points, wall_dir, tower, glob, (z_lo, z_hi), n_sides, rng, thr, MIN_SEGMENT_M
    )
    planes = [(n_up, d) for n_up, d, _ in fitted]
    per_wall = [[] if pts3 is None else pts3[:, 2].tolist() for pts3 in refined]
    bounds = np.array([z_lo, *(mid for _, _, mid in fitted), z_hi])
    if np.any(np.diff(bounds) <= 0):
        raise TooFewPointsError("automatic segmentation produced overlapping segments; give segment_bounds by hand.")
    return Segmentation(
        bounds=bounds,
        planes=planes,
        mode="auto",
        steps=list(refined),
        info={
            "breaks_found": len(planes),
            "profile_noise_m": float(sigma),
            "step_heights_per_wall": per_wall,
            "breaks_left_out": left_out,
        },
        beyond=beyond,
    )


def _with_extension_breaks(glob: list[float], beyond: list) -> list[float]:
    """The profile's breaks and, where an end was moved out over a continuation, the old end:
    the continuation is sparser than the walls below it (that is why the end was found there),
    often too sparse for the profile's slices, yet it may be set back; the transition reading
    (:func:`real_breaks`) keeps the candidate only where the walls step or turn there."""
    out = list(glob)
    for b, extended in beyond:
        if extended and all(abs(b.end - z) > EXTENSION_BREAK_M for z in out):
            out.append(float(b.end))
    return sorted(out)


def _continued(z: np.ndarray, wall: np.ndarray, n_sides: int, ends: tuple[float, float]):
    """The tower's ends moved out while the polygon continues beyond them (at least half the
    walls carry points there over MIN_SEGMENT_M: a sparse top seen obliquely from the ground,
    whose density falls to half of the segment below it, is a segment, not the end), and
    what remains beyond each end: ((z_lo, z_hi), [Beyond, ...]) with each Beyond's
    ``extended`` flag saying whether the end moved over it."""
    out, found = list(ends), []
    for i, side in ((1, "top"), (0, "bottom")):
        for _ in range(MAX_EXTENSIONS):
            b = beyond_end(z, wall, n_sides, out[i], side)
            if b is None:
                break
            if not b.is_segment(n_sides, MIN_SEGMENT_M):
                found.append((b, False))
                break
            found.append((b, True))
            out[i] = b.outer
    return (out[0], out[1]), found
