"""Edges, axes and the axis topology of a batch of plane sets (spec sections 4, 5, 7), and
the frame every replicate shares.

Every function takes a leading replicate axis R: replicate 0 is the estimate, the others
the uncertainty step's replicates (spec 19). The one-tower versions of the same formulas are
:mod:`analysis.reference`, which the tests compare with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import line_at_z, polygon_centroids, unit

MIN_SLAB_POINTS = 8  # a cross-section needs this many points on every wall (spec 5)


@dataclass(frozen=True)
class Frame:
    """What the estimate fixes for every replicate: per segment the section heights (K,), the
    height its edges' points are taken at, the walls fitted from their points (N,) bool and
    the polygon index of each azimuth-order wall (N,) (the cardinal numbering, spec 10); the
    cardinal shift, the reference prism (radius, side a, apothem h) and the slab thickness."""

    n_sides: int
    heights: list
    z_edges: list
    fitted: list
    numbering: list
    shift: int
    radius: float
    a: float
    h: float
    thickness: float


@dataclass
class Batch:
    """R plane sets of one tower: per segment normals (R, N, 3) and d (R, N) (azimuth order,
    centred frame); per transition plane normal (R, 3) and d (R,); the tower's ends (R,)."""

    normals: list
    d: list
    trans_n: list
    trans_d: list
    z_min: np.ndarray
    z_max: np.ndarray


def edge_lines(normals: np.ndarray, d: np.ndarray, z_ref: float):
    """Edges (j, j+1) of plane sets (R, N, 3), (R, N): points at ``z_ref`` and unit upward
    directions, both (R, N, 3) (spec 4)."""
    nj, nk = normals, np.roll(normals, -1, axis=-2)
    dj, dk = d, np.roll(d, -1, axis=-1)
    v = unit(np.cross(nj, nk))
    v = np.where(v[..., 2:3] < 0, -v, v)
    a = np.stack([nj[..., :2], nk[..., :2]], axis=-2)
    b = np.stack([-dj - nj[..., 2] * z_ref, -dk - nk[..., 2] * z_ref], axis=-1)
    xy = np.linalg.solve(a, b[..., None])[..., 0]
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), z_ref)], axis=-1), v


def fit_lines(points: np.ndarray, weights: np.ndarray | None = None):
    """PCA lines of point sets (R, K, 3), each point weighted (R, K) (None: 1): mean points
    (R, 3), unit directions with V_z > 0 (R, 3), and the weighted RMS of the orthogonal
    distances (R,)."""
    w = np.ones(points.shape[:2]) if weights is None else weights
    sw = np.maximum(w.sum(axis=1), 1e-300)
    c = np.einsum("rk,rki->ri", w, points) / sw[:, None]
    q = points - c[:, None]
    cov = np.einsum("rk,rki,rkj->rij", w, q, q) / sw[:, None, None]
    _, vec = np.linalg.eigh(cov)
    d = vec[..., -1]
    d = np.where(d[:, 2:3] < 0, -d, d)
    along = np.einsum("rki,ri->rk", q, d)
    perp = q - along[..., None] * d[:, None]  # explicitly: |q|^2 - along^2 cancels to rounding noise
    perp2 = np.einsum("rki,rki->rk", perp, perp)
    return c, d, np.sqrt(np.maximum(np.einsum("rk,rk->r", w, perp2) / sw, 0.0))


def planes_axis(p: np.ndarray, v: np.ndarray, heights: np.ndarray):
    """Axes from edges (R, N, 3) (Eq. 4-5): section centroids at K heights, then PCA."""
    w = line_at_z(p[:, None], v[:, None], heights[None, :, None])
    c2, _ = polygon_centroids(w[..., :2])
    pts = np.concatenate([c2, np.broadcast_to(heights[None, :, None], (*c2.shape[:2], 1))], axis=-1)
    return fit_lines(pts)


def sections_axis(slab: np.ndarray, heights: np.ndarray, shift: np.ndarray):
    """Cross-sections axes (spec 5, Eq. 6) from slab moments (R, K, N, 6) of points minus
    ``shift``: per section and wall an orthogonal line, neighbours intersected, polygon
    centroids, PCA over the sections where every wall has MIN_SLAB_POINTS. Returns (point,
    direction, rms, sections used (R,)); rows of replicates with fewer than 3 sections are NaN."""
    n = slab[..., 0]
    safe = np.maximum(n, 1e-300)
    mx, my = slab[..., 1] / safe, slab[..., 2] / safe
    cxx = slab[..., 3] / safe - mx * mx
    cxy = slab[..., 4] / safe - mx * my
    cyy = slab[..., 5] / safe - my * my
    ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    nrm = np.stack([-np.sin(ang), np.cos(ang)], axis=-1)
    m = np.stack([mx, my], axis=-1)
    n2, m2 = np.roll(nrm, -1, axis=-2), np.roll(m, -1, axis=-2)
    a = np.stack([nrm, n2], axis=-2)
    b = np.stack([(nrm * m).sum(-1), (n2 * m2).sum(-1)], axis=-1)
    det = np.linalg.det(a)
    good = (n >= MIN_SLAB_POINTS).all(axis=-1) & (np.abs(det) > 1e-9).all(axis=-1)
    a = np.where(good[..., None, None, None], a, np.eye(2))
    verts = np.linalg.solve(a, b[..., None])[..., 0] + shift[:2]
    c2, _ = polygon_centroids(verts)
    c2 = np.where(good[..., None], c2, 0.0)
    pts = np.concatenate([c2, np.broadcast_to(heights[None, :, None], (*c2.shape[:2], 1))], axis=-1)
    point, direction, rms = fit_lines(pts, good.astype(float))
    used = good.sum(axis=1)
    few = used < 3
    return (
        np.where(few[:, None], np.nan, point),
        np.where(few[:, None], np.nan, direction),
        np.where(few, np.nan, rms),
        used,
    )


def line_plane(p, v, n, d):
    """Intersections (R, 3) of lines (R, 3) with planes n (R, 3), d (R,) (Eq. 10)."""
    t = -(np.einsum("ri,ri->r", n, p) + d) / np.einsum("ri,ri->r", n, v)
    return p + t[:, None] * v


@dataclass
class Geometry:
    """Edges, axes and topology of a batch (spec 4, 5, 7): per segment edge points and
    directions (R, N, 3), axis point/direction (R, 3) and RMS (R,); bot/top/po (R, S, 3),
    t (R, S-1, 3), heights H (R, S+1)."""

    p: list
    v: list
    axis_point: list
    axis_dir: list
    axis_rms: list
    bot: np.ndarray
    top: np.ndarray
    po: np.ndarray
    t: np.ndarray
    heights: np.ndarray


def geometry(batch: Batch, frame: Frame) -> Geometry:
    """Edges, the planes-method axes and the axis topology of every replicate."""
    s_count = len(batch.normals)
    p, v, ap, ad, ar = [], [], [], [], []
    for i in range(s_count):
        pi, vi = edge_lines(batch.normals[i], batch.d[i], frame.z_edges[i])
        c, dirs, rms = planes_axis(pi, vi, frame.heights[i])
        p.append(pi), v.append(vi), ap.append(c), ad.append(dirs), ar.append(rms)
    r = len(batch.z_min)
    bot, top = np.empty((r, s_count, 3)), np.empty((r, s_count, 3))
    bot[:, 0] = line_at_z(ap[0], ad[0], batch.z_min)  # P'_min (Eq. 7)
    top[:, -1] = line_at_z(ap[-1], ad[-1], batch.z_max)  # P'_max (Eq. 8)
    for i in range(s_count - 1):
        top[:, i] = line_plane(ap[i], ad[i], batch.trans_n[i], batch.trans_d[i])  # Pb_i (Eq. 10)
        bot[:, i + 1] = line_plane(ap[i + 1], ad[i + 1], batch.trans_n[i], batch.trans_d[i])
    heights = np.concatenate([np.zeros((r, 1)), np.cumsum(np.linalg.norm(top - bot, axis=2), axis=1)], axis=1)
    return Geometry(
        p=p,
        v=v,
        axis_point=ap,
        axis_dir=ad,
        axis_rms=ar,
        bot=bot,
        top=top,
        po=(bot + top) / 2,
        t=bot[:, 1:] - top[:, :-1],
        heights=heights,
    )


MIN_SECTIONS = 10


def section_heights(z_lo: float, z_hi: float, spacing: float) -> np.ndarray:
    """Heights z_k inside [z_lo, z_hi], ``spacing`` apart, at least MIN_SECTIONS of them,
    centred in the segment."""
    k = max(MIN_SECTIONS, int(np.floor((z_hi - z_lo) / spacing)))
    step = (z_hi - z_lo) / k
    return z_lo + (np.arange(k) + 0.5) * step
