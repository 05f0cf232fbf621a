"""A transition between segments, read on the walls (spec 6): local planes of each wall just
below and just above the profile's break, the height where the wall steps in (a ledge's
edge, the foot of the set-back wall) or where the two planes meet (a change of inclination),
and the transition plane through the walls' step points. A break the walls seen on both
sides of it do not confirm is not a transition: occlusion is not a segment boundary (spec
20)."""

from __future__ import annotations

from itertools import combinations

import numpy as np

from analysis.core.geometry import fit_plane
from analysis.detect.extent import half_density_edge
from analysis.detect.extent import halves as split_halves
from analysis.detect.planes import direction_plane

MIN_TILT_CHANGE = np.tan(np.radians(0.25))  # smallest change of wall inclination (RMS over walls)


STEP_POINTS = 20_000  # a local plane near a transition is found from at most this many patch points
NEAR_M = 0.25  # local planes near a transition start this far from the profile's break
LOCAL_M = 2.5  # ... and reach this far
MAX_SHIFT_M = 0.7  # a wall's step point farther than this from the profile's break is not used (the
# profile has a gap of a patch or two at every step: its break can be half a metre off, ALS)
EDGE_INNER_M = (0.8, 1.5)  # a wall's density is measured this far inside it from the profile's break
EDGE_REACH_M = 1.0  # ... and its end searched this far beyond the break
LEDGE_MIN_POINTS = 30  # a ledge is read where this many points lie on it (in a wall's sector)
LEDGE_FLAT_M = 0.06  # ... within this of their median height (ALS noise: 2 cm)
SECTOR_MIDDLE = 0.7  # step heights are read on the middle of each wall's sector (not its corners)
STEP_OUTLIER_M = 0.03  # a wall's step point this far off the walls' consensus plane is left out
MAX_TRANSITION_TILT_DEG = 10.0  # a transition plane steeper than this is not one (spec 6)
MIN_EVIDENCE_WALLS = 2  # a transition is confirmed by at least this many walls seen on both sides
CONSENSUS_TILT_DEG = 2.0  # the walls' step points agree on a plane this close to square to the tower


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
    halves = split_halves(zs, signed)
    for zh in halves if clean == 0 else (halves[0] if clean > 0 else halves[1],):
        if up:
            inner, outer = (zb - EDGE_INNER_M[1], zb - EDGE_INNER_M[0]), zb + EDGE_REACH_M
        else:
            inner, outer = (zb + EDGE_INNER_M[0], zb + EDGE_INNER_M[1]), zb - EDGE_REACH_M
        # a window or a hidden patch just inside the transition is not the wall's end
        ends.append(half_density_edge(zh, inner, outer, through_gaps=True))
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


def _refine_transition(
    points,
    wall_dir,
    tower,
    zb: float,
    z_below: float,
    z_above: float,
    n_sides: int,
    rng: np.random.Generator,
    thr: float,
):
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


def transition_plane(pts3, zb: float, centre) -> tuple[np.ndarray, float, float]:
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


def real_breaks(
    points, wall_dir, tower, glob: list[float], ends: tuple[float, float], n_sides: int, rng, thr: float, min_gap: float
):
    """The profile's breaks whose walls confirm them, each with its per-wall step points and
    its transition plane (n_up, d, height at the centre), and the heights of the confirmed
    breaks left out. A break the local planes do not confirm is dropped (the first such); of
    the two confirmed breaks that bound a segment shorter than ``min_gap`` once each is read on
    its walls (on a noisy scan of many narrow walls, a course just under a ledge), the one
    fewer walls step at is left out (next to an end, the break goes); after each drop all are
    read again with their new neighbours, until every break left is real and apart."""
    glob, left = list(glob), []
    while True:
        refined, real = [], []
        for k, zb in enumerate(glob):
            z_below = glob[k - 1] if k > 0 else ends[0]
            z_above = glob[k + 1] if k + 1 < len(glob) else ends[1]
            pts3, ok = _refine_transition(points, wall_dir, tower, zb, z_below, z_above, n_sides, rng, thr)
            refined.append(pts3)
            real.append(ok)
        if not all(real):
            del glob[real.index(False)]
            continue
        fitted = [transition_plane(p, zb, tower.centre_at(zb)) for zb, p in zip(glob, refined)]
        weak = _weaker_of_a_short_segment([f[2] for f in fitted], refined, ends, min_gap)
        if weak is None:
            return glob, refined, fitted, left
        left.append(float(fitted[weak][2]))
        del glob[weak]


def _weaker_of_a_short_segment(mids: list[float], refined: list, ends: tuple[float, float], min_gap: float):
    """Of the lowest segment shorter than ``min_gap`` (its limits: the ends and ``mids``), the
    index of its bounding break with fewer per-wall step points; None when none is short."""
    short = np.flatnonzero(np.diff([ends[0], *mids, ends[1]]) < min_gap)
    if not len(short) or not mids:
        return None
    j = int(short[0])  # the segment between limits j and j + 1: breaks j - 1 (below) and j (above)
    return min(
        (k for k in (j - 1, j) if 0 <= k < len(mids)), key=lambda k: len(() if refined[k] is None else refined[k])
    )
