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

from analysis import _jit
from analysis.errors import NotATowerError, SceneError
from analysis.preprocess import _cell_keys, _sorted_groups, bounds

CELL_M = 0.25  # patch size: small against a wall (>= 1 m wide), large against TLS/ALS spacing (1-5 cm)
CELL_M_SPARSE = 0.5  # for sparse clouds (ALS walls: 50-200 pts/m^2), so that a patch holds enough points
SPARSE_MEDIAN_POINTS = 12  # below this median count of wall points per small cell, use the larger cells
MIN_CELL_POINTS = 5  # a plane needs a few points more than three to say it is plane
MAX_FLATNESS = 0.12  # smallest / middle PCA eigenvalue of a plane patch (2 cm ALS noise on 0.25 m: ~0.08)
MAX_WALL_TILT = np.sin(np.radians(35.0))  # |n_z| of a wall-like patch (tapers of historic towers: < 5 deg)
BAND_M = 1.5  # height band of one polygon fit: below the shortest segment, above a window's height
SNAP = 0.25  # a patch belongs to a polygon direction when its normal is within SNAP * 2 pi / N of it
# a polygon hypothesis counts the patches within this of its apothem: the walls' scatter about a
# regular polygon (2 cm), a band's taper (1-2 cm) and patch noise (1-2 cm, ALS), not a facade 0.3 m off
SCORE_TOL_M, SCORE_TOL_REL = 0.08, 0.01
LABEL_TOL_M, LABEL_TOL_REL = 0.06, 0.01  # a patch is the tower's within this of its band's apothem range
TIGHT_TOL_M = 0.04  # the refined polygon's tolerance: 3 MAD of its walls' residuals plus this
SECTOR_SLACK = 1.15  # a patch lies in its wall's sector, widened by 15 % (damaged corners, lean)
HYPOTHESES = 120  # triples of patches per band; x 8 signs. Enough: a third of the patches are the tower's
SCORE_MAX = 2500  # patches a band's hypotheses are scored on
CENTRE_TOL_M, CENTRE_TOL_REL = 1.0, 0.25  # bands of one tower: centres this close to their median
APOTHEM_RATIO = (0.6, 1.5)  # ... and apothems within these ratios of their median
LINE_TOL_M = 0.05  # a band's centre this far off the tower's centre line is left out of that line
MIN_SHARE_WALLS = 0.2  # below this share of the wall-like patches the cloud is a scene: ask for roi
MIN_SHARE_POINTS = 0.02  # ... or below this share of the points
MARGIN_M, MARGIN_REL = 0.8, 0.15  # the tower's points: inside its polygon inflated by this
BELOW_M = 1.5  # ... from this far below its walls' foot (the ground there is the tower's context)
MAX_WALL_DEV, MIN_WALL_DEV = 0.12, np.radians(2.0)  # a wall's patches face this far off its direction at most
MAX_POINTS = 2_000_000  # the tower is found on a subsample of at most this many points


def grid_lookup(points: np.ndarray, lo, size: float, dims, keys: np.ndarray) -> np.ndarray:
    """Index (M,) into the sorted cell ``keys`` of each point's cubic cell (corner ``lo``, edge
    ``size``, ``dims`` cells), -1 for a cell not among them."""
    ijk = np.floor((points - lo) / size).astype(np.int64)
    inside = ((ijk >= 0) & (ijk < dims)).all(axis=1)
    key = (ijk[:, 2] * dims[1] + ijk[:, 1]) * dims[0] + ijk[:, 0]
    pos = np.clip(np.searchsorted(keys, key), 0, len(keys) - 1)
    return np.where(inside & (keys[pos] == key), pos, -1)


@dataclass(frozen=True)
class Cells:
    """Surface patches of a cubic grid (corner ``lo`` (3,), edge ``size`` m, ``dims`` (3,)
    cells): the sorted keys (C,) of the occupied cells, and per cell its point count, mean
    (C, 3), unit PCA normal (C, 3) (sign arbitrary), flatness (smallest / middle eigenvalue)
    and thickness (m, the RMS distance of its points from their PCA plane)."""

    keys: np.ndarray
    count: np.ndarray
    mean: np.ndarray
    normal: np.ndarray
    flatness: np.ndarray
    thickness: np.ndarray
    size: float
    lo: np.ndarray
    dims: np.ndarray

    def wall_like(self) -> np.ndarray:
        return (self.count >= MIN_CELL_POINTS) & (self.flatness < MAX_FLATNESS) & (np.abs(self.normal[:, 2]) < MAX_WALL_TILT)

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Cell index (M,) of each point, -1 for a point in a cell that held no point here."""
        return grid_lookup(points, self.lo, self.size, self.dims, self.keys)


@dataclass(frozen=True)
class Patches:
    """The surface patches as the wall inliers' rule reads them (:func:`analysis._kernels.surface_ok`):
    the grid of :class:`Cells` and per cell a float32 unit normal, NaN where the patch cannot
    tell which way it faces (fewer than MIN_CELL_POINTS points, or not flat: flatness at least
    MAX_FLATNESS), and the thickness of a patch that is not flat (m; 0 for the others).

    Not flat is not the same as not plane. A fixed grid cuts a wall into full cells and
    slivers; a sliver's points are a strip of the noise band (2 cm ALS noise makes every strip
    under about 20 cm "not flat" by the eigenvalue ratio), and which points fall into a sliver
    depends on their noise across the wall. Rejecting every patch that is not flat biased the
    ALS wall planes by half a sigma per wall, the same in every scan of a tower (issue 11). A
    patch that is not flat is not plane when it is also thick, its points farther from one
    plane than the wall's inlier distance (a corner, a ledge's edge, a window's reveal,
    foliage); a flat one is judged by the way it faces."""

    lo: np.ndarray
    size: float
    dims: np.ndarray
    keys: np.ndarray
    normal: np.ndarray
    thickness: np.ndarray

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Cell index (M,) of each point, -1 where its cell held no point (``Cells.lookup``)."""
        return grid_lookup(points, self.lo, self.size, self.dims, self.keys)

    def arrays(self) -> tuple:
        """The table as the compiled rule takes it."""
        return self.lo, self.size, self.dims, self.keys, self.normal, self.thickness

    @staticmethod
    def none() -> "Patches":
        """No patches: the surface rule keeps every point."""
        return Patches(lo=np.zeros(3), size=1.0, dims=np.ones(3, dtype=np.int64), keys=np.empty(0, dtype=np.int64),
                       normal=np.empty((0, 3), dtype=np.float32), thickness=np.empty(0, dtype=np.float32))


def surface_cells(points: np.ndarray, size: float) -> Cells:
    """PCA plane of the points of every cubic cell of edge ``size`` (m); points (M, 3) centred."""
    lo, hi = bounds(points)
    lo = np.floor(lo / size) * size  # a grid that does not depend on the subsample
    key, n_keys = _cell_keys(points, lo, hi, size)
    order, starts = _sorted_groups(key, n_keys)
    count = np.diff(np.r_[starts, len(order)]).astype(np.float64)
    q = points[order] - lo
    s1 = np.stack([np.add.reduceat(q[:, a], starts) for a in range(3)], axis=1)
    mean = s1 / count[:, None]
    cov = np.empty((len(starts), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.add.reduceat(q[:, a] * q[:, b], starts) / count - mean[:, a] * mean[:, b]
    w, v = np.linalg.eigh(cov)
    flat = w[:, 0] / np.maximum(w[:, 1], 1e-12)
    dims = np.floor((hi - lo) / size).astype(np.int64) + 1
    return Cells(keys=key[order[starts]], count=count, mean=mean + lo, normal=v[:, :, 0], flatness=flat,
                 thickness=np.sqrt(np.maximum(w[:, 0], 0.0)), size=size, lo=lo, dims=dims)


def _cells_for(points: np.ndarray) -> Cells:
    """Patches of CELL_M, or of CELL_M_SPARSE where the walls are sampled too sparsely for the
    small ones (ALS): decided on the wall-like patches of the large cells, whose points a small
    cell would hold a quarter of (the ground's density must not decide for the walls)."""
    coarse = surface_cells(points, CELL_M_SPARSE)
    wl = coarse.wall_like()
    per_small = np.median(coarse.count[wl]) * (CELL_M / CELL_M_SPARSE) ** 2 if wl.any() else 0.0
    return coarse if per_small < SPARSE_MEDIAN_POINTS else surface_cells(points, CELL_M)


def orientations(normals: np.ndarray, n_sides: int, peaks: int = 2) -> list[float]:
    """Candidate polygon orientations theta0 (rad, in [0, 2 pi / N)) from the azimuths of
    sign-free normals (K, 3): the strongest peaks of their 2N-fold histogram, each with the
    alternative half a step away (the 2N-fold angle cannot tell them apart)."""
    step = 2 * np.pi / n_sides
    phi = np.arctan2(normals[:, 1], normals[:, 0])
    folded = np.mod(2 * n_sides * phi, 2 * np.pi)
    bins = 180
    hist = np.bincount((folded / (2 * np.pi) * bins).astype(int) % bins, minlength=bins).astype(float)
    kernel = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)
    smooth = np.convolve(np.r_[hist[-6:], hist, hist[:6]], kernel, mode="same")[6:-6]
    out = []
    for _ in range(peaks):
        b = int(np.argmax(smooth))
        if smooth[b] <= 0:
            break
        # the peak's circular mean, from the cells within two bins of it
        centre = (b + 0.5) / bins * 2 * np.pi
        near = np.abs(np.angle(np.exp(1j * (folded - centre)))) < 2 * 2 * np.pi / bins
        ang = np.angle(np.mean(np.exp(1j * folded[near]))) if near.any() else centre
        theta = np.mod(ang, 2 * np.pi) / (2 * n_sides)
        out += [theta, np.mod(theta + step / 2, step)]
        smooth[np.abs(np.angle(np.exp(1j * ((np.arange(bins) + 0.5) / bins * 2 * np.pi - centre)))) < 0.6] = 0
    return out


@dataclass(frozen=True)
class _Patches:
    """The wall-like patches of one height band: positions (C, 2), unit horizontal normals
    (C, 2) (sign free), heights (C,), and their indices among all cells."""

    xy: np.ndarray
    n2: np.ndarray
    z: np.ndarray
    index: np.ndarray


def _wrap(a):
    """Angles wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)


def _facing(n2: np.ndarray, theta0: float, n_sides: int):
    """For each patch and each sign of its normal (+, -): the polygon direction k (C,) it
    snaps to, whether it is within SNAP of it, and that direction's unit vector (C, 2)."""
    step = 2 * np.pi / n_sides
    out = []
    for sgn in (1.0, -1.0):
        phi = np.arctan2(sgn * n2[:, 1], sgn * n2[:, 0])
        k = np.rint((phi - theta0) / step)
        ok = np.abs(_wrap(phi - theta0 - k * step)) < SNAP * step
        a = theta0 + k * step
        out.append((np.mod(k, n_sides).astype(np.int64), ok, np.column_stack([np.cos(a), np.sin(a)])))
    return out


def _on_polygon(xy, n2, cand: np.ndarray, theta0: float, n_sides: int, tol=None):
    """For polygon hypotheses ``cand`` (H, 3) = (c_x, c_y, a) and patches: (H, C) support mask
    and the (H, C) direction index k of each patch (its normal turned outward from c).
    ``tol``: the apothem tolerance (m): a number, a pair (below, above) a, or by default
    SCORE_TOL_M + SCORE_TOL_REL * a.

    A patch supports a polygon when, its normal turned away from the centre, it faces one of
    the polygon's directions (within SNAP), lies within the tolerance of that wall's line and
    within the wall's sector (widened by SECTOR_SLACK). The angles are taken per patch once;
    per hypothesis the tests are products and comparisons (cos of the sector's half angle)."""
    step = 2 * np.pi / n_sides
    (kp, okp, up), (km, okm, um) = _facing(n2, theta0, n_sides)
    rx = xy[None, :, 0] - cand[:, 0:1]
    ry = xy[None, :, 1] - cand[:, 1:2]
    proj = rx * n2[None, :, 0] + ry * n2[None, :, 1]
    plus = proj >= 0
    tol = SCORE_TOL_M + SCORE_TOL_REL * cand[:, 2:3] if tol is None else tol
    below, above = (tol, tol) if np.ndim(tol) == 0 or np.shape(tol) != (2,) else tol
    off = np.abs(proj) - cand[:, 2:3]
    along = np.where(plus, rx * up[None, :, 0] + ry * up[None, :, 1], rx * um[None, :, 0] + ry * um[None, :, 1])
    in_sector = along > np.hypot(rx, ry) * np.cos(min(SECTOR_SLACK * step / 2, np.pi))
    ok = (off > -below) & (off < above) & np.where(plus, okp[None], okm[None]) & in_sector
    return ok, np.where(plus, kp[None], km[None])


@_jit.jit
def _support_kernel(xy, n2, cand, kp, okp, up, km, okm, um, cos_sector, tol_m, tol_rel, n_sides, count, dirs):
    seen = np.zeros(n_sides, dtype=np.bool_)
    for h in range(cand.shape[0]):
        cx, cy, a = cand[h, 0], cand[h, 1], cand[h, 2]
        tol = tol_m + tol_rel * a
        seen[:] = False
        for c in range(xy.shape[0]):
            rx, ry = xy[c, 0] - cx, xy[c, 1] - cy
            proj = rx * n2[c, 0] + ry * n2[c, 1]
            off = abs(proj) - a
            if off <= -tol or off >= tol:
                continue
            if proj >= 0:
                if not okp[c] or rx * up[c, 0] + ry * up[c, 1] <= np.sqrt(rx * rx + ry * ry) * cos_sector:
                    continue
                k = kp[c]
            else:
                if not okm[c] or rx * um[c, 0] + ry * um[c, 1] <= np.sqrt(rx * rx + ry * ry) * cos_sector:
                    continue
                k = km[c]
            count[h] += 1
            if not seen[k]:
                seen[k] = True
                dirs[h] += 1


def _support(xy, n2, cand: np.ndarray, theta0: float, n_sides: int) -> tuple[np.ndarray, np.ndarray]:
    """``_on_polygon`` with the default tolerance, reduced: per hypothesis (H,) the number of
    supporting patches and of distinct directions among them (one compiled loop, no (H, C)
    arrays)."""
    step = 2 * np.pi / n_sides
    (kp, okp, up), (km, okm, um) = _facing(n2, theta0, n_sides)
    count = np.zeros(len(cand), dtype=np.int64)
    dirs = np.zeros(len(cand), dtype=np.int64)
    _support_kernel(np.ascontiguousarray(xy, dtype=float), np.ascontiguousarray(n2, dtype=float),
                    np.ascontiguousarray(cand, dtype=float), kp, okp, up, km, okm, um,
                    float(np.cos(min(SECTOR_SLACK * step / 2, np.pi))), SCORE_TOL_M, SCORE_TOL_REL, n_sides, count, dirs)
    return count, dirs


def _hypotheses(p: _Patches, theta0: float, n_sides: int, rng) -> np.ndarray:
    """Polygons (H, 3) through triples of patches, for every choice of their normals' signs,
    kept when the three patches lie on it in three distinct directions."""
    c = len(p.xy)
    tri = rng.integers(0, c, (HYPOTHESES, 3))
    signs = np.array([[a, b, d] for a in (1, -1) for b in (1, -1) for d in (1, -1)], dtype=float)
    n = p.n2[tri][:, None] * signs[None, :, :, None]  # (H, 8, 3, 2)
    s = np.einsum("htj,htj->ht", p.n2[tri], p.xy[tri])[:, None] * signs[None]
    a = np.concatenate([n, np.ones((*n.shape[:3], 1))], axis=3).reshape(-1, 3, 3)
    b = s.reshape(-1, 3)
    good = np.abs(np.linalg.det(a)) > 1e-3
    sol = np.linalg.solve(a[good], b[good][..., None])[..., 0]
    sol = sol[(sol[:, 2] > 0.5) & (sol[:, 2] < 60.0)]
    if not len(sol):
        return sol
    count, _ = _support(p.xy, p.n2, sol, theta0, n_sides)
    return sol[count >= 3]


def _fit_band(p: _Patches, theta0: float, n_sides: int, rng) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The band's polygon (c_x, c_y, a), its supporting patches (mask over the band's) and how
    many directions they cover; None when no polygon is supported."""
    if len(p.xy) < 3:
        return None
    cand = _hypotheses(p, theta0, n_sides, rng)
    if not len(cand):
        return None
    ev = np.arange(len(p.xy)) if len(p.xy) <= SCORE_MAX else rng.choice(len(p.xy), SCORE_MAX, replace=False)
    count, dirs = _support(p.xy[ev], p.n2[ev], cand, theta0, n_sides)
    score = count * np.minimum(dirs, n_sides)
    best = cand[int(np.argmax(score))]
    step = 2 * np.pi / n_sides
    tol = None
    for _ in range(3):  # least squares on the supporting patches, along their exact directions,
        # the tolerance shrinking to the walls' own scatter (a facade 0.5 m away drops out)
        ok1, k1 = _on_polygon(p.xy, p.n2, best[None], theta0, n_sides, tol)
        ok1, k1 = ok1[0], k1[0]
        if ok1.sum() < 3 or len(np.unique(k1[ok1])) < 3:
            return None
        u = np.column_stack([np.cos(theta0 + k1[ok1] * step), np.sin(theta0 + k1[ok1] * step)])
        rows = np.column_stack([u, np.ones(len(u))])
        rhs = np.einsum("ij,ij->i", u, p.xy[ok1])
        best = np.linalg.lstsq(rows, rhs, rcond=None)[0]
        res = rhs - rows @ best
        tol = float(np.clip(3 * 1.4826 * np.median(np.abs(res - np.median(res))) + TIGHT_TOL_M,
                            TIGHT_TOL_M, SCORE_TOL_M + SCORE_TOL_REL * best[2]))
    ok1, k1 = _on_polygon(p.xy, p.n2, best[None], theta0, n_sides)
    return best, ok1[0], len(np.unique(k1[0][ok1[0]]))


@_jit.jit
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


@_jit.jit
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
    a = max(max(_lerp(z - BAND_M, band_z, band_a, 0, lo_m, hi_m), _lerp(z + BAND_M, band_z, band_a, 0, lo_p, hi_p)),
            _lerp(z, band_z, band_a, 0, lo, hi))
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
        out[i] = inside_point(np.float64(pts[i, 0]), np.float64(pts[i, 1]), np.float64(pts[i, 2]), band_z, band_c,
                              band_a, dirs, z_floor)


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
        args = (np.ascontiguousarray(self.band_z, dtype=float), np.ascontiguousarray(self.band_centre, dtype=float),
                np.ascontiguousarray(self.band_apothem, dtype=float).reshape(-1, 1), np.ascontiguousarray(self.directions()),
                float(self.z_lo - BELOW_M), out)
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
        return Patches(lo=np.asarray(c.lo, dtype=float), size=float(c.size), dims=np.asarray(c.dims, dtype=np.int64),
                       keys=np.ascontiguousarray(c.keys, dtype=np.int64), normal=normal, thickness=thick)

    def wall_direction(self, points: np.ndarray) -> np.ndarray:
        """Direction k (M,) of the polygon wall a point's patch lies on, -1 for clutter."""
        c = self.cells.lookup(points)
        return np.where(c >= 0, self.cell_dir[np.maximum(c, 0)], -1)


def _bands(z: np.ndarray) -> np.ndarray:
    lo, hi = float(z.min()), float(z.max())
    k = max(1, int(np.ceil((hi - lo) / BAND_M)))
    return lo + (hi - lo) * np.arange(k + 1) / k


def _patches(cells: Cells, wl: np.ndarray, z0: float, z1: float) -> _Patches:
    idx = np.flatnonzero(wl & (cells.mean[:, 2] >= z0) & (cells.mean[:, 2] < z1))
    n2 = cells.normal[idx, :2]
    n2 = n2 / np.linalg.norm(n2, axis=1, keepdims=True)
    return _Patches(xy=cells.mean[idx, :2], n2=n2, z=cells.mean[idx, 2], index=idx)


def _choose_orientation(cells, wl, edges_z, n_sides, rng) -> float:
    """The candidate orientation whose polygons the busiest bands support most."""
    thetas = orientations(cells.normal[wl], n_sides)
    counts = [len(_patches(cells, wl, a, b).xy) for a, b in zip(edges_z[:-1], edges_z[1:])]
    busiest = np.argsort(counts)[::-1][:4]
    best, best_score = thetas[0], -1
    for th in thetas:
        score = 0
        for b in busiest:
            fit = _fit_band(_patches(cells, wl, edges_z[b], edges_z[b + 1]), th, n_sides, rng)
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
    return [f for f in live if np.linalg.norm(f[1][0][:2] - cen) < tol
            and APOTHEM_RATIO[0] * apo < f[1][0][2] < APOTHEM_RATIO[1] * apo]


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
        ok, k = _on_polygon(p.xy, p.n2, poly[None], theta0, n_sides)
        out.append((b, (poly, ok[0], len(np.unique(k[0][ok[0]])))))
    return out


def _apothem_about(p: _Patches, centre: np.ndarray, theta0: float, n_sides: int) -> float | None:
    """The apothem most patches of distinct directions agree on about a given centre."""
    cand = np.column_stack([np.broadcast_to(centre, (len(p.xy), 2)), np.abs(np.einsum("ij,ij->i", p.xy - centre, p.n2))])
    cand = cand[(cand[:, 2] > 0.5)][:: max(1, len(cand) // HYPOTHESES)]
    if not len(cand):
        return None
    count, dirs = _support(p.xy, p.n2, cand, theta0, n_sides)
    best = int(np.argmax(count * dirs))
    if dirs[best] < 3:
        return None
    sel = _on_polygon(p.xy, p.n2, cand[best : best + 1], theta0, n_sides)[0][0]
    return float(np.median(np.abs(np.einsum("ij,ij->i", p.xy[sel] - centre, p.n2[sel]))))


def _curvature(p_xy, p_n2, poly, theta0, n_sides) -> float:
    """Slope of the patches' normal deviation against their position across their wall's
    sector (both as angles about the centre): 0 for plane walls, 1 for a cylinder."""
    step = 2 * np.pi / n_sides
    rel = p_xy - poly[:2]
    sgn = np.where(np.einsum("ij,ij->i", rel, p_n2) >= 0, 1.0, -1.0)
    phi = np.arctan2(sgn * p_n2[:, 1], sgn * p_n2[:, 0])
    k = np.rint((phi - theta0) / step)
    dev = _wrap(phi - theta0 - k * step)
    pos = _wrap(np.arctan2(rel[:, 1], rel[:, 0]) - theta0 - k * step)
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
            f"{cells.size} m): it holds no walls of a tower (a terrain, a roof, vegetation?).")
    edges_z = _bands(cells.mean[wl, 2])
    theta0 = _choose_orientation(cells, wl, edges_z, n_sides, rng)
    fits = [(b, _fit_band(_patches(cells, wl, edges_z[b], edges_z[b + 1]), theta0, n_sides, rng))
            for b in range(len(edges_z) - 1)]
    stack = _refit_on_axis(_stack(fits, n_sides), cells, wl, edges_z, theta0, n_sides)
    step = 2 * np.pi / n_sides
    cell_dir = np.full(len(cells.count), -1, dtype=np.int64)
    curv = []
    apos = np.array([f[0][2] for _, f in stack])
    for s_i, (b, (poly, _, _)) in enumerate(stack):
        p = _patches(cells, wl, edges_z[b], edges_z[b + 1])
        near = apos[max(s_i - 1, 0) : s_i + 2]  # a step between bands moves the walls by the apothem change
        tol = LABEL_TOL_M + LABEL_TOL_REL * poly[2]
        ok, k = _on_polygon(p.xy, p.n2, poly[None], theta0, n_sides, (poly[2] - near.min() + tol, near.max() - poly[2] + tol))
        ok = ok[0]
        cell_dir[p.index[ok]] = k[0][ok]
        curv.append((_curvature(p.xy[ok], p.n2[ok], poly, theta0, n_sides), int(ok.sum())))
    seen = set(cell_dir[cell_dir >= 0].tolist())
    if len(seen) < n_sides // 2 + 1:
        raise NotATowerError(
            f"no regular {n_sides}-gon of plane walls was found: at most {len(seen)} of its {n_sides} directions hold "
            "walls that agree on one centre and apothem. Check n_sides, or that the cloud is a polygonal tower.")
    slope = np.average([c for c, _ in curv], weights=[w for _, w in curv])
    if slope > 0.5:
        raise NotATowerError(
            f"the walls found are curved, not plane (their normals turn with the azimuth: slope {slope:.2f}): "
            "a round tower or a cylinder is not a polygonal prism; check n_sides.")
    on = cell_dir >= 0
    refined = _refine_orientation(cells, on, cell_dir, theta0, n_sides, stack)
    # the refined theta0 is wrapped to (-pi/N, pi/N]: renumber the directions to match it
    shift = int(np.rint((theta0 - refined) / step))
    cell_dir[on] = np.mod(cell_dir[on] + shift, n_sides)
    theta0 = refined
    _check_directions(cells, cell_dir, theta0, n_sides)
    z_on = cells.mean[on, 2]
    tower = Tower(n_sides=n_sides, theta0=theta0,
                  band_z=np.array([0.5 * (edges_z[b] + edges_z[b + 1]) for b, _ in stack]),
                  band_centre=np.array([f[0][:2] for _, f in stack]), band_apothem=np.array([f[0][2] for _, f in stack]),
                  band_support=np.array([int(f[1].sum()) for _, f in stack]),
                  z_lo=float(np.percentile(z_on, 0.5)), z_hi=float(np.percentile(z_on, 99.5)), cells=cells,
                  cell_dir=cell_dir, share_walls=float(on.sum() / wl.sum()), share_points=0.0)
    tower = _with_share(tower, sub)
    _check_scene(tower)
    return tower


def _refine_orientation(cells, on, cell_dir, theta0, n_sides, stack) -> float:
    """theta0 from every on-polygon patch: the circular mean of its outward normal's deviation
    from its direction, wrapped to (-pi/N, pi/N]."""
    step = 2 * np.pi / n_sides
    n2 = cells.normal[on, :2] / np.linalg.norm(cells.normal[on, :2], axis=1, keepdims=True)
    dev = _wrap(np.arctan2(n2[:, 1], n2[:, 0]) - theta0 - cell_dir[on] * step)
    dev = np.where(np.abs(dev) > np.pi / 2, _wrap(dev + np.pi), dev)  # sign-free normals
    th = theta0 + float(np.angle(np.mean(np.exp(1j * dev))))
    return float(_wrap(n_sides * th) / n_sides)


def _check_directions(cells: Cells, cell_dir: np.ndarray, theta0: float, n_sides: int) -> None:
    """Each wall's patches must face its polygon direction: a wrong N snaps walls 2 pi / N'
    apart onto directions 2 pi / N apart, each a consistent angle off (an octagon read as a
    9-gon: 5, 10, 15 deg)."""
    step = 2 * np.pi / n_sides
    on = cell_dir >= 0
    n2 = cells.normal[on, :2] / np.linalg.norm(cells.normal[on, :2], axis=1, keepdims=True)
    dev = _wrap(np.arctan2(n2[:, 1], n2[:, 0]) - theta0 - cell_dir[on] * step)
    dev = np.where(np.abs(dev) > np.pi / 2, _wrap(dev + np.pi), dev)
    for k in range(n_sides):
        dk = dev[cell_dir[on] == k]
        if len(dk) >= 10 and abs(np.median(dk)) > max(MAX_WALL_DEV * step, MIN_WALL_DEV):
            az = np.degrees(theta0 + k * step) % 360
            raise NotATowerError(
                f"the walls do not face the directions of a regular {n_sides}-gon (the wall near {az:.0f} deg is "
                f"{np.degrees(np.median(dk)):+.1f} deg off its direction): check n_sides.")


def _with_share(tower: Tower, sub: np.ndarray) -> Tower:
    return replace(tower, share_points=float(tower.inside(sub).mean()))


def _check_scene(tower: Tower) -> None:
    if tower.share_walls < MIN_SHARE_WALLS or tower.share_points < MIN_SHARE_POINTS:
        c = tower.band_centre.mean(axis=0)
        raise SceneError(
            f"the largest regular {tower.n_sides}-gon found (centre {c[0]:+.1f}, {c[1]:+.1f} m from the cloud's "
            f"centre) holds {100 * tower.share_points:.0f} % of the points and {100 * tower.share_walls:.0f} % of the "
            "wall-like surfaces: the cloud is a scene rather than one tower; give roi (the tower's centre and a radius).")


STRAY_REACH_M = 3.0  # plane surfaces this close to the polygon (or inside its margin) are reported
STRAY_MIN_AREA_M2 = 2.0  # ... when at least this large
STRAY_TOL_M = 0.1  # a stray plane's patches lie within this of it
STRAY_MIN_OUT_M = 0.15  # a stray plane stands at least this far outside the tower's polygon
STRAY_MAX = 6  # at most this many are reported (the largest)
STRAY_HYPOTHESES = 400  # patches tried as a stray plane's hypothesis per round
STRAY_ALIGN_DEG = 10.0  # ... and the patches of that plane face within this of it


@dataclass(frozen=True)
class StrayPlane:
    """A plane surface near the tower that is not one of its walls (a facade, a fence, a
    buttress): the math azimuth (deg) of its normal turned away from the tower, its distance
    (m) outside the tower's polygon, its area (m^2, patches x cell area), its height range."""

    azimuth_deg: float
    distance_m: float
    area_m2: float
    z_lo: float
    z_hi: float


def stray_planes(tower: Tower) -> list[StrayPlane]:
    """The largest plane surfaces near the tower whose patches are wall-like but on none of its
    walls: found by a sequential RANSAC on the patches (each patch a hypothesis of its own
    plane), so that the report can say what it left out (issue 5)."""
    cells = tower.cells
    wl = cells.wall_like() & (tower.cell_dir < 0)
    if not wl.any():
        return []
    z = cells.mean[:, 2]
    rel = cells.mean[:, :2] - tower.centre_at(z)
    outside = (rel @ tower.directions().T - tower.apothem_at(z)[:, None]).max(axis=1)
    idx = np.flatnonzero(wl & (outside < STRAY_REACH_M) & (z > tower.z_lo - BELOW_M) & (z < tower.z_hi + 1.0))
    n2 = cells.normal[idx, :2] / np.linalg.norm(cells.normal[idx, :2], axis=1, keepdims=True)
    xy, left, out = cells.mean[idx, :2], np.ones(len(idx), dtype=bool), []
    area_per = cells.size**2
    while left.sum() * area_per >= STRAY_MIN_AREA_M2 and len(out) < STRAY_MAX:
        cand = np.flatnonzero(left)
        sub = cand if len(cand) <= STRAY_HYPOTHESES else cand[:: len(cand) // STRAY_HYPOTHESES + 1]
        dist = np.abs(np.einsum("hcj,hj->hc", xy[None, cand] - xy[sub][:, None], n2[sub]))
        aligned = np.abs(n2[sub] @ n2[cand].T) > np.cos(np.radians(STRAY_ALIGN_DEG))
        support = ((dist < STRAY_TOL_M) & aligned).sum(axis=1)
        best = int(np.argmax(support))
        members = cand[(dist[best] < STRAY_TOL_M) & aligned[best]]
        if len(members) * area_per < STRAY_MIN_AREA_M2:
            break
        left[members] = False
        m = idx[members]
        n = n2[sub[best]]
        c = xy[members].mean(axis=0) - tower.centre_at(z[m].mean())
        n = n if n @ c >= 0 else -n
        plane = StrayPlane(azimuth_deg=float(np.degrees(np.arctan2(n[1], n[0])) % 360),
                           distance_m=float(np.median(outside[m])), area_m2=float(len(members) * area_per),
                           z_lo=float(z[m].min()), z_hi=float(z[m].max()))
        if plane.distance_m > STRAY_MIN_OUT_M:  # nearer: the tower's own corners and odd patches
            out.append(plane)
    return out
