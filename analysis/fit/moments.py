"""The moments of every wall's inliers, cell by cell (spec sections 3, 5, 13, 14, 19).

After the partition by the actual edges (spec 8), a wall's inliers are the points the
partition gives it that lie within the threshold of its plane, whose surface patch faces like
the wall, away from its ends. Every later number is a function of these points' first and
second moments: the wall planes' least squares (section 3); the PCSE fits (section 13: the
same plane seen in the wall's PCSE frame, which is a rigid map of it); the reference line
(section 14); the cross-sections axis (section 5, from the moments of each section's slab).
Kept per cell of the wall (CELL_M along its width, one section row along its height), they let
the uncertainty step resample the cells (a block bootstrap, spec 19) at the cost of a matrix
product instead of a new pass over the points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CELL_M = 0.25  # a cell's width along its wall: the coverage grid of spec 20
MOMENT_KEYS = ("n", "x", "y", "z", "xx", "xy", "xz", "yy", "yz", "zz")
SLAB_KEYS = ("n", "x", "y", "xx", "xy", "yy")
_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class SegmentMoments:
    """Cell moments of one segment's inliers, of the points minus ``shift`` (3,) (precision).

    wall (C,) azimuth-order wall of each cell, row (C,) its section row; moments (C, 10) the
    count, sums and second-moment sums (MOMENT_KEYS); slab (C, 6) those (SLAB_KEYS, x and y) of
    the cell's points inside its row's section slab (|z - z_k| <= thickness / 2)."""

    shift: np.ndarray
    wall: np.ndarray
    row: np.ndarray
    moments: np.ndarray
    slab: np.ndarray
    n_sides: int
    heights: np.ndarray

    def per_wall(self, weights: np.ndarray | None = None) -> np.ndarray:
        """Moments (R, N, 10) of every wall, the cells weighted by ``weights`` (R, C) (None: 1)."""
        w = np.ones((1, len(self.wall))) if weights is None else weights
        out = np.zeros((len(w), self.n_sides, len(MOMENT_KEYS)))
        for j in range(self.n_sides):
            sel = self.wall == j
            if sel.any():
                out[:, j] = w[:, sel] @ self.moments[sel]
        return out

    def per_slab(self, weights: np.ndarray | None = None) -> np.ndarray:
        """Slab moments (R, K, N, 6) of every section k and wall, cells weighted."""
        w = np.ones((1, len(self.wall))) if weights is None else weights
        k_n = len(self.heights)
        out = np.zeros((len(w), k_n, self.n_sides, len(SLAB_KEYS)))
        group = self.row * self.n_sides + self.wall
        for g in np.unique(group):
            sel = group == g
            out[:, g // self.n_sides, g % self.n_sides] = w[:, sel] @ self.slab[sel]
        return out


def _row_of(z: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Section row (M,) of each height: the nearest section height's index (rows are centred
    on the section heights, which are evenly spaced)."""
    if len(heights) == 1:
        return np.zeros(len(z), dtype=np.int64)
    step = heights[1] - heights[0]
    return np.clip(np.rint((z - heights[0]) / step), 0, len(heights) - 1).astype(np.int64)


def segment_moments(
    points: np.ndarray, labels: np.ndarray, normals: np.ndarray, heights: np.ndarray, thickness: float
) -> SegmentMoments:
    """Cell moments of a segment's inliers: ``points`` (M, 3) centred, ``labels`` (M,) the
    azimuth-order wall of each inlier (-1: not an inlier), ``normals`` (N, 3) the walls' unit
    normals (for the cells' width direction), ``heights`` (K,) the section heights."""
    n_sides = len(normals)
    has = labels >= 0
    q = points[has]
    lab = labels[has].astype(np.int64)
    shift = q.mean(axis=0) if len(q) else np.zeros(3)
    q = q - shift
    t = np.cross([0.0, 0.0, 1.0], normals)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    u = np.einsum("ij,ij->i", q, t[lab])
    col = np.floor((u - u.min()) / CELL_M).astype(np.int64) if len(u) else u.astype(np.int64)
    row = _row_of(q[:, 2] + shift[2], heights)
    key = (lab * len(heights) + row) * (int(col.max()) + 1 if len(col) else 1) + col
    cells, inv = np.unique(key, return_inverse=True)
    n_c = len(cells)
    mom = np.empty((n_c, len(MOMENT_KEYS)))
    mom[:, 0] = np.bincount(inv, minlength=n_c)
    for a in range(3):
        mom[:, 1 + a] = np.bincount(inv, q[:, a], minlength=n_c)
    for k, (a, b) in enumerate(_PAIRS):
        mom[:, 4 + k] = np.bincount(inv, q[:, a] * q[:, b], minlength=n_c)
    in_slab = np.abs(q[:, 2] + shift[2] - heights[row]) <= thickness / 2
    slab = np.zeros((n_c, len(SLAB_KEYS)))
    si, sq = inv[in_slab], q[in_slab]
    slab[:, 0] = np.bincount(si, minlength=n_c)
    for k, col_vals in enumerate((sq[:, 0], sq[:, 1], sq[:, 0] ** 2, sq[:, 0] * sq[:, 1], sq[:, 1] ** 2)):
        slab[:, 1 + k] = np.bincount(si, col_vals, minlength=n_c)
    first = np.zeros(n_c, dtype=np.int64)
    first[inv[::-1]] = np.arange(len(inv))[::-1]  # a point of each cell, for its wall and row
    return SegmentMoments(
        shift=shift,
        wall=lab[first],
        row=row[first],
        moments=mom,
        slab=slab,
        n_sides=n_sides,
        heights=np.asarray(heights, dtype=float),
    )


def planes_from_moments(m: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares (PCA) planes of moments (..., 10) of points minus ``shift`` (3,): unit
    normals (..., 3) (sign arbitrary), offsets d (...,) with n.p + d = 0 in the centred frame,
    and the RMS (...,) of the orthogonal distances (the smallest eigenvalue's square root)."""
    n = np.maximum(m[..., 0], 1e-300)
    c = m[..., 1:4] / n[..., None]
    cov = np.empty((*m.shape[:-1], 3, 3))
    for k, (a, b) in enumerate(_PAIRS):
        cov[..., a, b] = cov[..., b, a] = m[..., 4 + k] / n - c[..., a] * c[..., b]
    w, v = np.linalg.eigh(cov)
    normal = v[..., :, 0]
    d = -np.einsum("...i,...i->...", normal, c + shift)
    return normal, d, np.sqrt(np.maximum(w[..., 0], 0.0))


def second_moments(m: np.ndarray) -> np.ndarray:
    """The second-moment sums (..., 3, 3) of moments (..., 10)."""
    out = np.empty((*m.shape[:-1], 3, 3))
    for k, (a, b) in enumerate(_PAIRS):
        out[..., a, b] = out[..., b, a] = m[..., 4 + k]
    return out
