"""Pre-processing (spec section 2): local origin, voxel subsampling, gross outliers, region of interest.

Georeferenced coordinates (582000, 6061000, ...) lose precision in products and squares, so
a local origin is subtracted first and every later step works in centred coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.cells import bounds, cell_keys, distinct
from analysis.errors import TooFewPointsError
from analysis.io import DEFAULT_MAX_POINTS, CloudMetadata, stream_cloud
from analysis.prepare.voxel import VoxelGrid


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
        return self.points_f0(slice(None) if m <= cap else sample_rows(m, cap, np.random.default_rng(seed)))


SAMPLE_OVERDRAW = 1.5  # rows drawn with replacement per row wanted: at m >= 2 cap, 1.5 cap draws hold >= 1.05 cap
# distinct rows on average (m (1 - exp(-1.5 cap / m))), so one draw nearly always suffices


def sample_rows(m: int, cap: int, rng: np.random.Generator) -> np.ndarray:
    """``cap`` distinct rows of ``m`` (cap < m), uniformly at random, sorted. A choice without
    replacement makes an index array of all m rows (59 MB at 7.4M points, an export's peak
    of memory); here rows drawn with replacement and made distinct are a uniform set of their
    size, of which ``cap`` are chosen, so no array is longer than a few times ``cap``."""
    if m <= 2 * cap:
        return np.sort(rng.choice(m, cap, replace=False))
    rows = distinct(rng.integers(0, m, int(SAMPLE_OVERDRAW * cap)))
    while len(rows) < cap:
        rows = distinct(np.concatenate([rows, rng.integers(0, m, cap)]))
    return np.sort(rng.choice(rows, cap, replace=False))


ARRAY_CHUNK = 1 << 20  # an array is merged into the grid, and kept rows are moved (keep_rows), in blocks of this
# many rows (bounded temporaries)
READ_CHUNK = 1 << 20  # the first block a reader hands the grid (its origin is that block's median), and the blocks
# of the readers that read in points (binary PLY and PCD; E57 hands on a scan at a time); LAS decodes in smaller
# requests and joins its first ones into this block (analysis.io._las.DECODE_POINTS)


def remove_gross_outliers(points: np.ndarray, cell: float = 0.25, min_fraction: float = 0.02) -> np.ndarray:
    """Mask (M,) of points kept: points in coarse cells (edge ``cell`` m) holding fewer than
    ``min_fraction`` of the median occupied-cell count (isolated returns: birds, multipath,
    stray noise) are gross outliers. Surfaces keep their cells dense; isolated points do not.
    Counted with one bincount over the coarse grid (no sort)."""
    lo, hi = bounds(points)
    key, n_keys = cell_keys(points, lo, hi, cell)
    if n_keys <= 50_000_000:
        counts = np.bincount(key, minlength=n_keys)
        occupied = counts[counts > 0]
    else:  # a huge, sparse extent: group by sorting instead
        _, key, counts = np.unique(key, return_inverse=True, return_counts=True)
        occupied = counts
    limit = max(2.0, min_fraction * float(np.median(occupied)))
    return (counts >= limit)[key]  # a bool per cell, then per point: no int64 count per point (8 B/pt)


def keep_rows(points: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``points[keep]`` made in place of ``points`` (which must own its rows; it is spent):
    the kept rows moved forward block by block, the array then shrunk. ``points[keep]``
    holds both arrays and an int64 index of the kept rows at once (sparse-shuffled 25.2M:
    the read's peak, 1004 MiB; 942 in place)."""
    if keep.all():
        return points
    if not points.flags.owndata:  # a view: compacting it would move its base's rows
        return points[keep]
    n = 0
    for s in range(0, len(points), ARRAY_CHUNK):
        rows = points[s : s + ARRAY_CHUNK][keep[s : s + ARRAY_CHUNK]]  # a copy: its source may overlap its target
        points[n : n + len(rows)] = rows
        n += len(rows)
    points.resize((n, *points.shape[1:]), refcheck=False)
    return points


# A file streamed into the voxel grid costs memory by its cells, not its points: the points it
# may hold are bounded only by a cell's int32 count (a 2e9-point LAZ decodes in ~6 min here).
STREAM_MAX_POINTS = 2**31 - 1


def _finish(grid: VoxelGrid, roi, metadata) -> Prepared:
    """The grid's cells less the gross outliers (spec 2)."""
    vox = grid.points()
    n_in = grid.points_in
    if n_in == 0:
        raise TooFewPointsError(
            "no point lies inside roi; check its centre, radius and heights against the cloud's own coordinates."
        )
    keep = remove_gross_outliers(vox) if len(vox) else np.zeros(0, dtype=bool)
    after_voxel = len(vox)
    kept = keep_rows(vox, keep)
    return Prepared(
        points=np.ascontiguousarray(kept),
        origin=grid.origin,
        input_count=n_in,
        after_voxel=after_voxel,
        outliers_removed=int(after_voxel - len(kept)),
        voxel_size=grid.size,
        roi=roi,
        metadata=metadata,
    )


def prepare(points: np.ndarray, voxel_size: float, roi=None, metadata: CloudMetadata | None = None) -> Prepared:
    """Spec 2 on an array: ``points`` (N, 3) F0, finite; ``roi`` (analysis.params.Roi) keeps
    the points inside it. The origin is the grid's rule (:func:`analysis.prepare.voxel.block_origin`)
    on the first block, as for a file read in blocks of the same size."""
    grid = VoxelGrid(voxel_size, roi=roi)
    grid.begin(len(points))
    for s in range(0, len(points), ARRAY_CHUNK):
        grid.add_xyz(points[s : s + ARRAY_CHUNK])
    return _finish(grid, roi, metadata)


def prepare_file(
    path, voxel_size: float, roi=None, *, max_points: int | None = None, chunk_points: int = READ_CHUNK
) -> Prepared:
    """Spec 2 while reading ``path``: each decoded block is cropped to ``roi`` and merged into
    the voxel grid at once (:mod:`analysis.prepare.voxel`), so the memory is the grid's, not the
    file's. The origin: :func:`analysis.prepare.voxel.block_origin` of the first block. ``max_points``
    (None: :data:`STREAM_MAX_POINTS` with a voxel grid, else the readers' default, since every
    point is then kept) refuses a larger file before it is read."""
    if max_points is None:
        max_points = STREAM_MAX_POINTS if voxel_size > 0 else DEFAULT_MAX_POINTS
    grid = VoxelGrid(voxel_size, roi=roi)
    meta = stream_cloud(path, grid, chunk_points=chunk_points, max_points=max_points)
    return _finish(grid, roi, meta)
