"""Segmentation of the tower into vertical modules (spec sections 1, 6, 20).

Manual bounds give horizontal transition planes z = z_i. ``auto`` finds where the walls step
in or change inclination from the apothem profile of the walls themselves: for every wall
direction and thin height slice, the median distance along the wall normal of the points on
that wall's plane patches (:mod:`analysis.tower`: the ground, vegetation, roofs, ledges,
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
from itertools import combinations

import numpy as np

from scipy.ndimage import median_filter

from analysis._geometry import fit_plane
from analysis.errors import NotATowerError, ParameterError, TooFewPointsError
from analysis.wall_planes import coarse_threshold, direction_plane

COARSE_DZ = 0.05
FINE_DZ = 0.01
MIN_SEGMENT_M = 1.0
MAX_BREAKS = 8
MIN_STEP_M = 0.01  # smallest step-in of the walls taken as a segment limit
MIN_TILT_CHANGE = np.tan(np.radians(0.25))  # smallest change of wall inclination (RMS over walls)
QUANTILE = 0.5  # the profile's statistic: the median of the wall patches' points (clutter is already out)
PROFILE_POINTS = 2_000_000  # the profile is built from at most this many points
STEP_POINTS = 20_000  # a local plane near a transition is found from at most this many patch points
EDGE_BIN_POINTS = 4  # a half-density edge's bins hold at least this many points on average inside
NEAR_M = 0.25  # local planes near a transition start this far from the profile's break
LOCAL_M = 2.5  # ... and reach this far
MAX_SHIFT_M = 0.7  # a wall's step point farther than this from the profile's break is not used (the
# profile has a gap of a patch or two at every step: its break can be half a metre off, ALS)
EDGE_INNER_M = (0.8, 1.5)  # a wall's density is measured this far inside it from the profile's break
EDGE_REACH_M = 1.0  # ... and its end searched this far beyond the break
LEDGE_MIN_POINTS = 30  # a ledge is read where this many points lie on it (in a wall's sector)
LEDGE_FLAT_M = 0.06  # ... within this of their median height (ALS noise: 2 cm)
SECTOR_MIDDLE = 0.7  # step heights are read on the middle of each wall's sector (not its corners)
EXTENT_GROUP_M = 0.05  # walls whose foot (top) is within this of the lowest foot (highest top) fix the end
STEP_OUTLIER_M = 0.03  # a wall's step point this far off the walls' consensus plane is left out
MAX_TRANSITION_TILT_DEG = 10.0  # a transition plane steeper than this is not one (spec 6)
MIN_EVIDENCE_WALLS = 2  # a transition is confirmed by at least this many walls seen on both sides
CONSENSUS_TILT_DEG = 2.0  # the walls' step points agree on a plane this close to square to the tower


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
    return Segmentation(bounds=np.asarray(bounds, dtype=float), planes=planes, mode="manual", steps=[None] * len(planes))


def _profile(points: np.ndarray, wall_dir: np.ndarray, centre: np.ndarray, theta0: float, n_sides: int, z_lo: float,
             dz: float, n_sl: int):
    """Median distance along the wall normal of the wall patches' points, per (slice, wall):
    values (n_sl, N) and counts."""
    step = 2 * np.pi / n_sides
    sel = wall_dir >= 0
    j = wall_dir[sel].astype(np.int64)
    q = points[sel, :2] - centre
    ang = theta0 + j * step
    v = q[:, 0] * np.cos(ang) + q[:, 1] * np.sin(ang)
    s = np.floor((points[sel, 2] - z_lo) / dz).astype(np.int64)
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
    # fill the gaps with the column's median first (they are re-masked below); a column with no
    # valid slice (a wall never seen) gets 0
    seen = valid.any(axis=0)
    col_med = np.zeros(val.shape[1])
    if seen.any():
        col_med[seen] = np.nanmedian(np.where(valid[:, seen], val[:, seen], np.nan), axis=0)
    filled = np.where(valid, val, col_med[None, :])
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
    # sparse points (ALS walls): bins wide enough to hold a few points each inside
    n_in = np.count_nonzero((z >= inner[0]) & (z < inner[1]))
    bin_m = max(bin_m, EDGE_BIN_POINTS * (inner[1] - inner[0]) / max(n_in, 1))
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
        k = i1 + (beyond[0] if beyond.size else n_b - i1)
        edge = lo + k * bin_m
    else:
        beyond = np.flatnonzero(off[:i0])
        k = (beyond[-1] + 1) if beyond.size else 0
        edge = lo + k * bin_m
    return edge


def _halves(z: np.ndarray, signed: np.ndarray | None):
    """The heights of a wall's inliers outside and inside its plane (or all of them)."""
    if signed is None:
        return (z,)
    return z[signed > 0], z[signed <= 0]


def _extent(zw: np.ndarray, signed: np.ndarray | None = None) -> tuple[float, float]:
    """Bottom and top (m) of a wall from the heights (K,) of its points: half-density edges.

    A horizontal surface meeting the wall (the ground outside its foot, a roof inside its top)
    adds points on one side of the inlier band only: read with ``signed`` (the points' signed
    distances to the plane) on each half, the clean half's edge lies farther out (the lower
    foot, the higher top), and that is the wall's."""
    lo, hi = np.percentile(zw, [0.05, 99.95])
    mid_lo, mid_hi = np.percentile(zw, [5, 95])
    r = min(1.0, 0.25 * (mid_hi - mid_lo))
    ends0, ends1 = [], []
    for zh in _halves(zw, signed):
        ends0.append(half_density_edge(zh, (mid_lo, mid_lo + r), lo - 0.05))
        ends1.append(half_density_edge(zh, (mid_hi - r, mid_hi), hi + 0.05))
    e0 = [e for e in ends0 if e is not None]
    e1 = [e for e in ends1 if e is not None]
    return (min(e0) if e0 else float(lo)), (max(e1) if e1 else float(hi))


def walls_extent(z: np.ndarray, wall: np.ndarray, n_sides: int, min_points: int = 50,
                 signed: np.ndarray | None = None) -> tuple[float, float]:
    """The tower's bottom and top (m): the lowest wall's foot and the highest wall's top, from
    per-wall half-density edges of the heights ``z`` (K,) of points of walls ``wall`` (K,).
    Per wall, because bushes, a neighbour or a lower roof hide the foot or top of some walls
    only; a combined histogram would put the tower's ends where most walls are hidden."""
    return walls_extent_spread(z, wall, n_sides, min_points, signed)[:2]


def walls_extent_spread(z: np.ndarray, wall: np.ndarray, n_sides: int, min_points: int = 50,
                        signed: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """:func:`walls_extent` and the scatter (m) of the per-wall feet and tops that fixed them
    (0 when one wall alone did): how well the ends are known."""
    seen = [k for k in range(n_sides) if np.count_nonzero(wall == k) >= min_points]
    if not seen:
        lo, hi = _extent(z, signed)
        return lo, hi, 0.0, 0.0
    part = (lambda m: None) if signed is None else (lambda m: signed[m])  # noqa: E731
    ends = np.array([_extent(z[wall == k], part(wall == k)) for k in seen])
    # the walls that reach (nearly) the lowest foot, and the highest top, together: their
    # combined heights give a steadier edge than the lowest single wall's
    g_lo = ends[:, 0] < ends[:, 0].min() + EXTENT_GROUP_M
    g_hi = ends[:, 1] > ends[:, 1].max() - EXTENT_GROUP_M
    low = np.isin(wall, np.array(seen)[g_lo])
    high = np.isin(wall, np.array(seen)[g_hi])
    spread_lo = float(np.std(ends[g_lo, 0], ddof=1)) if g_lo.sum() > 1 else 0.0
    spread_hi = float(np.std(ends[g_hi, 1], ddof=1)) if g_hi.sum() > 1 else 0.0
    return _extent(z[low], part(low))[0], _extent(z[high], part(high))[1], spread_lo, spread_hi


def _side_planes(points, wall_dir, k: int, u, step, sel_lo, sel_up, thr, rng):
    """Local planes of wall k below and above a transition (or None), from its patch points."""
    out = []
    for sel in (sel_lo, sel_up):
        idx = np.flatnonzero(sel & (wall_dir == k))
        if len(idx) > STEP_POINTS:
            idx = np.sort(rng.choice(idx, STEP_POINTS, replace=False))
        out.append(direction_plane(points[idx], u, step, thr, rng, 20))
    return out


def _edge_height(zs: np.ndarray, signed: np.ndarray, zb: float, up: bool, clean: int = 0) -> float | None:
    """The half-density end of the heights of a wall's inliers near a transition at ``zb``:
    the top of the wall below it (``up``) or the foot of the wall above it. The ledge (or the
    soffit of an overhang) adds points to one half of the inlier band: ``clean`` +1 or -1 reads
    the end on the other half (outside or inside the plane); 0, when it is not known which,
    reads both and takes the farther end (see _extent)."""
    ends = []
    halves = _halves(zs, signed)
    for zh in halves if clean == 0 else (halves[0] if clean > 0 else halves[1],):
        if up:
            ends.append(half_density_edge(zh, (zb - EDGE_INNER_M[1], zb - EDGE_INNER_M[0]), zb + EDGE_REACH_M))
        else:
            ends.append(half_density_edge(zh, (zb + EDGE_INNER_M[0], zb + EDGE_INNER_M[1]), zb - EDGE_REACH_M))
    ends = [e for e in ends if e is not None]
    if not ends:
        return None
    return max(ends) if up else min(ends)


def _ledge_height(side: np.ndarray, low, upp, zb: float, thr: float) -> float | None:
    """Height of the ledge of a set-back wall, where it is seen (from above: ALS, a drone, a
    neighbouring roof): the median height of the points between the lower wall's plane and the
    upper wall's, near the transition, when they are many and lie on one level. It is the
    upper edge of the lower wall itself, and more precise than that edge's sparse points."""
    sd_low = side @ low[0] + low[1]
    sd_up = side @ upp[0] + upp[1]
    z = side[:, 2]
    on = (sd_low < -thr) & (sd_up > thr) & (np.abs(z - zb) < EDGE_REACH_M)
    if on.sum() < LEDGE_MIN_POINTS:
        return None
    zl = z[on]
    med = float(np.median(zl))
    zl = zl[np.abs(zl - med) < LEDGE_FLAT_M]
    if len(zl) < LEDGE_MIN_POINTS or 1.4826 * np.median(np.abs(zl - np.median(zl))) > LEDGE_FLAT_M / 2:
        return None
    return float(np.median(zl))


def _wall_step(near, planes, u, centre, zb: float, thr: float, n_sides: int) -> float | None:
    """Height of one wall's transition (see the module docstring) from its local planes below
    and above (either may be None) and the points ``near`` (K, 3) the transition; or None."""
    low, upp = planes
    ref = low if low is not None else upp
    n, d = ref[0], ref[1]
    s = -(n[:2] @ centre + n[2] * zb + d) / (n[:2] @ u)  # the wall's middle at zb, on its plane
    q = np.array([*(centre + s * u), zb])
    rel = near[:, :2] - centre
    ang = np.abs(np.angle((rel[:, 0] + 1j * rel[:, 1]) * np.exp(-1j * np.arctan2(u[1], u[0]))))
    side = near[ang < SECTOR_MIDDLE * np.pi / n_sides]

    def on(pl):
        sd = side @ pl[0] + pl[1]
        keep = np.abs(sd) < thr
        return side[keep, 2], sd[keep]

    if low is None or upp is None:
        return _edge_height(*on(ref), zb, up=low is not None)
    gap = upp[0] @ q + upp[1]  # > 0: the lower wall's point is outside the upper wall (set back)
    if gap > 2 * thr:
        ledge = _ledge_height(side, low, upp, zb, thr)
        if ledge is not None:
            return ledge
    if abs(gap) > 2 * thr:
        # set back: the ledge lies inside the lower wall's plane and outside the upper one's;
        # an overhang's soffit the other way round
        sgn = 1 if gap > 0 else -1
        top, bot = _edge_height(*on(low), zb, True, clean=sgn), _edge_height(*on(upp), zb, False, clean=-sgn)
        first, second = (top, bot) if gap > 0 else (bot, top)
        return first if first is not None else second
    w = np.cross(low[0], upp[0])
    if np.linalg.norm(w[:2]) < 1e-9 or np.linalg.norm(w) < np.sin(np.radians(0.05)):
        return None
    p0 = np.linalg.solve(np.array([low[0], upp[0], w]), np.array([-low[1], -upp[1], w @ q]))
    t = ((q[:2] - p0[:2]) @ w[:2]) / (w[:2] @ w[:2])
    return float(p0[2] + t * w[2])


def _refine_transition(points, wall_dir, tower, zb: float, z_below: float, z_above: float, n_sides: int,
                       rng: np.random.Generator, thr: float):
    """Per-wall step points (K, 3) of the transition found near ``zb`` (outlying walls left
    out; None when fewer than 3 walls say where it is), and whether the walls seen on both
    sides of it really step in or change inclination there (spec 20): the profile's break
    only proposes a transition, the local planes of each wall decide."""
    step = 2 * np.pi / n_sides
    z = points[:, 2]
    sel_lo = (z > max(z_below + NEAR_M, zb - LOCAL_M)) & (z < zb - NEAR_M)
    sel_up = (z > zb + NEAR_M) & (z < min(z_above - NEAR_M, zb + LOCAL_M))
    near = points[(z > zb - EDGE_INNER_M[1] - 0.1) & (z < zb + EDGE_INNER_M[1] + 0.1)]
    centre = tower.centre_at(zb)
    pts, changes = [], []
    for k in range(n_sides):
        a = tower.theta0 + k * step
        u = np.array([np.cos(a), np.sin(a)])
        planes = _side_planes(points, wall_dir, k, u, step, sel_lo, sel_up, thr, rng)
        if planes[0] is None and planes[1] is None:
            continue
        if planes[0] is not None and planes[1] is not None:
            changes.append(_change(planes, u, centre, zb, thr))
        zk = _wall_step(near, planes, u, centre, zb, thr, n_sides)
        if zk is not None and abs(zk - zb) < MAX_SHIFT_M:
            pts.append([*(centre + tower.apothem_at(zb) * u), zk])
    real = _is_change(changes)
    if len(pts) < 3:
        return None, real
    return _consensus(np.array(pts), tower.axis_direction()), real


def _consensus(pts: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The per-wall step points that agree on one plane: of every plane through three of them
    and within CONSENSUS_TILT_DEG of square to the tower's axis ``up`` (a course of masonry),
    the one most points lie within STEP_OUTLIER_M of, the least tilted of those (a wall whose
    edge was misread, behind a tree or on a sparse top, is left out)."""
    if len(pts) <= 3:
        return pts
    best, best_key = np.ones(len(pts), dtype=bool), (0, 0.0)
    for tri in combinations(range(len(pts)), 3):
        n, d, _ = fit_plane(pts[list(tri)])
        tilt = float(np.degrees(np.arccos(min(1.0, abs(n @ up)))))
        if tilt > CONSENSUS_TILT_DEG:
            continue
        near = np.abs(pts @ n + d) / abs(n[2]) < STEP_OUTLIER_M
        key = (int(near.sum()), -tilt)
        if key > best_key:
            best, best_key = near, key
    return pts[best] if best_key[0] >= 3 else pts


def _change(planes, u, centre, zb: float, thr: float) -> tuple[bool, float, float]:
    """One wall's evidence at a transition: (a step: the upper plane set in or out by more
    than twice the threshold at the wall's middle; the angle (rad) between the planes; that
    angle's noise from the planes' support)."""
    (nl, dl, sl), (nu, du, su) = planes
    s_ = -(nl[:2] @ centre + nl[2] * zb + dl) / (nl[:2] @ u)
    q = np.array([*(centre + s_ * u), zb])
    angle = float(np.arctan2(np.linalg.norm(np.cross(nl, nu)), abs(nl @ nu)))
    extent = LOCAL_M - NEAR_M
    noise = float(np.hypot(*(thr / 3 / (extent * np.sqrt(max(n, 12) / 12)) for n in (sl, su))))
    return bool(abs(nu @ q + du) > 2 * thr), angle, noise


def _is_change(changes: list) -> bool:
    """A transition is real when the walls seen on both sides of it step (half of them or
    more), or change inclination by MIN_TILT_CHANGE (RMS over them, beyond their planes'
    noise). Walls that merely stop being seen give no evidence either way."""
    if len(changes) < MIN_EVIDENCE_WALLS:
        return False  # no wall seen on both sides: nothing shows a step or an inclination change
    steps = sum(c[0] for c in changes)
    if steps >= max(1, len(changes) / 2):
        return True
    rms = float(np.sqrt(np.mean([c[1] ** 2 for c in changes])))
    noise = float(np.sqrt(np.mean([c[2] ** 2 for c in changes])))
    return rms >= max(np.arctan(MIN_TILT_CHANGE), 3 * noise)


def _penalty(sigma: float, n_valid: int, walls_eff: int) -> float:
    """Cost a break must save (BIC-like: 2 parameters per wall and the break's height, times
    log of the slices, with a factor 3 of margin), and at least 2e-4 m^2 per wall so that a
    noise-free profile does not break on rounding."""
    return max(sigma**2 * (2 * walls_eff + 1) * np.log(n_valid) * 3.0, 2e-4 * walls_eff)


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
    a_idx = np.arange(n_sl + 1)[:, None]
    b_idx = np.arange(n_sl + 1)[None, :]
    cost = _rss(pre, np.broadcast_to(a_idx, (n_sl + 1, n_sl + 1)), np.broadcast_to(b_idx, (n_sl + 1, n_sl + 1)))
    cost = np.where(b_idx - a_idx >= min_len, cost, np.inf)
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


def _fine_breaks(prof_pts, wall_dir, centre, theta0, n_sides, z_lo, z_hi, breaks: list[int]) -> list[float]:
    """The coarse breaks refined on 1 cm slices of the profile (heights, m)."""
    n_fs = int(np.ceil((z_hi - z_lo) / FINE_DZ))
    fval, fcnt = _profile(prof_pts, wall_dir, centre, theta0, n_sides, z_lo, FINE_DZ, n_fs)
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


def _transition_plane(pts3, zb: float, centre) -> tuple[np.ndarray, float, float]:
    """(normal pointing up, d, height at the tower's centre) of the PCA plane through the
    per-wall step points (spec 6); horizontal through their mean when that plane is steep or
    the points are too few."""
    n_up, d = np.array([0.0, 0.0, 1.0]), -zb
    if pts3 is not None:
        nn, d_fit, _ = fit_plane(pts3)
        if nn[2] < 0:
            nn, d_fit = -nn, -d_fit
        if nn[2] > np.cos(np.radians(MAX_TRANSITION_TILT_DEG)) and len(pts3) >= 3:
            n_up, d = nn, d_fit
        else:
            d = -float(np.mean(pts3[:, 2]))
    return n_up, float(d), float(-(n_up[0] * centre[0] + n_up[1] * centre[1] + d) / n_up[2])


def _real_breaks(points, wall_dir, tower, glob: list[float], z_lo: float, z_hi: float, n_sides: int, rng, thr: float):
    """The profile's breaks whose walls confirm them, each with its per-wall step points: a
    break the local planes do not confirm is dropped (the first such, then all are read again
    with their new neighbours) until every break left is real."""
    glob = list(glob)
    while True:
        refined, real = [], []
        for k, zb in enumerate(glob):
            z_below = glob[k - 1] if k > 0 else z_lo
            z_above = glob[k + 1] if k + 1 < len(glob) else z_hi
            pts3, ok = _refine_transition(points, wall_dir, tower, zb, z_below, z_above, n_sides, rng, thr)
            refined.append(pts3)
            real.append(ok)
        if all(real):
            return glob, refined
        del glob[real.index(False)]


def auto_segments(points: np.ndarray, n_sides: int, rng: np.random.Generator, *, wall_dir: np.ndarray, tower,
                  threshold: float | None = None) -> Segmentation:
    """Find the tower's vertical extent and its segments from centred points (M, 3), the
    polygon direction ``wall_dir`` (M,) of each point's wall patch (-1: clutter) and the
    tower's polygon (:class:`analysis.tower.Tower`)."""
    on = wall_dir >= 0
    if on.sum() < 50 * n_sides:
        raise NotATowerError(f"too few points lie on wall planes of a regular {n_sides}-gon to find the tower.")
    z_lo, z_hi = walls_extent(points[on, 2], wall_dir[on], n_sides)
    if z_hi - z_lo < MIN_SEGMENT_M:
        raise NotATowerError(f"the walls found span only {z_hi - z_lo:.2f} m in height: not a tower.")
    m = len(points)
    pick = slice(None) if m <= PROFILE_POINTS else np.sort(rng.choice(m, PROFILE_POINTS, replace=False))
    prof_pts, prof_dir = points[pick], wall_dir[pick]
    centre = np.median(tower.band_centre, axis=0)
    n_sl = int(np.ceil((z_hi - z_lo) / COARSE_DZ))
    val, cnt = _profile(prof_pts, prof_dir, centre, tower.theta0, n_sides, z_lo, COARSE_DZ, n_sl)
    valid = (cnt >= 5) & np.isfinite(val)
    sigma = _noise(val, valid)
    valid = _despike(val, valid, sigma)
    breaks = _coarse_breaks(val, valid, sigma, z_lo)
    glob = _fine_breaks(prof_pts, prof_dir, centre, tower.theta0, n_sides, z_lo, z_hi, breaks)
    thr = threshold if threshold is not None else coarse_threshold(points[on][:: max(1, int(on.sum()) // 100_000)],
                                                                   centre, n_sides)
    glob, refined = _real_breaks(points, wall_dir, tower, glob, z_lo, z_hi, n_sides, rng, thr)
    planes, bounds_mid, per_wall, steps = [], [], [], []
    for zb, pts3 in zip(glob, refined):
        per_wall.append([] if pts3 is None else pts3[:, 2].tolist())
        steps.append(pts3)
        n_up, d, mid = _transition_plane(pts3, zb, tower.centre_at(zb))
        planes.append((n_up, d))
        bounds_mid.append(mid)
    bounds = np.array([z_lo, *bounds_mid, z_hi])
    if np.any(np.diff(bounds) <= 0):
        raise TooFewPointsError("automatic segmentation produced overlapping segments; give segment_bounds by hand.")
    return Segmentation(bounds=bounds, planes=planes, mode="auto", steps=steps,
                        info={"breaks_found": len(planes), "profile_noise_m": float(sigma),
                              "step_heights_per_wall": per_wall})
