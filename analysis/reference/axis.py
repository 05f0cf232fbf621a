"""Segment axis (spec section 5): the planes method (Eq. 4-5, primary) and the
cross-sections method (Eq. 6, for comparison)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import fit_line, polygon_at, polygon_centroids
from analysis.derive.geometry import MIN_SLAB_POINTS


@dataclass(frozen=True)
class AxisLine:
    """PCA line of section centroids: point (3,), direction (3,) unit with V_z > 0, RMS (m)
    of the centroids' orthogonal distances, and how many sections were used / skipped."""

    point: np.ndarray
    direction: np.ndarray
    rms_m: float
    used: int
    skipped: int = 0


def planes_axis(p: np.ndarray, v: np.ndarray, heights: np.ndarray) -> AxisLine:
    """Axis from the edges: polygon area centroids at each height (Eq. 5), then PCA."""
    w = polygon_at(p, v, heights)
    c2, _ = polygon_centroids(w[..., :2])
    c = np.column_stack([c2, heights])
    point, direction, rms = fit_line(c)
    return AxisLine(point, direction, rms, used=len(heights))


def sections_axis(
    points: np.ndarray, labels: np.ndarray, n_sides: int, heights: np.ndarray, thickness: float
) -> AxisLine | None:
    """Axis from cross-sections: per slab |z - z_k| <= thickness/2 and wall, an orthogonal
    2-D line fit of the wall's inlier points; neighbouring lines intersect in the vertices.

    points (M, 3) centred, labels (M,) wall index or -1. Returns None when fewer than 3
    sections have every wall with MIN_SLAB_POINTS points."""
    k_n = len(heights)
    step = heights[1] - heights[0] if k_n > 1 else thickness
    k = np.rint((points[:, 2] - heights[0]) / step).astype(np.int64)
    ok = (labels >= 0) & (k >= 0) & (k < k_n)
    ok[ok] &= np.abs(points[ok, 2] - heights[k[ok]]) <= thickness / 2
    g = k[ok] * n_sides + labels[ok]
    xy = points[ok, :2]
    n_g = k_n * n_sides
    cnt = np.bincount(g, minlength=n_g).astype(float)
    safe = np.maximum(cnt, 1)
    mx = np.bincount(g, xy[:, 0], minlength=n_g) / safe
    my = np.bincount(g, xy[:, 1], minlength=n_g) / safe
    dx, dy = xy[:, 0] - mx[g], xy[:, 1] - my[g]
    sxx = np.bincount(g, dx * dx, minlength=n_g)
    syy = np.bincount(g, dy * dy, minlength=n_g)
    sxy = np.bincount(g, dx * dy, minlength=n_g)
    # orthogonal (total least squares) line: direction of the largest spread
    ang = 0.5 * np.arctan2(2 * sxy, sxx - syy)
    nrm = np.stack([-np.sin(ang), np.cos(ang)], axis=-1).reshape(k_n, n_sides, 2)
    m = np.stack([mx, my], axis=-1).reshape(k_n, n_sides, 2)
    good = (cnt.reshape(k_n, n_sides) >= MIN_SLAB_POINTS).all(axis=1)
    if good.sum() < 3:
        return None
    nrm, m, h = nrm[good], m[good], heights[good]
    n2, m2 = np.roll(nrm, -1, axis=1), np.roll(m, -1, axis=1)
    a = np.stack([nrm, n2], axis=-2)  # (K, N, 2, 2)
    b = np.stack([(nrm * m).sum(-1), (n2 * m2).sum(-1)], axis=-1)
    det = np.linalg.det(a)
    fine = (np.abs(det) > 1e-9).all(axis=1)
    if fine.sum() < 3:
        return None
    verts = np.linalg.solve(a[fine], b[fine][..., None])[..., 0]
    c2, area = polygon_centroids(verts)
    c = np.column_stack([c2, h[fine]])
    point, direction, rms = fit_line(c)
    return AxisLine(point, direction, rms, used=int(fine.sum()), skipped=int(k_n - fine.sum()))
