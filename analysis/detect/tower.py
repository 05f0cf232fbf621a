"""Find the tower in the cloud: the regular N-gon of plane walls (spec sections 1, 2, 20).

Real clouds hold more than the tower: the ground and roofs (ALS sees mostly those), a
neighbouring building, vegetation, scaffolding. Everything after this step works on what it
finds, so it must not be fooled by any of them:

1. Local surface patches: the cloud is cut into cubic cells; each cell's points get a PCA
   plane. Cells that are plane (thin compared to their width) and near-vertical are
   *wall-like*. Vegetation (not plane), the ground and roofs (not vertical) drop out here.
2. Orientation: the azimuths of the wall-like cells' normals, taken 2N-fold (sign-free),
   peak at the polygon's directions; the strongest peaks are the candidate orientations.
3. Polygon: per height band, a RANSAC over triples of wall-like cells of the model "each wall
   cell lies on the line at the apothem a from the centre c along its own polygon direction",
   with the sign of every cell normal free (a cell sees one side of its wall). The polygon is
   the (c, a) that most cells of distinct directions, each in its own sector, agree with. A
   facade beside the tower, a fence or a buttress agree with no such polygon.
4. The tower is the stack of bands whose polygons agree (one centre, similar apothems); its
   points are those inside the polygon inflated by a margin, from a little below its walls'
   foot to its roof.

When the polygon holds only a small part of the cloud's wall-like surfaces, the cloud is a
scene rather than a tower: the error asks for a region of interest (``roi``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from analysis.core import jit as _jit
from analysis.core.geometry import wrap_rad
from analysis.detect.bands import HYPOTHESES, BandPatches, fit_band, on_polygon, orientations, support
from analysis.detect.patches import MAX_FLATNESS, MIN_CELL_POINTS, Cells, Patches, _cells_for
from analysis.errors import NotATowerError, SceneError

BAND_M = 1.5  # height band of one polygon fit: below the shortest segment, above a window's height
LABEL_TOL_M, LABEL_TOL_REL = 0.06, 0.01  # a patch is the tower's within this of its band's apothem range
CENTRE_TOL_M, CENTRE_TOL_REL = 1.0, 0.25  # bands of one tower: centres this close to their median
APOTHEM_RATIO = (0.6, 1.5)  # ... and apothems within these ratios of their median
LINE_TOL_M = 0.05  # a band's centre this far off the tower's centre line is left out of that line
MIN_SHARE_WALLS = 0.2  # below this share of the wall-like patches the cloud is a scene: ask for roi
MIN_SHARE_POINTS = 0.02  # ... or below this share of the points
MARGIN_M, MARGIN_REL = 0.8, 0.15  # the tower's points: inside its polygon inflated by this
BELOW_M = 1.5  # ... from this far below its walls' foot (the ground there is the tower's context)
MAX_WALL_DEV, MIN_WALL_DEV = 0.12, np.radians(2.0)  # a wall's patches face this far off its direction at most
MAX_POINTS = 2_000_000  # the tower is found on a subsample of at most this many points


@_jit.inline
def _bracket(x, xp):
    """np.interp's bracket of one value in increasing ``xp``: (lo, hi), lo == hi where an end
    is held."""
    b = len(xp)
    if x <= xp[0] or b == 1:
        return 0, 0
    if x >= xp[b - 1]:
        return b - 1, b - 1
    lo, hi = 0, b - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo, hi


@_jit.inline
def _lerp(x, xp, fp, col, lo, hi):
    """np.interp's value of column ``col`` of ``fp`` (B, C) at x in the bracket (lo, hi)."""
    if lo == hi:
        return fp[lo, col]
    return fp[lo, col] + (fp[hi, col] - fp[lo, col]) / (xp[hi] - xp[lo]) * (x - xp[lo])


@_jit.jit
def inside_point(x, y, z, band_z, band_c, band_a, dirs, z_floor):
    """``Tower.inside`` for one point. ``band_a`` is (B, 1): every table a 2-d array, so that
    no per-point slice is made (a slice in a compiled loop costs as much as the rest)."""
    if z < z_floor:
        return False
    lo, hi = _bracket(z, band_z)
    lo_m, hi_m = _bracket(z - BAND_M, band_z)
    lo_p, hi_p = _bracket(z + BAND_M, band_z)
    a = max(
        max(_lerp(z - BAND_M, band_z, band_a, 0, lo_m, hi_m), _lerp(z + BAND_M, band_z, band_a, 0, lo_p, hi_p)),
        _lerp(z, band_z, band_a, 0, lo, hi),
    )
    limit = a + MARGIN_M + MARGIN_REL * a
    rx = x - _lerp(z, band_z, band_c, 0, lo, hi)
    ry = y - _lerp(z, band_z, band_c, 1, lo, hi)
    for k in range(dirs.shape[0]):
        if rx * dirs[k, 0] + ry * dirs[k, 1] > limit:
            return False
    return True


@_jit.jit
def _inside_mask(pts, start, stop, band_z, band_c, band_a, dirs, z_floor, out):
    for i in range(start, stop):
        out[i] = inside_point(
            np.float64(pts[i, 0]), np.float64(pts[i, 1]), np.float64(pts[i, 2]), band_z, band_c, band_a, dirs, z_floor
        )


@dataclass(frozen=True)
class Tower:
    """The polygon found: orientation ``theta0`` (rad, direction of wall 0, in (-pi/N, pi/N]),
    per height band (B,) its height, centre (B, 2), apothem and supporting patches; the walls'
    height range; the wall-like cells' direction (C,) (-1: not on the polygon); and how much
    of the cloud it is (shares of the wall-like patches and of the points)."""

    n_sides: int
    theta0: float
    band_z: np.ndarray
    band_centre: np.ndarray
    band_apothem: np.ndarray
    band_support: np.ndarray
    z_lo: float
    z_hi: float
    cells: Cells
    cell_dir: np.ndarray
    share_walls: float
    share_points: float

    def centre_at(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        return np.stack([np.interp(z, self.band_z, self.band_centre[:, a]) for a in (0, 1)], axis=-1)

    def apothem_at(self, z) -> np.ndarray:
        """The larger apothem of the nearest bands (steps make it jump between them)."""
        z = np.asarray(z, dtype=float)
        lo = np.interp(z - BAND_M, self.band_z, self.band_apothem)
        hi = np.interp(z + BAND_M, self.band_z, self.band_apothem)
        return np.maximum(np.maximum(lo, hi), np.interp(z, self.band_z, self.band_apothem))

    def axis_direction(self) -> np.ndarray:
        """Unit direction (3,) of the straight line through the bands' centres (the lean)."""
        if len(self.band_z) < 2:
            return np.array([0.0, 0.0, 1.0])
        slope = np.polyfit(self.band_z, self.band_centre, 1)[0]
        v = np.array([slope[0], slope[1], 1.0])
        return v / np.linalg.norm(v)

    def directions(self) -> np.ndarray:
        """Outward unit normals (N, 2) of the polygon's walls."""
        a = self.theta0 + 2 * np.pi * np.arange(self.n_sides) / self.n_sides
        return np.column_stack([np.cos(a), np.sin(a)])

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(M,) points inside the polygon inflated by the margin (MARGIN_M + MARGIN_REL a), from
        BELOW_M under the walls' foot up (the roof included). One compiled pass."""
        pts = np.ascontiguousarray(points)
        out = np.empty(len(pts), dtype=np.bool_)
        args = (
            np.ascontiguousarray(self.band_z, dtype=float),
            np.ascontiguousarray(self.band_centre, dtype=float),
            np.ascontiguousarray(self.band_apothem, dtype=float).reshape(-1, 1),
            np.ascontiguousarray(self.directions()),
            float(self.z_lo - BELOW_M),
            out,
        )
        _jit.run(lambda a, b: _inside_mask(pts, a, b, *args), _jit.ranges(len(pts)))
        return out

    @cached_property
    def patches(self) -> "Patches":
        """The patch table of the wall inliers' surface rule (:class:`Patches`), made once: the
        segments' fits and the final pass read the same."""
        c = self.cells
        sparse, flat = c.count < MIN_CELL_POINTS, c.flatness < MAX_FLATNESS
        normal = c.normal.astype(np.float32)
        normal[sparse | ~flat] = np.nan
        thick = np.where(sparse | flat, 0.0, c.thickness).astype(np.float32)
        return Patches(
            lo=np.asarray(c.lo, dtype=float),
            size=float(c.size),
            dims=np.asarray(c.dims, dtype=np.int64),
            keys=np.ascontiguousarray(c.keys, dtype=np.int64),
            normal=normal,
            thickness=thick,
        )

    def wall_direction(self, points: np.ndarray) -> np.ndarray:
        """Direction k (M,) of the polygon wall a point's patch lies on, -1 for clutter."""
        c = self.cells.lookup(points)
        return np.where(c >= 0, self.cell_dir[np.maximum(c, 0)], -1)


def _bands(z: np.ndarray) -> np.ndarray:
    lo, hi = float(z.min()), float(z.max())
    k = max(1, int(np.ceil((hi - lo) / BAND_M)))
    return lo + (hi - lo) * np.arange(k + 1) / k


def _patches(cells: Cells, wl: np.ndarray, z0: float, z1: float) -> BandPatches:
    idx = np.flatnonzero(wl & (cells.mean[:, 2] >= z0) & (cells.mean[:, 2] < z1))
    n2 = cells.normal[idx, :2]
    n2 = n2 / np.linalg.norm(n2, axis=1, keepdims=True)
    return BandPatches(xy=cells.mean[idx, :2], n2=n2, z=cells.mean[idx, 2], index=idx)


def _choose_orientation(cells, wl, edges_z, n_sides, rng) -> float:
    """The candidate orientation whose polygons the busiest bands support most."""
    thetas = orientations(cells.normal[wl], n_sides)
    counts = [len(_patches(cells, wl, a, b).xy) for a, b in zip(edges_z[:-1], edges_z[1:])]
    busiest = np.argsort(counts)[::-1][:4]
    best, best_score = thetas[0], -1
    for th in thetas:
        score = 0
        for b in busiest:
            fit = fit_band(_patches(cells, wl, edges_z[b], edges_z[b + 1]), th, n_sides, rng)
            score += 0 if fit is None else int(fit[1].sum()) * fit[2]
        if score > best_score:
            best, best_score = th, score
    return best


def _stack(fits, n_sides: int):
    """The bands that belong to one tower: their polygons share a centre and similar apothems,
    and cover enough directions."""
    need = min(n_sides, 3)
    live = [f for f in fits if f[1] is not None and f[1][2] >= need]
    if not live:
        return []
    # the centre and apothem most of the walls' evidence agrees on: medians weighted by each
    # band's support times its directions (a house's bands, with two or three directions, weigh less)
    w = np.array([float(f[1][1].sum()) * f[1][2] for f in live])
    cen = np.array([_weighted_median(np.array([f[1][0][a] for f in live]), w) for a in (0, 1)])
    apo = _weighted_median(np.array([f[1][0][2] for f in live]), w)
    tol = max(CENTRE_TOL_M, CENTRE_TOL_REL * apo)
    return [
        f
        for f in live
        if np.linalg.norm(f[1][0][:2] - cen) < tol and APOTHEM_RATIO[0] * apo < f[1][0][2] < APOTHEM_RATIO[1] * apo
    ]


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    order = np.argsort(x)
    cum = np.cumsum(w[order])
    return float(x[order][np.searchsorted(cum, 0.5 * cum[-1])])


def _refit_on_axis(stack, cells, wl, edges_z, theta0: float, n_sides: int):
    """The bands' polygons again, each with its centre on the straight line fitted through the
    centres of all bands (weighted by support, outlying bands left out): a band where the
    tower is mostly hidden and a facade or a fence is not (its foot behind a neighbour's wall)
    then only chooses its apothem, which the tower's visible walls settle."""
    if len(stack) < 3:
        return stack
    z = np.array([0.5 * (edges_z[b] + edges_z[b + 1]) for b, _ in stack])
    c = np.array([f[0][:2] for _, f in stack])
    w = np.array([float(f[1].sum()) for _, f in stack])
    keep = np.ones(len(z), dtype=bool)
    for _ in range(3):
        a = np.column_stack([np.ones(keep.sum()), z[keep]]) * np.sqrt(w[keep])[:, None]
        coef = np.linalg.lstsq(a, c[keep] * np.sqrt(w[keep])[:, None], rcond=None)[0]
        res = np.linalg.norm(c - np.column_stack([np.ones(len(z)), z]) @ coef, axis=1)
        keep = res < max(LINE_TOL_M, 3 * 1.4826 * np.median(res))
    apo = float(np.median([f[0][2] for _, f in stack]))
    out = []
    for b in range(len(edges_z) - 1):  # every band, also those a house or a tree won on its own
        zb = 0.5 * (edges_z[b] + edges_z[b + 1])
        centre = np.array([1.0, zb]) @ coef
        p = _patches(cells, wl, edges_z[b], edges_z[b + 1])
        a_b = _apothem_about(p, centre, theta0, n_sides) if len(p.xy) >= 3 else None
        if a_b is None or not APOTHEM_RATIO[0] * apo < a_b < APOTHEM_RATIO[1] * apo:
            continue
        poly = np.r_[centre, a_b]
        ok, k = on_polygon(p.xy, p.n2, poly[None], theta0, n_sides)
        out.append((b, (poly, ok[0], len(np.unique(k[0][ok[0]])))))
    return out


def _apothem_about(p: BandPatches, centre: np.ndarray, theta0: float, n_sides: int) -> float | None:
    """The apothem most patches of distinct directions agree on about a given centre."""
    cand = np.column_stack(
        [np.broadcast_to(centre, (len(p.xy), 2)), np.abs(np.einsum("ij,ij->i", p.xy - centre, p.n2))]
    )
    cand = cand[(cand[:, 2] > 0.5)][:: max(1, len(cand) // HYPOTHESES)]
    if not len(cand):
        return None
    count, dirs = support(p.xy, p.n2, cand, theta0, n_sides)
    best = int(np.argmax(count * dirs))
    if dirs[best] < 3:
        return None
    sel = on_polygon(p.xy, p.n2, cand[best : best + 1], theta0, n_sides)[0][0]
    return float(np.median(np.abs(np.einsum("ij,ij->i", p.xy[sel] - centre, p.n2[sel]))))


def _curvature(p_xy, p_n2, poly, theta0, n_sides) -> float:
    """Slope of the patches' normal deviation against their position across their wall's
    sector (both as angles about the centre): 0 for plane walls, 1 for a cylinder."""
    step = 2 * np.pi / n_sides
    rel = p_xy - poly[:2]
    sgn = np.where(np.einsum("ij,ij->i", rel, p_n2) >= 0, 1.0, -1.0)
    phi = np.arctan2(sgn * p_n2[:, 1], sgn * p_n2[:, 0])
    k = np.rint((phi - theta0) / step)
    dev = wrap_rad(phi - theta0 - k * step)
    pos = wrap_rad(np.arctan2(rel[:, 1], rel[:, 0]) - theta0 - k * step)
    var = float(np.var(pos))
    return float(np.mean((pos - pos.mean()) * (dev - dev.mean())) / var) if var > 0 else 0.0


def find_tower(points: np.ndarray, n_sides: int, rng: np.random.Generator) -> Tower:
    """The regular N-gon of plane walls in centred points (M, 3); raises NotATowerError when
    there is none, SceneError when it is a small part of the cloud."""
    sub = points if len(points) <= MAX_POINTS else points[np.sort(rng.choice(len(points), MAX_POINTS, replace=False))]
    cells = _cells_for(sub)
    wl = cells.wall_like()
    if wl.sum() < 4 * n_sides:
        raise NotATowerError(
            f"the cloud has almost no plane, near-vertical surface ({int(wl.sum())} wall-like patches of "
            f"{cells.size} m): it holds no walls of a tower (a terrain, a roof, vegetation?)."
        )
    edges_z = _bands(cells.mean[wl, 2])
    theta0 = _choose_orientation(cells, wl, edges_z, n_sides, rng)
    fits = [
        (b, fit_band(_patches(cells, wl, edges_z[b], edges_z[b + 1]), theta0, n_sides, rng))
        for b in range(len(edges_z) - 1)
    ]
    stack = _refit_on_axis(_stack(fits, n_sides), cells, wl, edges_z, theta0, n_sides)
    cell_dir = _label_cells(cells, wl, edges_z, stack, theta0, n_sides)
    on = cell_dir >= 0
    refined = _refine_orientation(cells, on, cell_dir, theta0, n_sides, stack)
    # the refined theta0 is wrapped to (-pi/N, pi/N]: renumber the directions to match it
    shift = int(np.rint((theta0 - refined) / (2 * np.pi / n_sides)))
    cell_dir[on] = np.mod(cell_dir[on] + shift, n_sides)
    theta0 = refined
    _check_directions(cells, cell_dir, theta0, n_sides)
    z_on = cells.mean[on, 2]
    tower = Tower(
        n_sides=n_sides,
        theta0=theta0,
        band_z=np.array([0.5 * (edges_z[b] + edges_z[b + 1]) for b, _ in stack]),
        band_centre=np.array([f[0][:2] for _, f in stack]),
        band_apothem=np.array([f[0][2] for _, f in stack]),
        band_support=np.array([int(f[1].sum()) for _, f in stack]),
        z_lo=float(np.percentile(z_on, 0.5)),
        z_hi=float(np.percentile(z_on, 99.5)),
        cells=cells,
        cell_dir=cell_dir,
        share_walls=float(on.sum() / wl.sum()),
        share_points=0.0,
    )
    tower = _with_share(tower, sub)
    _check_scene(tower)
    return tower


def _label_cells(cells: Cells, wl: np.ndarray, edges_z, stack, theta0: float, n_sides: int) -> np.ndarray:
    """The polygon direction (C,) of every patch on its band's polygon, -1 elsewhere; refuses
    a cloud where fewer than half the directions hold walls, or whose walls are curved."""
    cell_dir = np.full(len(cells.count), -1, dtype=np.int64)
    curv = []
    apos = np.array([f[0][2] for _, f in stack])
    for s_i, (b, (poly, _, _)) in enumerate(stack):
        p = _patches(cells, wl, edges_z[b], edges_z[b + 1])
        near = apos[max(s_i - 1, 0) : s_i + 2]  # a step between bands moves the walls by the apothem change
        tol = LABEL_TOL_M + LABEL_TOL_REL * poly[2]
        ok, k = on_polygon(
            p.xy, p.n2, poly[None], theta0, n_sides, (poly[2] - near.min() + tol, near.max() - poly[2] + tol)
        )
        ok = ok[0]
        cell_dir[p.index[ok]] = k[0][ok]
        curv.append((_curvature(p.xy[ok], p.n2[ok], poly, theta0, n_sides), int(ok.sum())))
    seen = set(cell_dir[cell_dir >= 0].tolist())
    if len(seen) < n_sides // 2 + 1:
        raise NotATowerError(
            f"no regular {n_sides}-gon of plane walls was found: at most {len(seen)} of its {n_sides} directions hold "
            "walls that agree on one centre and apothem. Check n_sides, or that the cloud is a polygonal tower."
        )
    slope = np.average([c for c, _ in curv], weights=[w for _, w in curv])
    if slope > 0.5:
        raise NotATowerError(
            f"the walls found are curved, not plane (their normals turn with the azimuth: slope {slope:.2f}): "
            "a round tower or a cylinder is not a polygonal prism; check n_sides."
        )
    return cell_dir


def _refine_orientation(cells, on, cell_dir, theta0, n_sides, stack) -> float:
    """theta0 from every on-polygon patch: the circular mean of its outward normal's deviation
    from its direction, wrapped to (-pi/N, pi/N]."""
    step = 2 * np.pi / n_sides
    n2 = cells.normal[on, :2] / np.linalg.norm(cells.normal[on, :2], axis=1, keepdims=True)
    dev = wrap_rad(np.arctan2(n2[:, 1], n2[:, 0]) - theta0 - cell_dir[on] * step)
    dev = np.where(np.abs(dev) > np.pi / 2, wrap_rad(dev + np.pi), dev)  # sign-free normals
    th = theta0 + float(np.angle(np.mean(np.exp(1j * dev))))
    return float(wrap_rad(n_sides * th) / n_sides)


def _check_directions(cells: Cells, cell_dir: np.ndarray, theta0: float, n_sides: int) -> None:
    """Each wall's patches must face its polygon direction: a wrong N snaps walls 2 pi / N'
    apart onto directions 2 pi / N apart, each a consistent angle off (an octagon read as a
    9-gon: 5, 10, 15 deg)."""
    step = 2 * np.pi / n_sides
    on = cell_dir >= 0
    n2 = cells.normal[on, :2] / np.linalg.norm(cells.normal[on, :2], axis=1, keepdims=True)
    dev = wrap_rad(np.arctan2(n2[:, 1], n2[:, 0]) - theta0 - cell_dir[on] * step)
    dev = np.where(np.abs(dev) > np.pi / 2, wrap_rad(dev + np.pi), dev)
    for k in range(n_sides):
        dk = dev[cell_dir[on] == k]
        if len(dk) >= 10 and abs(np.median(dk)) > max(MAX_WALL_DEV * step, MIN_WALL_DEV):
            az = np.degrees(theta0 + k * step) % 360
            raise NotATowerError(
                f"the walls do not face the directions of a regular {n_sides}-gon (the wall near {az:.0f} deg is "
                f"{np.degrees(np.median(dk)):+.1f} deg off its direction): check n_sides."
            )


def _with_share(tower: Tower, sub: np.ndarray) -> Tower:
    return replace(tower, share_points=float(tower.inside(sub).mean()))


def _check_scene(tower: Tower) -> None:
    if tower.share_walls < MIN_SHARE_WALLS or tower.share_points < MIN_SHARE_POINTS:
        c = tower.band_centre.mean(axis=0)
        raise SceneError(
            f"the largest regular {tower.n_sides}-gon found (centre {c[0]:+.1f}, {c[1]:+.1f} m from the cloud's "
            f"centre) holds {100 * tower.share_points:.0f} % of the points and {100 * tower.share_walls:.0f} % of the "
            "wall-like surfaces: the cloud is a scene rather than one tower; give roi (the tower's centre and a "
            "radius)."
        )
