"""Wall planes of one segment (spec section 3, Eq. 1): RANSAC, then least squares.

Sequential RANSAC runs on a bounded random subsample. Plane hypotheses are drawn from point
triples that are close in azimuth about a rough centre, so most triples lie on one wall and a
few hundred hypotheses suffice for any N. The N planes found are then refined on every point
of the segment: each point goes to its nearest plane, is an inlier when closer than the
threshold, and each plane is re-fitted by PCA of its inliers (twice).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis._geometry import group_moments, plane_from_moments
from analysis._ransac import hypotheses, refine, score
from analysis.errors import NotATowerError, TooFewPointsError

MAX_WALL_TILT_DEG = 30.0  # walls steeper than 60 deg from horizontal are not walls
THRESHOLD_BOUNDS_M = (0.005, 0.10)
COARSE_THRESHOLD_M = 0.05
SUBSAMPLE = 150_000
REFINE_SUBSAMPLE = 400_000
CHUNK = 1_000_000


@dataclass(frozen=True)
class WallPlanes:
    """N planes of one segment, indexed by increasing azimuth of the outward normal.

    normals (N, 3) unit, outward; d (N,) with n.p + d = 0 (centred frame, m);
    labels (M,) int wall index of each segment point that is an inlier, -1 otherwise;
    rms_m (N,), inliers (N,); threshold_m the inlier distance used; noise_m the robust
    noise estimate (m).
    """

    normals: np.ndarray
    d: np.ndarray
    labels: np.ndarray
    rms_m: np.ndarray
    inliers: np.ndarray
    threshold_m: float
    noise_m: float


def rough_centre(points: np.ndarray) -> np.ndarray:
    """Centre (2,) of the 2-98 % percentile box of x and y: inside the tower for any occlusion
    that leaves parts of opposite walls."""
    lo = np.percentile(points[:, :2], 2, axis=0)
    hi = np.percentile(points[:, :2], 98, axis=0)
    return (lo + hi) / 2


def _vertical_ok(normals: np.ndarray) -> np.ndarray:
    return np.abs(normals[:, 2]) < np.sin(np.radians(MAX_WALL_TILT_DEG))


def coarse_threshold(points: np.ndarray, centre: np.ndarray, n_sides: int) -> float:
    """Inlier distance (m) for finding the planes, before the noise is known: 5 cm, but for
    many sides less. A neighbouring wall turns away by 2 pi / N; within this distance of a
    wall's plane it may lie over no more than ~15 % of its side, or planes that straddle two
    walls outscore the walls themselves."""
    r = float(np.median(np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1])))
    side = 2 * r * np.tan(np.pi / n_sides)
    return float(np.clip(0.15 * side * np.sin(2 * np.pi / n_sides), 0.01, COARSE_THRESHOLD_M))


def candidate_planes(points: np.ndarray, centre: np.ndarray, n_sides: int, threshold: float,
                     rng: np.random.Generator, max_planes: int, n_hyp: int = 256, eval_max: int = 10000,
                     min_share: float = 0.1):
    """Sequential RANSAC of near-vertical planes on ``points`` (a subsample, (M, 3)).

    Returns a list of (normal (3,), d, support) with normals pointing away from ``centre``,
    largest support first within each extraction round. Extraction stops when the best plane
    holds fewer than ``min_share`` of the points one wall would hold (M / N)."""
    az = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    order = np.argsort(az, kind="stable")
    alive = np.ones(len(points), dtype=bool)
    min_support = max(12, int(min_share * len(points) / n_sides))
    out = []
    for _ in range(max_planes):
        idx = order[alive[order]]
        m = len(idx)
        if m < max(3 * min_support, 30):
            break
        # triples within a window of ~1/3 wall in azimuth order
        w = max(3, m // (3 * n_sides))
        i0 = rng.integers(0, m, size=n_hyp)
        off = rng.integers(-w, w + 1, size=(n_hyp, 2))
        tri = np.stack([i0, (i0 + off[:, 0]) % m, (i0 + off[:, 1]) % m], axis=1)
        normals, d, valid = hypotheses(points, idx[tri])
        valid &= _vertical_ok(normals)
        if not valid.any():
            continue
        normals, d = normals[valid], d[valid]
        ev = idx if m <= eval_max else idx[rng.choice(m, eval_max, replace=False)]
        counts = score(points[ev], normals, d, threshold)
        best = int(np.argmax(counts))
        if counts[best] * m / len(ev) < min_support:
            break
        pts = points[idx]
        fit = refine(pts, normals[best], float(d[best]), threshold, iterations=2)
        if not fit or fit.inliers.sum() < min_support:
            break
        alive[idx[fit.inliers]] = False
        n, dd = fit.normal, fit.d
        if n[0] * centre[0] + n[1] * centre[1] + n[2] * pts[:, 2].mean() + dd > 0:
            n, dd = -n, -dd
        if abs(n[2]) < np.sin(np.radians(MAX_WALL_TILT_DEG)):
            out.append((n, dd, int(fit.inliers.sum())))
    return out


def orientation(cands, n_sides: int) -> float:
    """N-fold circular mean (radians, in (-pi/N, pi/N]) of the candidates' normal azimuths,
    weighted by support."""
    phi = np.array([np.arctan2(n[1], n[0]) for n, _, _ in cands])
    w = np.array([s for _, _, s in cands], dtype=float)
    return float(np.arctan2(np.sum(w * np.sin(n_sides * phi)), np.sum(w * np.cos(n_sides * phi))) / n_sides)


def sector_plane(points: np.ndarray, centre: np.ndarray, direction: float, step: float, threshold: float,
                 rng: np.random.Generator, min_support: int, half_width: float = 0.5):
    """The wall facing ``direction`` (radians) from the points in its own azimuth sector: a
    RANSAC restricted to normals within 0.3 step of it. (normal, d, support) or None.

    The sequential search can miss narrow walls of many-sided towers (neighbours nearly
    coplanar, or a wall mostly hidden); looking only where the wall must be finds them."""
    az = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    sel = np.abs(np.angle(np.exp(1j * (az - direction)))) < half_width * step
    pts = points[sel]
    if len(pts) < max(min_support, 10):
        return None

    def accept(normals):
        phi = np.arctan2(normals[:, 1], normals[:, 0])
        off = np.abs(np.angle(np.exp(1j * (phi - direction))))
        off = np.minimum(off, np.pi - off)  # the normal's sign is not fixed yet
        return _vertical_ok(normals) & (off < 0.3 * step)

    from analysis._ransac import ransac_plane

    fit = ransac_plane(pts, threshold, rng, accept=accept, min_inliers=min_support)
    if not fit:
        return None
    n, d = fit.normal, fit.d
    if n[0] * centre[0] + n[1] * centre[1] + n[2] * pts[:, 2].mean() + d > 0:
        n, d = -n, -d
    return n, d, int(fit.inliers.sum())


MANY_SIDES = 16


def _walls_by_sector(sub, centre, cands, n_sides: int, thr: float, rng, min_support: int, what: str):
    """Walls of a many-sided tower, one RANSAC per wall on the middle 60 % of its azimuth
    sector. Neighbouring walls of a 16- to 64-gon are nearly coplanar: a free search finds
    planes straddling two walls about as well supported as the walls, while a wall's middle
    holds no neighbour. The orientation comes from the best supported candidates, then from
    the walls themselves, and the centre from their polygon (twice)."""
    from analysis.axis import polygon_at
    from analysis.edges import edges
    from analysis._geometry import polygon_centroids

    step = 2 * np.pi / n_sides
    top = sorted(cands, key=lambda c: -c[2])[: max(4, n_sides // 2)]
    theta0 = orientation(top, n_sides)
    walls = None
    for _ in range(2):
        found = [sector_plane(sub, centre, theta0 + k * step, step, thr, rng, min_support, half_width=0.3)
                 for k in range(n_sides)]
        missing = [k for k, w in enumerate(found) if w is None]
        if missing:
            raise TooFewPointsError(
                f"{what}: no wall plane was found facing azimuth(s) "
                f"{', '.join(f'{np.degrees(theta0 + k * step) % 360:.0f} deg' for k in missing)}; that wall has too "
                "few points (occlusion?) or n_sides is wrong.")
        walls = found
        normals = np.array([w[0] for w in walls])
        d = np.array([w[1] for w in walls])
        phi = np.arctan2(normals[:, 1], normals[:, 0])
        dev = np.angle(np.exp(1j * (phi - theta0 - np.arange(n_sides) * step)))
        # (a wall a few degrees off here is set right by the least squares on its wedge that
        # follows; regularity is checked after it)
        theta0 = theta0 + float(np.median(dev))
        z = float(np.median(sub[:, 2]))
        p, v = edges(normals, d, z)
        c2, _ = polygon_centroids(polygon_at(p, v, np.array([z]))[..., :2])
        centre = c2[0]
    return walls, theta0


def select_walls(cands, n_sides: int, theta0: float, what: str, fallback=None):
    """One candidate per direction theta0 + 2 pi k / N: the best supported; ``fallback(k)``
    is asked for the directions the candidates miss."""
    step = 2 * np.pi / n_sides
    best: dict[int, tuple] = {}
    stray = []
    for n, d, s in cands:
        phi = np.arctan2(n[1], n[0])
        k_real = (phi - theta0) / step
        k = int(np.round(k_real))
        if abs(k_real - k) > 0.3:  # more than ~0.3 of the angular step off a polygon direction
            stray.append((phi, s))
            continue
        k %= n_sides
        if k not in best or s > best[k][2]:
            best[k] = (n, d, s)
    missing = [k for k in range(n_sides) if k not in best]
    if missing and fallback is not None and len(missing) <= n_sides // 2:
        for k in missing:
            found = fallback(k)
            if found is not None:
                best[k] = found
        missing = [k for k in range(n_sides) if k not in best]
    if missing:
        if len(missing) > n_sides // 2:
            raise NotATowerError(
                f"{what}: found wall planes in only {n_sides - len(missing)} of the {n_sides} directions of a regular "
                f"{n_sides}-gon. Check n_sides, or that the cloud is a polygonal tower."
            )
        raise TooFewPointsError(
            f"{what}: no wall plane was found facing azimuth(s) "
            f"{', '.join(f'{np.degrees(theta0 + k * step) % 360:.0f} deg' for k in missing)}; that wall has too few points "
            "(occlusion?) or n_sides is wrong."
        )
    support = np.median([best[k][2] for k in range(n_sides)])
    # a wall the N-gon has no place for (wrong N) holds as many points as a wall; a plane that
    # straddles two narrow walls of a many-sided tower holds fewer
    big = [phi for phi, sup in stray if sup >= 0.8 * support]
    if big:
        raise NotATowerError(
            f"{what}: a large plane facing {np.degrees(big[0]) % 360:.0f} deg does not fit a regular {n_sides}-gon "
            f"oriented like the other walls; check n_sides."
        )
    return [best[k] for k in range(n_sides)]


def assign_nearest(points: np.ndarray, normals: np.ndarray, d: np.ndarray, threshold: float):
    """Nearest-plane label (M,) (-1 beyond ``threshold``) and that distance (M,), in chunks."""
    labels = np.empty(len(points), dtype=np.int32)
    dist = np.empty(len(points))
    for s in range(0, len(points), CHUNK):
        q = points[s : s + CHUNK]
        a = np.abs(q @ normals.T + d)
        lab = np.argmin(a, axis=1)
        dd = a[np.arange(len(q)), lab]
        lab[dd >= threshold] = -1
        labels[s : s + CHUNK] = lab
        dist[s : s + CHUNK] = dd
    return labels, dist


def assign_sectors(points: np.ndarray, normals: np.ndarray, d: np.ndarray, threshold: float):
    """Wall label (M,) by the wedges of the current edges (the division planes of spec
    section 8 through the mid-height polygon centroid), -1 where farther than ``threshold``
    from that wall's plane; and the distance (M,).

    Unlike a nearest-plane rule, a wedge boundary is nearly perpendicular to both walls, so
    noise across a wall does not move its points to the neighbour near the corners; a
    nearest-plane split there truncates the noise on one side and biases the edge, more so
    the larger N."""
    from analysis.axis import polygon_at
    from analysis.edges import edges
    from analysis._geometry import polygon_centroids
    from analysis.partition import partition

    z_mid = float(np.median(points[:, 2]))
    p, v = edges(normals, d, z_mid)
    c2, _ = polygon_centroids(polygon_at(p, v, np.array([z_mid]))[..., :2])
    po = np.array([c2[0, 0], c2[0, 1], z_mid])
    labels = partition(points, p, v, po, normals, d)
    dist = np.empty(len(points))
    for s in range(0, len(points), CHUNK):
        q = points[s : s + CHUNK]
        lab = labels[s : s + CHUNK]
        dist[s : s + CHUNK] = np.abs(np.einsum("ij,ij->i", q, normals[lab]) + d[lab])
    labels = labels.copy()
    labels[dist >= threshold] = -1
    return labels, dist


MIN_COVERAGE = 0.25
MIN_SPAN = 0.6


def _check_planar_walls(points, labels, normals, d, counts, what: str) -> None:
    """A wall plane must hold a fair share of the segment and span its wall from edge to
    edge: tangent planes of a cylinder or a sphere hold narrow bands only."""
    from analysis.edges import edges

    share = counts.sum() / len(points)
    if share < MIN_COVERAGE:
        raise NotATowerError(
            f"{what}: only {100 * share:.0f}% of the points lie on the {len(d)} wall planes: "
            "the surface is not made of plane walls (a cylinder? heavy vegetation or scaffolding?)."
        )
    has = labels >= 0
    z_mid = float(np.median(points[has, 2]))
    p, v = edges(normals, d, z_mid)
    n = len(d)
    t = np.cross([0.0, 0.0, 1.0], normals)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    # every wall's points along its own tangent, grouped by one sort (not one pass per wall)
    lab = labels[has]
    u = np.einsum("ij,ij->i", points[has], t[lab])
    order = np.lexsort((u, lab))
    us = u[order]
    cnt = np.bincount(lab, minlength=n)
    start = np.concatenate([[0], np.cumsum(cnt)[:-1]])

    def quantile(q: float) -> np.ndarray:  # np.percentile's linear interpolation, per wall
        pos = start + (np.maximum(cnt, 1) - 1) * q
        i0 = np.floor(pos).astype(np.int64)
        i1 = np.minimum(i0 + 1, start + np.maximum(cnt, 1) - 1)
        i0, i1 = np.clip(i0, 0, max(len(us) - 1, 0)), np.clip(i1, 0, max(len(us) - 1, 0))
        return us[i0] + (pos - i0) * (us[i1] - us[i0]) if len(us) else np.zeros(n)

    width = np.abs(np.einsum("ij,ij->i", p - np.roll(p, 1, axis=0), t))
    spans = np.where((cnt >= 10) & (width > 0), (quantile(0.98) - quantile(0.02)) / np.where(width > 0, width, 1), 0.0)
    if np.median(spans) < MIN_SPAN:
        raise NotATowerError(
            f"{what}: the wall planes' points cover only {100 * np.median(spans):.0f}% of the walls' widths "
            "(median): the surface is curved, not a polygonal prism; check n_sides."
        )


def fit_wall_planes(points: np.ndarray, n_sides: int, rng: np.random.Generator, *,
                    threshold: float | None = None, what: str = "segment") -> WallPlanes:
    """N wall planes of one segment's centred points (M, 3), spec section 3."""
    m = len(points)
    if m < 20 * n_sides:
        raise TooFewPointsError(f"{what}: only {m} points for {n_sides} walls; at least {20 * n_sides} are needed.")
    sub = points if m <= SUBSAMPLE else points[np.sort(rng.choice(m, SUBSAMPLE, replace=False))]
    centre = rough_centre(sub)
    coarse = threshold if threshold is not None else coarse_threshold(sub, centre, n_sides)
    cands = candidate_planes(sub, centre, n_sides, coarse, rng, max_planes=2 * n_sides + 6)
    if len(cands) < n_sides:
        raise NotATowerError(
            f"{what}: only {len(cands)} near-vertical planes found, {n_sides} walls expected. "
            "The cloud does not look like a polygonal tower with this n_sides."
        )
    step = 2 * np.pi / n_sides
    min_support = max(12, int(0.1 * len(sub) / n_sides))
    if n_sides >= MANY_SIDES:
        walls, theta0 = _walls_by_sector(sub, centre, cands, n_sides, coarse, rng, min_support, what)
    else:
        theta0 = orientation(cands, n_sides)
        walls = select_walls(cands, n_sides, theta0, what, fallback=lambda k: sector_plane(
            sub, centre, theta0 + k * step, step, coarse, rng, min_support))
    normals = np.array([w[0] for w in walls])
    d = np.array([w[1] for w in walls])
    # order by azimuth of the outward normal
    phi = np.arctan2(normals[:, 1], normals[:, 0])
    o = np.argsort(np.mod(phi - theta0 + np.pi / n_sides, 2 * np.pi))
    normals, d = normals[o], d[o]
    thr = coarse
    noise = float("nan")
    # Two re-weighting rounds on a bounded subsample, then the final least squares on every
    # point: the subsample only has to find the inliers, the precision comes from all of them.
    ref = points if m <= REFINE_SUBSAMPLE else points[np.sort(rng.choice(m, REFINE_SUBSAMPLE, replace=False))]
    for it, pts in enumerate((ref, ref, points)):
        labels, dist = (assign_nearest if it == 0 else assign_sectors)(pts, normals, d, thr)
        shift = pts[:: max(1, len(pts) // 1000)].mean(axis=0)
        count, s1, s2 = group_moments(pts, labels, n_sides, shift)
        if (count < 3).any():
            k = int(np.argmin(count))
            raise TooFewPointsError(f"{what}: wall {k} has {int(count[k])} inlier points; a plane needs more.")
        for j in range(n_sides):
            nj, dj, _ = plane_from_moments(count[j], s1[j], s2[j])
            if nj @ normals[j] < 0:
                nj, dj = -nj, -dj
            normals[j] = nj
            d[j] = dj - nj @ shift
        if it == 0:
            inl = labels >= 0
            # robust noise: median absolute residual of the inliers, Gaussian-consistent
            noise = float(1.4826 * np.median(dist[inl])) if inl.any() else float("nan")
            if threshold is None:
                thr = float(np.clip(3 * noise, *THRESHOLD_BOUNDS_M))
    if n_sides >= MANY_SIDES:
        phi = np.arctan2(normals[:, 1], normals[:, 0])
        dev = np.angle(np.exp(1j * (phi - phi[0] - np.arange(n_sides) * step)))
        dev -= np.median(dev)
        if np.abs(dev).max() > 0.3 * step:
            k = int(np.argmax(np.abs(dev)))
            raise NotATowerError(f"{what}: wall {k} faces {np.degrees(dev[k]):.1f} deg off the direction of a regular "
                                 f"{n_sides}-gon; check n_sides.")
    # inliers of the final planes: the wedges barely move in the last step, the distances do
    has = labels >= 0
    dist = np.full(m, np.inf)
    dist[has] = np.abs(np.einsum("ij,ij->i", points[has], normals[labels[has]]) + d[labels[has]])
    labels[dist >= thr] = -1
    has = labels >= 0
    counts = np.bincount(labels[has], minlength=n_sides)
    sq = np.bincount(labels[has], dist[has] ** 2, minlength=n_sides)
    rms = np.sqrt(sq / np.maximum(counts, 1))
    _check_planar_walls(points, labels, normals, d, counts, what)
    return WallPlanes(normals=normals, d=d, labels=labels, rms_m=rms, inliers=counts, threshold_m=thr, noise_m=noise)


def restrict(wp: WallPlanes, points: np.ndarray, keep: np.ndarray) -> WallPlanes:
    """The same planes over a subset ``keep`` (M,) bool of the segment's ``points``: labels,
    inlier counts and RMS recomputed for the kept points."""
    labels = wp.labels[keep]
    pts = points[keep]
    has = labels >= 0
    dist = np.abs(np.einsum("ij,ij->i", pts[has], wp.normals[labels[has]]) + wp.d[labels[has]])
    n = len(wp.d)
    counts = np.bincount(labels[has], minlength=n)
    rms = np.sqrt(np.bincount(labels[has], dist**2, minlength=n) / np.maximum(counts, 1))
    return replace(wp, labels=labels, inliers=counts, rms_m=rms)
