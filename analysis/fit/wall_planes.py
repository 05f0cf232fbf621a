"""Wall planes of one segment (spec sections 3 and 20, Eq. 1): RANSAC, then least squares.

The tower's polygon (:mod:`analysis.detect.tower`) says which points lie on plane patches of which
of its N wall directions; a facade, a fence or a buttress beside the tower lies on none.
Each wall's plane is found by RANSAC among the points of its own direction's patches (normals
within 0.3 of a step of that direction), then refined by least squares on every point of the
segment: each point goes to its wall's wedge (the division planes of spec 8 through the
current edges), is an inlier when closer to that wall's plane than the threshold, and every
plane is re-fitted by PCA of its inliers (twice on a bounded subsample, once on all points).

A wall is *measured* when its inliers cover at least half of its panel (0.25 m cells of its
plane between its actual edges and the segment's bottom and top), *partial* down to 5 %, and
*imputed* below that or when no plane of it was found: its plane is then the one the regular
polygon of the other walls implies (:mod:`analysis.core.polygon`). At least ceil(N/2) + 1 walls
must be measured or partial.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis.core import jit as _jit
from analysis.core.geometry import compass16, division_planes, edge_lines, polygon_at, polygon_centroids, wedge_labels
from analysis.core.polygon import fit_polygon, implied_plane
from analysis.detect.patches import Patches
from analysis.detect.planes import DIRECTION_SLACK, coarse_threshold, direction_plane
from analysis.errors import HiddenWallsError, NotATowerError, TooFewPointsError
from analysis.fit.kernels import N_MOMENTS, label_points
from analysis.fit.moments import planes_from_moments

THRESHOLD_BOUNDS_M = (0.005, 0.10)
SUBSAMPLE = 150_000  # RANSAC and the first two re-weighting rounds run on at most this many points
REFINE_SUBSAMPLE = 400_000
COVERAGE_CELL_M = 0.25  # spec 20
MEASURED, PARTIAL = 0.5, 0.05  # coverage limits of the statuses (spec 20)
MIN_INLIERS = 30  # fewer inliers than this: no plane is fitted from data (imputed)
MANY_SIDES = 16
MIN_SHARE = 0.25  # the walls' inliers must hold this share of the wall-like points of the segment
MIN_SPAN = 0.6  # ... and span this share of their walls' widths (tangent planes of a cylinder do not)
END_SLACK_M = 0.02  # the strip left out at a wall's ends: the threshold plus this (vertical noise)
SURFACE_SLACK_DEG = 30.0  # an inlier's patch faces within this of its wall (a ledge's faces 60-90 deg off)


@dataclass(frozen=True)
class WallPlanes:
    """N planes of one segment, indexed by increasing azimuth of the outward normal (wall k
    faces the polygon direction theta0 + 2 pi k / N).

    normals (N, 3) unit, outward; d (N,) with n.p + d = 0 (centred frame, m);
    labels (M,) int wall index of each segment point that is an inlier, -1 otherwise;
    rms_m (N,), inliers (N,); threshold_m the inlier distance used; noise_m the robust
    noise estimate (m); status (N,) "measured", "partial" or "imputed"; coverage (N,) the
    share of each panel's cells holding an inlier.
    """

    normals: np.ndarray
    d: np.ndarray
    labels: np.ndarray
    rms_m: np.ndarray
    inliers: np.ndarray
    threshold_m: float
    noise_m: float
    status: tuple[str, ...] = ()
    coverage: np.ndarray | None = None
    reach: np.ndarray | None = None  # (M,) wall of each point within the threshold, whatever its patch

    @property
    def fitted(self) -> np.ndarray:
        """(N,) walls whose plane comes from their own points (measured or partial)."""
        return np.array([s != "imputed" for s in self.status])


def wedges(points: np.ndarray, normals: np.ndarray, d: np.ndarray, z_mid: float) -> np.ndarray:
    """Wall label (M,) of each point by the wedges of the current edges (the division planes of
    spec 8 through the mid-height polygon centroid).

    Unlike a nearest-plane rule, a wedge boundary is nearly perpendicular to both walls, so
    noise across a wall does not move its points to the neighbour near the corners; a
    nearest-plane split there truncates the noise on one side and biases the edge, more so
    the larger N."""
    p, v, _ = edge_lines(normals, d, z_mid)
    c2, _ = polygon_centroids(polygon_at(p, v, np.array([z_mid]))[..., :2])
    return wedge_labels(points, p, v, np.array([c2[0, 0], c2[0, 1], z_mid]), normals, d)


def surface_agrees(
    patches: Patches | None, points: np.ndarray, normals: np.ndarray, labels: np.ndarray, threshold: float
) -> np.ndarray:
    """(M,) points whose surface patch (:class:`analysis.detect.tower.Patches`) is not a thick one (not
    flat and thicker than the inlier distance) and does not face away from the wall they are
    given to (more than SURFACE_SLACK_DEG), or that has too few points or is not flat enough
    to tell. Within the inlier distance of a wall lie a ledge's or a roof's edge, the ground at
    the foot and a window's reveals: their patches are horizontal, perpendicular or not plane,
    and they would tilt the wall's plane (ALS sees ledges and roofs densely, and its threshold
    is several centimetres)."""
    if patches is None:
        return np.ones(len(labels), dtype=bool)
    c = patches.lookup(points)
    cc = np.maximum(c, 0)
    pn = patches.normal[cc]
    dots = np.abs(np.einsum("ij,ij->i", pn, normals[labels].astype(np.float32)))
    agree = np.isnan(dots) | (dots > np.float32(np.cos(np.radians(SURFACE_SLACK_DEG))))
    return (c < 0) | ((patches.thickness[cc] < threshold) & agree)


def away_from_ends(points: np.ndarray, bottom, top, threshold: float) -> np.ndarray:
    """(M,) points farther than the threshold (+ END_SLACK_M) from the segment's bottom and top
    planes. A ledge, a roof's eave or the ground meets a wall at its ends and lies there within
    the inlier distance of its plane, on one side of it; the least squares leave that strip out
    (ALS sees ledges and roofs densely: the strip would tilt the walls by a tenth of a degree)."""
    margin = threshold + END_SLACK_M
    return (np.abs(points @ bottom[0] + bottom[1]) > margin) & (np.abs(points @ top[0] + top[1]) > margin)


def _subsample(m: int, cap: int, rng) -> np.ndarray | slice:
    return slice(None) if m <= cap else np.sort(rng.choice(m, cap, replace=False))


def _initial_planes(points, wall_dir, n_sides: int, theta0: float, coarse: float, rng) -> list:
    """RANSAC plane of every polygon direction from its patches' points (None: none found)."""
    step = 2 * np.pi / n_sides
    sub = _subsample(len(points), SUBSAMPLE, rng)
    pts, wd = points[sub], wall_dir[sub]
    min_support = max(12, int(0.02 * np.count_nonzero(wd >= 0) / n_sides))
    found = []
    for k in range(n_sides):
        a = theta0 + k * step
        found.append(direction_plane(pts[wd == k], np.array([np.cos(a), np.sin(a)]), step, coarse, rng, min_support))
    return found


def _label(points, patches, normals, d, fitted, thr: float, ends, z_mid: float, shift):
    """One compiled pass (:func:`analysis.fit.kernels.label_points`) over the segment's points
    with the planes' current wedges (as :func:`wedges`): labels (M,) of the inliers (the
    rules of :func:`surface_agrees` and :func:`away_from_ends` applied), reach (M,) (within
    the threshold of a fitted wall, whatever the patch), the distances (M,) to the wedge's
    wall and the inliers' moments about ``shift`` per wall (N, 10)."""
    p, v, _ = edge_lines(normals, d, z_mid)
    c2, _ = polygon_centroids(polygon_at(p, v, np.array([z_mid]))[..., :2])
    m, e = division_planes(p, v, np.array([c2[0, 0], c2[0, 1], z_mid]))
    n, count = len(d), len(points)
    pts = np.ascontiguousarray(points)
    table = (patches or Patches.none()).arrays()
    labels, reach = np.empty(count, dtype=np.int32), np.empty(count, dtype=np.int32)
    dist = np.empty(count)
    planes = np.array([np.r_[ends[0][0], ends[0][1]]]), np.array([np.r_[ends[1][0], ends[1][1]]])
    cos_slack = float(np.float32(np.cos(np.radians(SURFACE_SLACK_DEG))))
    walls = (
        m[None],
        e[None],
        np.ascontiguousarray(normals, dtype=float)[None],
        np.asarray(d, dtype=float)[None],
        np.asarray(fitted, dtype=np.bool_)[None],
        float(thr),
        *planes,
        float(thr) + END_SLACK_M,
        cos_slack,
        np.asarray(shift, dtype=float),
    )

    def one(start: int, stop: int) -> np.ndarray:
        mom = np.zeros((n, N_MOMENTS))
        label_points(pts, start, stop, table, walls, labels, reach, dist, mom)
        return mom

    return labels, reach, dist, sum(_jit.run(one, _jit.ranges(count)))


def _refine(
    points, patches, normals, d, fitted, threshold, n_sides: int, z_mid: float, rng, fixed_threshold: bool, ends
):
    """Least squares of the fitted planes on their wedges' inliers: twice on a subsample, once
    on every point; the first round also measures the noise, which sets the threshold (3x,
    within THRESHOLD_BOUNDS_M) unless the caller fixed it. Returns normals, d, threshold, noise."""
    normals, d = normals.copy(), d.copy()
    thr, noise = threshold, float("nan")
    sub = _subsample(len(points), REFINE_SUBSAMPLE, rng)
    ref = points[sub]
    for it, pts in enumerate((ref, ref, points)):
        shift = pts[:: max(1, len(pts) // 1000)].mean(axis=0)
        labels, _, dist, mom = _label(pts, patches, normals, d, fitted, thr, ends, z_mid, shift)
        nn, dd, _ = planes_from_moments(mom, shift)
        for j in np.flatnonzero(fitted & (mom[:, 0] >= 3)):
            nj, dj = (nn[j], dd[j]) if nn[j] @ normals[j] >= 0 else (-nn[j], -dd[j])
            normals[j], d[j] = nj, dj
        if it == 0:
            inl = labels >= 0
            noise = float(1.4826 * np.median(dist[inl])) if inl.any() else float("nan")
            if not fixed_threshold and np.isfinite(noise):
                thr = float(np.clip(3 * noise, *THRESHOLD_BOUNDS_M))
    return normals, d, thr, noise


def panel_corners(normals, d, bottom, top, z_mid: float) -> np.ndarray:
    """Outer faces (N, 4, 3) of the panels: left-bottom, right-bottom, right-top, left-top, on
    the edges between the bottom and top planes ((n (3,), d) each)."""
    p, v, _ = edge_lines(normals, d, z_mid)

    def hit(pp, vv, plane):
        n, dd = plane
        t = -(pp @ n + dd) / (vv @ n)
        return pp + t[:, None] * vv

    lb, lt = (
        hit(np.roll(p, 1, axis=0), np.roll(v, 1, axis=0), bottom),
        hit(np.roll(p, 1, axis=0), np.roll(v, 1, axis=0), top),
    )
    rb, rt = hit(p, v, bottom), hit(p, v, top)
    return np.stack([lb, rb, rt, lt], axis=1)


def coverage(points, labels, normals, d, bottom, top, z_mid: float) -> np.ndarray:
    """Share (N,) of each panel's COVERAGE_CELL_M cells (in its plane, between its actual
    edges and the bottom and top planes) that hold at least one inlier (spec 20)."""
    corners = panel_corners(normals, d, bottom, top, z_mid)
    out = np.zeros(len(d))
    for j in range(len(d)):
        t = np.cross([0.0, 0.0, 1.0], normals[j])
        t /= np.linalg.norm(t)
        w = np.cross(normals[j], t)
        frame = np.column_stack([t, w])
        quad = corners[j] @ frame  # (4, 2), counter-clockwise seen from outside
        lo = quad.min(axis=0)
        dims = np.maximum(np.ceil((quad.max(axis=0) - lo) / COVERAGE_CELL_M).astype(int), 1)
        gi, gj = np.meshgrid(np.arange(dims[0]), np.arange(dims[1]), indexing="ij")
        centres = lo + (np.column_stack([gi.ravel(), gj.ravel()]) + 0.5) * COVERAGE_CELL_M
        edge = np.roll(quad, -1, axis=0) - quad
        cross = edge[None, :, 0] * (centres[:, None, 1] - quad[None, :, 1]) - edge[None, :, 1] * (
            centres[:, None, 0] - quad[None, :, 0]
        )
        inside = (cross >= 0).all(axis=1) | (cross <= 0).all(axis=1)
        if not inside.any():
            continue
        uv = points[labels == j] @ frame
        ij = np.floor((uv - lo) / COVERAGE_CELL_M).astype(int)
        ok = ((ij >= 0) & (ij < dims)).all(axis=1)
        occ = np.zeros(dims[0] * dims[1], dtype=bool)
        occ[ij[ok, 0] * dims[1] + ij[ok, 1]] = True
        out[j] = float((occ & inside).sum() / inside.sum())
    return out


def _impute(normals, d, fitted, z_mid: float):
    """Planes of the walls not fitted, from the regular polygon of the fitted ones."""
    normals, d = normals.copy(), d.copy()
    model = fit_polygon(normals, d, fitted, z_mid)
    for k in np.flatnonzero(~fitted):
        normals[k], d[k] = implied_plane(model, int(k), normals, fitted)
    return normals, d


def _azimuths(theta0: float, n_sides: int, walls) -> str:
    out = []
    for k in walls:
        az = np.degrees(theta0 + 2 * np.pi * k / n_sides) % 360
        out.append(f"{az:.0f} deg ({compass16(az)})")
    return ", ".join(out)


def _require_seen(fitted, theta0: float, what: str) -> None:
    n_sides = len(fitted)
    need = min(-(-n_sides // 2) + 1, n_sides)  # ceil(N/2) + 1 (spec 20)
    if fitted.sum() < need:
        missing = np.flatnonzero(~fitted)
        raise HiddenWallsError(
            f"{what}: the walls facing {_azimuths(theta0, n_sides, missing)} are unseen (no plane, or inliers on less "
            f"than {100 * PARTIAL:.0f} % of their panel); at least {need} of the {n_sides} walls must be measured to "
            "imply the others. Scan the hidden walls, give segment_bounds that leave them out of this segment, or "
            "check n_sides."
        )


def _wall_quantiles(u, lab, cnt, qs) -> list[np.ndarray]:
    """np.percentile's linear interpolation of ``u`` per wall (N,) (``lab`` the values' walls,
    ``cnt`` their counts) at each of ``qs``, with the arithmetic of the values sorted by (wall,
    u), wall j's from its offset ``start[j]``: the order statistics by a partition of each
    wall's values (a lexsort of a segment's 250,000 inliers took 20-25 ms a segment)."""
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])
    pos = [start + (np.maximum(cnt, 1) - 1) * q for q in qs]
    out = [np.zeros(len(cnt)) for _ in qs]
    for j in np.flatnonzero(cnt):
        uj = u[lab == j]
        k0 = [int(np.floor(p[j])) - start[j] for p in pos]
        k1 = [min(k + 1, cnt[j] - 1) for k in k0]
        part = np.partition(uj, sorted(set(k0 + k1)))
        for o, p, a, b in zip(out, pos, k0, k1):
            o[j] = part[a] + (p[j] - np.floor(p[j])) * (part[b] - part[a])
    return out


def _check_planar_walls(points, labels, normals, d, fitted, wall_like: int, what: str) -> None:
    """The fitted walls' inliers must hold a fair share of the segment's wall-like points and
    span their walls from edge to edge: tangent planes of a cylinder or a sphere hold narrow
    bands only."""
    counts = np.bincount(labels[labels >= 0], minlength=len(d))
    share = counts[fitted].sum() / max(wall_like, 1)
    if share < MIN_SHARE:
        raise NotATowerError(
            f"{what}: only {100 * share:.0f}% of the wall-like points lie on the {int(fitted.sum())} wall planes: "
            "the surface is not made of plane walls (a cylinder? heavy vegetation or scaffolding?)."
        )
    has = labels >= 0
    z_mid = float(np.median(points[has, 2]))
    p, _, _ = edge_lines(normals, d, z_mid)
    t = np.cross([0.0, 0.0, 1.0], normals)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    lab = labels[has]
    u = np.einsum("ij,ij->i", points[has], t[lab])
    cnt = np.bincount(lab, minlength=len(d))
    lo, hi = _wall_quantiles(u, lab, cnt, (0.02, 0.98))
    width = np.abs(np.einsum("ij,ij->i", p - np.roll(p, 1, axis=0), t))
    spans = np.where((cnt >= 10) & (width > 0), (hi - lo) / np.where(width > 0, width, 1), 0.0)
    if np.median(spans[fitted]) < MIN_SPAN:
        raise NotATowerError(
            f"{what}: the wall planes' points cover only {100 * np.median(spans[fitted]):.0f}% of the walls' widths "
            "(median): the surface is curved, not a polygonal prism; check n_sides."
        )


def _status(cov: np.ndarray, counts: np.ndarray) -> tuple[str, ...]:
    return tuple(
        "imputed" if c < PARTIAL or k < MIN_INLIERS else "partial" if c < MEASURED else "measured"
        for c, k in zip(cov, counts)
    )


def fit_wall_planes(
    points: np.ndarray,
    n_sides: int,
    rng: np.random.Generator,
    *,
    wall_dir: np.ndarray,
    theta0: float,
    bottom,
    top,
    patches: Patches | None = None,
    threshold: float | None = None,
    what: str = "segment",
) -> WallPlanes:
    """N wall planes of one segment's centred points (M, 3) (spec 3, 20). ``wall_dir`` (M,):
    the polygon direction of each point's patch (-1: not on the polygon), ``theta0`` the
    polygon's orientation, ``bottom``/``top`` the segment's limiting planes (n (3,), d),
    ``patches`` the tower's surface patches (see :func:`surface_agrees`)."""
    m = len(points)
    if m < 20 * n_sides:
        raise TooFewPointsError(f"{what}: only {m} points for {n_sides} walls; at least {20 * n_sides} are needed.")
    z_mid = float(np.median(points[:, 2]))
    centre = np.median(points[wall_dir >= 0, :2], axis=0) if (wall_dir >= 0).any() else np.median(points[:, :2], axis=0)
    coarse = (
        threshold if threshold is not None else coarse_threshold(points[_subsample(m, SUBSAMPLE, rng)], centre, n_sides)
    )
    found = _initial_planes(points, wall_dir, n_sides, theta0, coarse, rng)
    fitted = np.array([f is not None for f in found])
    _require_seen(fitted, theta0, what)
    normals = np.array([f[0] if f is not None else [1.0, 0.0, 0.0] for f in found])
    d = np.array([f[1] if f is not None else 0.0 for f in found])
    normals, d = _impute(normals, d, fitted, z_mid)
    normals, d, thr, noise = _refine(
        points, patches, normals, d, fitted, coarse, n_sides, z_mid, rng, threshold is not None, (bottom, top)
    )
    labels, counts, rms, cov, reach = _final(points, patches, normals, d, fitted, thr, bottom, top, z_mid)
    status = _status(cov, counts)
    newly = fitted & ~np.array([s != "imputed" for s in status])
    if newly.any():  # walls too little seen to trust: imputed, and the others re-fitted around them
        fitted &= ~newly
        _require_seen(fitted, theta0, what)
        normals, d = _impute(normals, d, fitted, z_mid)
        normals, d, thr, _ = _refine(points, patches, normals, d, fitted, thr, n_sides, z_mid, rng, True, (bottom, top))
        labels, counts, rms, cov, reach = _final(points, patches, normals, d, fitted, thr, bottom, top, z_mid)
        status = tuple("imputed" if not f else s for f, s in zip(fitted, _status(cov, counts)))
    _check_regularity(normals, fitted, theta0, what)
    _check_planar_walls(points, labels, normals, d, fitted, int(np.count_nonzero(wall_dir >= 0)), what)
    return WallPlanes(
        normals=normals,
        d=d,
        labels=labels,
        rms_m=rms,
        inliers=counts,
        threshold_m=thr,
        noise_m=noise,
        status=status,
        coverage=cov,
        reach=reach,
    )


def _final(points, patches, normals, d, fitted, thr, bottom, top, z_mid):
    """Inliers of the final planes (labels, counts, RMS) and the panels' coverage."""
    labels, reach, dist, _ = _label(points, patches, normals, d, fitted, thr, (bottom, top), z_mid, np.zeros(3))
    has = labels >= 0
    counts = np.bincount(labels[has], minlength=len(d))
    rms = np.sqrt(np.bincount(labels[has], dist[has] ** 2, minlength=len(d)) / np.maximum(counts, 1))
    return labels, counts, rms, coverage(points, labels, normals, d, bottom, top, z_mid), reach


def _check_regularity(normals, fitted, theta0: float, what: str) -> None:
    """Fitted walls must face their polygon directions (within 0.3 of a step, after the common
    turn): else the planes are not a regular N-gon (a wrong n_sides)."""
    n_sides = len(normals)
    step = 2 * np.pi / n_sides
    phi = np.arctan2(normals[:, 1], normals[:, 0])
    dev = np.angle(np.exp(1j * (phi - theta0 - np.arange(n_sides) * step)))
    dev = dev - np.median(dev[fitted])
    bad = fitted & (np.abs(dev) > DIRECTION_SLACK * step)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise NotATowerError(
            f"{what}: a wall faces {np.degrees(dev[k]):.1f} deg off the direction of a regular "
            f"{n_sides}-gon; check n_sides."
        )


def restrict(wp: WallPlanes, points: np.ndarray, keep: np.ndarray) -> WallPlanes:
    """The same planes over a subset ``keep`` (M,) bool of the segment's ``points``: labels,
    inlier counts and RMS recomputed for the kept points."""
    labels = wp.labels[keep]
    reach = None if wp.reach is None else wp.reach[keep]
    pts = points[keep]
    has = labels >= 0
    dist = np.abs(np.einsum("ij,ij->i", pts[has], wp.normals[labels[has]]) + wp.d[labels[has]])
    n = len(wp.d)
    counts = np.bincount(labels[has], minlength=n)
    rms = np.sqrt(np.bincount(labels[has], dist**2, minlength=n) / np.maximum(counts, 1))
    return replace(wp, labels=labels, inliers=counts, rms_m=rms, reach=reach)
