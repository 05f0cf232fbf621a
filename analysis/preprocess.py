"""Pre-processing (spec section 2): local origin, voxel subsampling, gross outliers, height crop.

Georeferenced coordinates (582000, 6061000, ...) lose precision in products and squares, so
a local origin is subtracted first and every later step works in centred coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import TooFewPointsError


@dataclass(frozen=True)
class Prepared:
    """Centred points (M, 3) float64 (metres, F0 minus ``origin``) and what was removed."""

    points: np.ndarray
    origin: np.ndarray
    input_count: int
    after_voxel: int
    outliers_removed: int


def local_origin(points: np.ndarray) -> np.ndarray:
    """Whole-metre centre of the bounding box: exact in float64, so adding it back is lossless,
    and a shift of the cloud by whole metres shifts the origin by the same amount."""
    lo = points.min(axis=0)
    hi = points.max(axis=0)
    return np.floor((lo + hi) / 2.0)


def voxel_centroids(points: np.ndarray, size: float) -> np.ndarray:
    """One point per occupied cubic cell of edge ``size`` (m): the centroid of its points.

    Cells are keyed by one int64 per point and grouped with a single sort; the centroids are
    bincount sums. Output order is by cell key (deterministic)."""
    if size <= 0 or len(points) == 0:
        return points
    lo = points.min(axis=0)
    ijk = np.floor((points - lo) / size).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    if np.prod(dims.astype(np.float64)) >= 2.0**62:
        raise TooFewPointsError("the cloud is too large for this voxel size; raise voxel_size.")
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    del ijk
    order = np.argsort(key, kind="stable")
    sk = key[order]
    del key
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    del sk
    counts = np.diff(np.r_[starts, len(order)]).astype(np.float64)
    out = np.empty((len(starts), 3))
    for a in range(3):
        col = points[order, a] - lo[a]
        out[:, a] = np.add.reduceat(col, starts) / counts + lo[a]
    return out


def remove_gross_outliers(points: np.ndarray, cell: float = 0.25, min_fraction: float = 0.02) -> np.ndarray:
    """Mask (M,) of points kept: points in coarse cells (edge ``cell`` m) holding fewer than
    ``min_fraction`` of the median occupied-cell count (isolated returns: birds, multipath,
    stray noise) are gross outliers. Surfaces keep their cells dense; isolated points do not."""
    lo = points.min(axis=0)
    ijk = np.floor((points - lo) / cell).astype(np.int64)
    dims = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    del ijk
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    limit = max(2.0, min_fraction * float(np.median(counts)))
    return counts[inv] >= limit


def prepare(points: np.ndarray, voxel_size: float) -> Prepared:
    """Centre, voxel-subsample and remove gross outliers. ``points`` (N, 3) F0, finite."""
    n_in = len(points)
    origin = local_origin(points)
    centred = points - origin
    vox = voxel_centroids(centred, voxel_size)
    del centred
    keep = remove_gross_outliers(vox)
    kept = vox[keep] if not keep.all() else vox
    return Prepared(points=np.ascontiguousarray(kept), origin=origin, input_count=n_in,
                    after_voxel=len(vox), outliers_removed=int(len(vox) - len(kept)))
