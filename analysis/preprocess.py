"""Pre-processing (spec section 2): local origin, voxel subsampling, gross outliers, region of interest.

Georeferenced coordinates (582000, 6061000, ...) lose precision in products and squares, so
a local origin is subtracted first and every later step works in centred coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.errors import TooFewPointsError
from analysis.readers import DEFAULT_MAX_POINTS, CloudMetadata, stream_cloud
from analysis.voxel import VoxelGrid


@dataclass(frozen=True)
class Prepared:
    """The cloud after spec section 2: centred points (M, 3) float32 (metres, F0 minus
    ``origin``), the points read (``input_count``, inside the roi), the cells of the voxel
    grid and the gross outliers removed among them; what they were made with (voxel size,
    roi) and the reader's metadata (None for an array)."""

    points: np.ndarray
    origin: np.ndarray
    input_count: int
    after_voxel: int
    outliers_removed: int
    voxel_size: float = 0.0
    roi: object = None
    metadata: CloudMetadata | None = None

    def points_f0(self, idx=slice(None)) -> np.ndarray:
        """The points (or those at ``idx``) in F0, float64."""
        return self.points[idx].astype(np.float64) + self.origin

    def sample_f0(self, cap: int, seed: int) -> np.ndarray:
        """At most ``cap`` of the points, in F0 (float64), a seeded subsample in their order:
        what the exports draw (the USD point cloud, the datasheet's figures)."""
        m = len(self.points)
        return self.points_f0(slice(None) if m <= cap else np.sort(np.random.default_rng(seed).choice(m, cap, replace=False)))


CHUNK = 1 << 16
READ_CHUNK = 1 << 20  # points per decoded block: a LAS record buffer of 2^20 x 34 B = 36 MB, ~20 LAZ chunks decoded
# in parallel (2^21 decoded no faster on 2 cores and held 36 MB more)


def _columns(points: np.ndarray):
    """Row chunks of (N, 3) points as contiguous (3, C) copies: reductions and arithmetic on
    contiguous rows vectorise; on the strided columns of (N, 3) they are ~5x slower."""
    for s in range(0, len(points), CHUNK):
        yield s, np.ascontiguousarray(points[s : s + CHUNK].T)


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min (3,), max (3,)) of (N, 3) points."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for _, c in _columns(points):
        np.minimum(lo, c.min(axis=1), out=lo)
        np.maximum(hi, c.max(axis=1), out=hi)
    return lo, hi


def _cell_keys(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, size: float) -> tuple[np.ndarray, int]:
    """One int64 cell key per point and the number of possible keys, computed in row chunks
    (no full-size temporaries)."""
    inv = 1.0 / size
    dims = np.floor((hi - lo) * inv).astype(np.int64) + 1
    if np.prod(dims.astype(np.float64)) >= 2.0**62:
        raise TooFewPointsError("the cloud is too large for this voxel size; raise voxel_size.")
    key = np.empty(len(points), dtype=np.int64)
    top = (dims - 1)[:, None]
    for s, c in _columns(points):
        c -= lo[:, None]
        c *= inv
        ijk = c.astype(np.int64)  # truncation = floor (all >= 0)
        np.minimum(ijk, top, out=ijk)
        key[s : s + c.shape[1]] = (ijk[2] * dims[1] + ijk[1]) * dims[0] + ijk[0]
    return key, int(np.prod(dims))


def _sorted_groups(key: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Stable order of ``key`` and the start of each run of equal keys.

    When key and point index fit together in 63 bits they are packed into one integer and
    sorted by value (several times faster than an argsort, and stable by construction)."""
    n = len(key)
    idx_bits = max(int(n - 1).bit_length(), 1)
    key_bits = max(int(n_keys - 1).bit_length(), 1)
    if idx_bits + key_bits <= 63:
        packed = key << idx_bits
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        order = packed & ((1 << idx_bits) - 1)
        packed >>= idx_bits
        sk = packed
    else:
        order = np.argsort(key, kind="stable")
        sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    return order, starts


def remove_gross_outliers(points: np.ndarray, cell: float = 0.25, min_fraction: float = 0.02) -> np.ndarray:
    """Mask (M,) of points kept: points in coarse cells (edge ``cell`` m) holding fewer than
    ``min_fraction`` of the median occupied-cell count (isolated returns: birds, multipath,
    stray noise) are gross outliers. Surfaces keep their cells dense; isolated points do not.
    Counted with one bincount over the coarse grid (no sort)."""
    lo, hi = bounds(points)
    key, n_keys = _cell_keys(points, lo, hi, cell)
    if n_keys <= 50_000_000:
        counts = np.bincount(key, minlength=n_keys)
        per_point = counts[key]
        occupied = counts[counts > 0]
    else:  # a huge, sparse extent: group by sorting instead
        uniq, inv, occupied = np.unique(key, return_inverse=True, return_counts=True)
        per_point = occupied[inv]
    limit = max(2.0, min_fraction * float(np.median(occupied)))
    return per_point >= limit


# A file streamed into the voxel grid costs memory by its cells, not its points: the points it
# may hold are bounded only by a cell's int32 count (a 2e9-point LAZ decodes in ~6 min here).
STREAM_MAX_POINTS = 2**31 - 1
ARRAY_CHUNK = 1 << 20  # an array is merged into the grid in blocks of this many rows (bounded temporaries)


def _finish(grid: VoxelGrid, roi, metadata) -> Prepared:
    """The grid's cells less the gross outliers (spec 2)."""
    vox = grid.points()
    n_in = grid.points_in
    if n_in == 0:
        raise TooFewPointsError("no point lies inside roi; check its centre, radius and heights against the cloud's "
                                "own coordinates.")
    keep = remove_gross_outliers(vox) if len(vox) else np.zeros(0, dtype=bool)
    kept = vox[keep] if not keep.all() else vox
    return Prepared(points=np.ascontiguousarray(kept), origin=grid.origin, input_count=n_in, after_voxel=len(vox),
                    outliers_removed=int(len(vox) - len(kept)), voxel_size=grid.size, roi=roi, metadata=metadata)


def prepare(points: np.ndarray, voxel_size: float, roi=None, metadata: CloudMetadata | None = None) -> Prepared:
    """Spec 2 on an array: ``points`` (N, 3) F0, finite; ``roi`` (analysis.params.Roi) keeps
    the points inside it. The origin is the grid's rule (:func:`analysis.voxel.block_origin`)
    on the first block, as for a file read in blocks of the same size."""
    grid = VoxelGrid(voxel_size, roi=roi)
    grid.begin(len(points))
    for s in range(0, len(points), ARRAY_CHUNK):
        grid.add_xyz(points[s : s + ARRAY_CHUNK])
    return _finish(grid, roi, metadata)


def prepare_file(path, voxel_size: float, roi=None, *, max_points: int | None = None,
                 chunk_points: int = READ_CHUNK) -> Prepared:
    """Spec 2 while reading ``path``: each decoded block is cropped to ``roi`` and merged into
    the voxel grid at once (:mod:`analysis.voxel`), so the memory is the grid's, not the
    file's. The origin: :func:`analysis.voxel.block_origin` of the first block. ``max_points``
    (None: :data:`STREAM_MAX_POINTS` with a voxel grid, else the readers' default, since every
    point is then kept) refuses a larger file before it is read."""
    if max_points is None:
        max_points = STREAM_MAX_POINTS if voxel_size > 0 else DEFAULT_MAX_POINTS
    grid = VoxelGrid(voxel_size, roi=roi)
    meta = stream_cloud(path, grid, chunk_points=chunk_points, max_points=max_points)
    return _finish(grid, roi, meta)
