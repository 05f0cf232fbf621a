"""The uncertainty of every number (spec section 19): a seeded block bootstrap.

The spread an estimate would have if the same tower were scanned again with the same noise,
density, coverage and clutter is estimated by re-drawing what the scan gave: each wall's
inliers, cell by cell (:mod:`analysis.fit.moments`: 0.25 m of wall by one section row), get a
Poisson(1) weight per replicate, and the whole chain of formulas (:mod:`analysis.derive`) runs
again on the re-weighted moments. Cells, not points, are re-drawn so that the noise that
points near each other share (a patch of masonry, one station's range error) is re-drawn
together. What the points do not say is drawn from its own model:

- a wall that is not plane (a bulge of a few millimetres): its plane moved by a draw of how far
  its curvature moves it (:func:`curvature_shift`), since the plane of a bulging wall is defined
  only to within its bulge; zero for a plane wall;
- an imputed wall (spec 20): the regular polygon of the replicate's measured walls, moved by
  a draw of one wall's scatter about that polygon (its apothem, inclination and azimuth
  residuals), so its sigma is that of the implied plane, not zero;
- an ``auto`` transition plane (spec 6): its per-wall step heights moved by their own scatter
  about the fitted plane;
- the tower's bottom and top (spec 7): moved by the uncertainty of a half-density edge.

Replicate 0 is the estimate itself (unit weights, no draws). The random numbers come from the
analysis seed, so the report is reproducible byte for byte.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import fit_plane, plane_basis
from analysis.core.polygon import fit_polygon, implied_plane
from analysis.derive.geometry import Batch
from analysis.fit.moments import SegmentMoments, planes_from_moments

REPLICATES = 200  # bootstrap replicates: a sigma to ~5 % (1 / sqrt(2 B)), a tenth of a second of formulas
STEP_SIGMA_FLOOR_M = 0.003  # a transition's per-wall step height is known to no better than this (1 cm bins)
MAD_TO_SIGMA = 1.4826  # a normal distribution's standard deviation over its median absolute deviation
MIN_CELLS = 3  # a replicate keeps the estimate's plane for a wall left with fewer weighted cells
MIN_COV_REPLICATES = 20  # a plane's covariance is read from at least this many replicates (else the fit's own)
COV_OUTLIER = 5.0  # replicates beyond this many sigmas (a lost cell strip) leave a plane's correlations
SIGMA_FLOOR = 1e-12  # a sigma is never exactly 0 (spec 19): exact-by-construction values get this
NONPLANAR_MIN_CELLS = 12  # a wall's non-planarity is measured on at least this many cells


def _stratified(draw: np.ndarray, n: np.ndarray, stratum: np.ndarray, out: np.ndarray) -> None:
    """Poisson draws (B, C) rescaled into ``out`` (B, C) so that every stratum keeps its number
    of points ``n`` (C,) (a stratum whose cells all drew 0 keeps its cells as they are)."""
    total = np.bincount(stratum, n)
    for r in range(len(draw)):
        d = draw[r].astype(float)
        got = np.bincount(stratum, d * n, minlength=len(total))
        scale = np.where(got > 0, total / np.where(got > 0, got, 1.0), 0.0)
        out[r] = np.where(got[stratum] > 0, d * scale[stratum], 1.0)


@dataclass(frozen=True)
class CellWeights:
    """One segment's cell weights for its moments and for its slab moments, each (1 + B, C)
    when asked for: row 0 all ones (the estimate), then one Poisson(1) draw per cell, rescaled
    so that every (wall, section row) keeps its number of points (and of slab points).

    Only the draws are kept, one byte per cell and replicate (they are small counts): the
    weights as float64 are 16 bytes per cell and replicate for the two, 58 MB for a 10M-point
    tower's 18,000 cells, which were the analysis's peak of memory; they are made again, the
    same numbers, for each of the few steps that read them."""

    draw: np.ndarray | None  # (B, C) the Poisson draws; None: the estimate only
    stratum: np.ndarray  # (C,) each cell's (wall, section row)
    n: np.ndarray  # (C,) each cell's points
    n_slab: np.ndarray  # (C,) each cell's points in its row's section slab

    def cells(self) -> np.ndarray:
        return self._weights(self.n)

    def slabs(self) -> np.ndarray:
        return self._weights(self.n_slab)

    def _weights(self, n: np.ndarray) -> np.ndarray:
        count = 0 if self.draw is None else len(self.draw)
        w = np.ones((1 + count, len(n)))
        if count:
            _stratified(self.draw, n, self.stratum, w[1:])
        return w


def weights(moments: list[SegmentMoments], count: int, rng: np.random.Generator) -> list[CellWeights]:
    """Per segment the cells' weights (:class:`CellWeights`) of ``count`` replicates.

    A re-scan moves points within a wall, but how many points each stretch of each wall gets is
    set by the scanner's geometry and hardly varies; unstratified, the cells' weights would make
    the walls' shares of the reference line (spec 14) vary by several per cent and its sigma,
    and every edge depth's, several times too large."""
    out = []
    for mom in moments:
        draw = None
        if count:
            draw = rng.poisson(1.0, (count, len(mom.wall)))
            draw = draw.astype(np.uint8) if draw.max(initial=0) <= np.iinfo(np.uint8).max else draw
        _, stratum = np.unique(mom.wall * len(mom.heights) + mom.row, return_inverse=True)
        out.append(CellWeights(draw, stratum, mom.moments[:, 0], mom.slab[:, 0]))
    return out


def curvature_shift(mom: SegmentMoments, normals: np.ndarray, d: np.ndarray) -> list:
    """How far each wall's fitted plane would move (N entries: None, or (centre (3,), tangent
    t (3,), up w (3,), (a0, a1, a2))) if the wall were plane: the least-squares plane of the
    quadratic part of a quadratic surface fitted through its cells' centroid residuals, shrunk
    by what the residuals' scatter alone would give. Zero for a plane wall however noisy or
    rough (stones average out over the panel); for a bulging wall, the offset (and, where only
    part of it is seen, the tilt) its bulge gives the plane: the plane of a wall that is not
    plane is defined only to within that."""
    out = []
    n_c = mom.moments[:, 0]
    cent = mom.moments[:, 1:4] / np.maximum(n_c, 1)[:, None] + mom.shift
    for j in range(len(d)):
        sel = (mom.wall == j) & (n_c > 0)
        if sel.sum() < NONPLANAR_MIN_CELLS:
            out.append(None)
            continue
        t = np.cross([0.0, 0.0, 1.0], normals[j])
        t /= np.linalg.norm(t)
        up = np.cross(normals[j], t)
        c = cent[sel]
        c0 = c.mean(axis=0)
        u, v = (c - c0) @ t, (c - c0) @ up
        r = c @ normals[j] + d[j]
        basis = np.column_stack([np.ones_like(u), u, v, u * u, u * v, v * v])
        coef, *_ = np.linalg.lstsq(basis, r, rcond=None)
        g = basis[:, 3:] @ coef[3:]
        noise = 3 * np.var(r - basis @ coef) / len(r)
        shrink = np.sqrt(max(1.0 - noise / np.var(g), 0.0)) if np.var(g) > 0 else 0.0
        lin, *_ = np.linalg.lstsq(basis[:, :3], g * shrink, rcond=None)
        out.append((c0, t, up, lin))
    return out


def _bend(normal, d, shape, s: float):
    """The plane (n, d) moved by ``s`` times a curvature shift (see :func:`curvature_shift`)."""
    c0, t, up, (a0, a1, a2) = shape
    n = normal - s * (a1 * t + a2 * up)
    dd = d - s * (a0 - a1 * (c0 @ t) - a2 * (c0 @ up))
    norm = np.linalg.norm(n)
    return n / norm, dd / norm


def _wall_planes(
    mom: SegmentMoments, w: np.ndarray, normals0: np.ndarray, d0: np.ndarray, fitted: np.ndarray, z_mid: float, rng
) -> tuple[np.ndarray, np.ndarray]:
    """The replicates' planes (R, N, 3), (R, N) of one segment: least squares on the weighted
    cell moments for the fitted walls, each moved by a draw of its non-planarity (a bulging
    wall's plane is defined only to within its bulge); the polygon's implied plane (plus a draw
    of a wall's scatter about it) for the imputed ones."""
    m = mom.per_wall(w)
    normals, d, _ = planes_from_moments(m, mom.shift)
    flip = np.einsum("rni,ni->rn", normals, normals0) < 0
    normals = np.where(flip[..., None], -normals, normals)
    d = np.where(flip, -d, d)
    cells = np.stack([(w[:, mom.wall == j] > 0).sum(axis=1) for j in range(len(d0))], axis=1)
    keep0 = ~fitted[None] | (cells < MIN_CELLS)
    keep0[0] = True  # replicate 0 is the estimate
    normals = np.where(keep0[..., None], normals0, normals)
    d = np.where(keep0, d0, d)
    shapes = curvature_shift(mom, normals0, d0)
    for k in np.flatnonzero(fitted):
        if shapes[k] is not None:
            for r in range(1, len(w)):
                normals[r, k], d[r, k] = _bend(normals[r, k], d[r, k], shapes[k], rng.normal())
    if (~fitted).any():
        for r in range(len(w)):
            model = fit_polygon(normals[r], d[r], fitted, z_mid)
            for k in np.flatnonzero(~fitted):
                off = (0.0, 0.0, 0.0) if r == 0 else tuple(rng.normal(0.0, 1.0, 3) * np.array(model.spread))
                normals[r, k], d[r, k] = implied_plane(model, int(k), normals[r], fitted, off)
    return normals, d


def step_scatter(pts: np.ndarray, n0: np.ndarray, d0: float) -> float:
    """The scatter (m) of a transition's per-wall step points about its plane, floored: what
    the replicates move each step point by, and (over sqrt of their count) how well the
    plane's height is known (:mod:`analysis.pipeline.stability`)."""
    res = pts @ n0 + d0
    return max(float(np.sqrt(np.sum(res**2) / max(len(pts) - 3, 1))), STEP_SIGMA_FLOOR_M)


def _transitions(planes: list, steps: list, count: int, rng) -> tuple[list, list]:
    """Per transition the replicates' plane normals (R, 3) and d (R,): fixed for manual bounds
    (no ``steps``), re-fitted to the per-wall step points moved by their scatter for ``auto``."""
    normals, ds = [], []
    for (n0, d0), pts in zip(planes, steps):
        n = np.tile(n0, (1 + count, 1))
        d = np.full(1 + count, float(d0))
        if pts is not None and len(pts) >= 3:
            sig = step_scatter(pts, n0, d0)
            for r in range(1, count + 1):
                q = pts.copy()
                q[:, 2] += rng.normal(0.0, sig, len(q))
                nn, dd, _ = fit_plane(q)
                if nn @ n0 < 0:
                    nn, dd = -nn, -dd
                if n0[2] >= 1.0 - 1e-12:  # a horizontal transition stays horizontal, at the points' mean
                    nn, dd = n0, -float(np.mean(q[:, 2]))
                n[r], d[r] = nn, dd
        normals.append(n)
        ds.append(d)
    return normals, ds


def replicate_batch(
    moments: list[SegmentMoments],
    normals: list,
    d: list,
    fitted: list,
    z_mids: list,
    transitions: list,
    steps: list,
    z_ends: tuple[float, float],
    end_sigma: tuple[float, float],
    count: int,
    rng: np.random.Generator,
) -> tuple[Batch, list]:
    """The estimate and ``count`` bootstrap replicates as one :class:`Batch`, and the cells'
    weights (per segment a :class:`CellWeights`)."""
    w = weights(moments, count, rng)
    seg_n, seg_d = [], []
    for i, mom in enumerate(moments):
        nn, dd = _wall_planes(mom, w[i].cells(), normals[i], d[i], fitted[i], z_mids[i], rng)
        seg_n.append(nn)
        seg_d.append(dd)
    tn, td = _transitions(transitions, steps, count, rng)
    z_min = np.full(1 + count, z_ends[0])
    z_max = np.full(1 + count, z_ends[1])
    z_min[1:] += rng.normal(0.0, end_sigma[0], count)
    z_max[1:] += rng.normal(0.0, end_sigma[1], count)
    return Batch(normals=seg_n, d=seg_d, trans_n=tn, trans_d=td, z_min=z_min, z_max=z_max), w


def spread(values: np.ndarray, wraps: bool = False) -> np.ndarray:
    """The bootstrap standard deviation (...) of replicates (1 + B, ...) (row 0 the estimate;
    azimuths wrapped about it), as 1.4826 times the median absolute deviation: a replicate now
    and then loses a cross-section or a thin wall's only cells, which a plain standard deviation
    would let dominate. NaN where the estimate is NaN or fewer than 2 replicates are finite."""
    est = values[0]
    dev = values[1:] - est
    if wraps:
        dev = (dev + 180.0) % 360.0 - 180.0
    k = np.isfinite(dev).sum(axis=0)
    with warnings.catch_warnings():  # an all-NaN column (a null quantity) gives NaN, as it should
        warnings.simplefilter("ignore", RuntimeWarning)
        centre = np.nanmedian(dev, axis=0) if dev.size else dev
        mad = np.nanmedian(np.abs(dev - centre), axis=0) if dev.size else dev
    return np.where((k >= 2) & np.isfinite(est), MAD_TO_SIGMA * mad, np.nan)


def rice_sd(nu: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Standard deviation of |v| for a 2-D normal vector v of mean length ``nu`` and
    per-component sigma: the Rice distribution's, from its second moment and mean (the mean by
    the standard Laguerre form, evaluated with scipy's exponentially scaled Bessel functions)."""
    from scipy.special import i0e, i1e  # here: scipy's import is 0.15 s of the CLI's start, before it reads

    x = -(nu**2) / (2 * sigma**2)
    half = -x / 2
    lag = (1 - x) * i0e(half) - x * i1e(half)  # L_1/2(x); the scaled Bessels' exp(-half) cancels exp(x/2)
    mean = sigma * np.sqrt(np.pi / 2) * lag
    var = 2 * sigma**2 + nu**2 - mean**2
    return np.sqrt(np.maximum(var, 0.0))


def magnitude_sigmas(axis: dict, count: int) -> dict:
    """Sigmas of the cross-sections figures (spec 5), which are magnitudes near zero: the
    bootstrap spread of a length that the noise makes (the angle between two estimates of one
    axis, the scatter of centroids about their line) is larger than that length's own spread.
    The angle's sigma is the Rice distribution's, from the bootstrap sigma of the two axes'
    difference vector and its noise-corrected length; the RMS's is the chi distribution's,
    RMS / sqrt(4 (K - 2)) for K sections with 2 residual components each."""
    out = {}
    if not count:
        return out
    tilt = axis["sections_tilt"]
    comp = np.array([spread(tilt[:, k]) for k in range(2)])
    sig = float(np.sqrt(np.mean(comp**2))) if np.isfinite(comp).all() else np.nan
    length = float(np.hypot(*tilt[0])) if np.isfinite(tilt[0]).all() else np.nan
    nu = np.sqrt(max(length**2 - 2 * sig**2, 0.0)) if np.isfinite(sig) else np.nan
    out["sections_angle_deg_sigma"] = (
        float(np.degrees(rice_sd(np.array(nu), np.array(sig)))) if np.isfinite(sig) else None
    )
    rms, k = axis["sections_rms_m"][0], int(axis["sections_used"][0])
    out["sections_rms_m_sigma"] = float(rms / np.sqrt(4 * max(k - 2, 1))) if np.isfinite(rms) else None
    return out


def plane_covariance(
    planes: np.ndarray, point: np.ndarray, scatter: np.ndarray, inliers: int, rms: float | None
) -> list | None:
    """The covariance (3, 3) of one wall plane's (tilt along, tilt up (rad), offset at ``point``
    (m)), along and up as :func:`analysis.core.geometry.plane_basis` of the estimate's normal,
    from its replicates ``planes`` (1 + B, 4): each component's sigma is :func:`spread`'s (as the
    report's sigmas), their correlations those of the replicates within COV_OUTLIER sigmas.
    Without replicates, the least-squares plane's own covariance from its ``inliers``, their
    ``scatter`` (3, 3) about ``point`` and the fit's ``rms``: independent points, so smaller
    than the bootstrap's, which includes the wall's departure from a plane. None for a wall
    without a plane of its own."""
    if not np.isfinite(planes[0]).all():
        return None
    n, d = planes[:, :3], planes[:, 3]
    basis = plane_basis(n[0])
    x = np.stack([n @ basis[0], n @ basis[1], n @ point + d], axis=1)
    dev = x[1:] - x[0]
    dev = dev[np.isfinite(dev).all(axis=1)]
    if len(dev) < MIN_COV_REPLICATES:
        return _fit_covariance(basis, scatter, inliers, rms)
    centre = np.median(dev, axis=0)
    sig = np.maximum(MAD_TO_SIGMA * np.median(np.abs(dev - centre), axis=0), SIGMA_FLOOR)
    kept = dev[(np.abs(dev - centre) <= COV_OUTLIER * sig).all(axis=1)]
    corr = np.corrcoef(kept.T) if len(kept) >= MIN_COV_REPLICATES else np.eye(3)
    corr = np.where(np.isfinite(corr), corr, np.eye(3))
    return (corr * np.outer(sig, sig)).tolist()


def _fit_covariance(basis: np.ndarray, scatter: np.ndarray, inliers: int, rms: float | None) -> list | None:
    """sigma_offset^2 = rms^2 / n at the centroid, sigma_tilt^2 = rms^2 / (n var) along each
    in-plane axis (var the points' variance along it), uncorrelated."""
    if not inliers or rms is None or not np.isfinite(scatter).all():
        return None
    var = np.maximum(np.einsum("ai,ij,aj->a", basis, scatter, basis), SIGMA_FLOOR)
    s2 = max(rms, SIGMA_FLOOR) ** 2 / inliers
    return np.diag([s2 / var[0], s2 / var[1], s2]).tolist()
