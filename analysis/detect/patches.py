"""Local surface patches (spec 2, 20): the cloud cut into cubic cells, each cell's points a
PCA plane. A patch that is plane (thin against its width) and near vertical is wall-like;
vegetation (not plane), the ground and roofs (not vertical) are not. The tower is found on
them (:mod:`analysis.detect.tower`), and the wall inliers' surface rule reads them
(:class:`Patches`)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from analysis.core import jit as _jit
from analysis.core.cells import bounds, cell_keys, sorted_groups

CELL_M = 0.25  # patch size: small against a wall (>= 1 m wide), large against TLS/ALS spacing (1-5 cm)
CELL_M_SPARSE = 0.5  # for sparse clouds (ALS walls: 50-200 pts/m^2), so that a patch holds enough points
SPARSE_MEDIAN_POINTS = 12  # below this median count of wall points per small cell, use the larger cells
MIN_CELL_POINTS = 5  # a plane needs a few points more than three to say it is plane
MAX_FLATNESS = 0.12  # smallest / middle PCA eigenvalue of a plane patch (2 cm ALS noise on 0.25 m: ~0.08)
MAX_WALL_TILT = np.sin(np.radians(35.0))  # |n_z| of a wall-like patch (tapers of historic towers: < 5 deg)


ROW_INDEX_MAX = 1 << 22  # entries of a grid's row index at most (16 MB): a larger grid shares an entry among rows


def row_index(keys: np.ndarray, dims) -> tuple[np.ndarray, int]:
    """(starts, group): where each group of ``group`` rows of cells along x (one row per (z, y)
    index, the keys' sort order) begins in the sorted ``keys``, so that a point's cell is
    searched among its rows' few keys: a binary search of all 32,872 patch keys of a shuffled
    10M export was half the final pass (1.1 of 2.1 s on one core). One row a group (4 bytes a
    row: 45 kB for a 30 m tower at 0.25 m) up to ROW_INDEX_MAX entries; a grid of more rows (a
    scene kilometres wide) groups them, so the index stays within 16 MB."""
    rows = int(dims[1]) * int(dims[2])
    group = -(-rows // ROW_INDEX_MAX)
    entries = -(-rows // group)
    at = np.arange(entries + 1, dtype=np.int64) * (group * int(dims[0]))
    return np.searchsorted(keys, at).astype(np.int32 if len(keys) < 2**31 else np.int64), group


@_jit.inline
def cell_index(x, y, z, lo, size, dims, keys, index):
    """Index into the sorted ``keys`` of the point's cubic cell (corner ``lo``, edge ``size``,
    ``dims`` cells, ``index`` = :func:`row_index`), -1 for a cell not among them (or a
    coordinate that is not finite: the float cell is checked before it is made an integer)."""
    starts, group = index
    fi, fj, fk = np.floor((x - lo[0]) / size), np.floor((y - lo[1]) / size), np.floor((z - lo[2]) / size)
    if not (0 <= fi < dims[0] and 0 <= fj < dims[1] and 0 <= fk < dims[2]):
        return -1
    row = np.int64(fk) * dims[1] + np.int64(fj)
    key = row * dims[0] + np.int64(fi)
    e = row // group
    a, b = np.int64(starts[e]), np.int64(starts[e + 1])
    end = b
    while a < b:  # the first key >= key
        m = (a + b) >> 1
        if keys[m] < key:
            a = m + 1
        else:
            b = m
    if a >= end or keys[a] != key:
        return -1
    return a


@_jit.jit
def _lookup(pts, start, stop, lo, size, dims, keys, index, out):
    for n in range(start, stop):
        out[n] = cell_index(
            np.float64(pts[n, 0]), np.float64(pts[n, 1]), np.float64(pts[n, 2]), lo, size, dims, keys, index
        )


class _Grid:
    """The lookup of a cubic grid's occupied cells (``lo``, ``size``, ``dims``, sorted ``keys``)."""

    @cached_property
    def row_index(self) -> tuple[np.ndarray, int]:
        return row_index(self.keys, self.dims)

    def grid(self) -> tuple:
        """The grid as :func:`cell_index` takes it: (lo, size, dims, keys, row index)."""
        lo, dims = np.asarray(self.lo, dtype=float), np.asarray(self.dims, dtype=np.int64)
        return lo, float(self.size), dims, np.ascontiguousarray(self.keys, dtype=np.int64), self.row_index

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Cell index (M,) of each point, -1 for a point in a cell that held no point here."""
        pts = np.ascontiguousarray(points, dtype=np.float64)  # the compiled lookup's one signature
        out = np.empty(len(pts), dtype=np.int64)
        table = self.grid()
        _jit.run(lambda a, b: _lookup(pts, a, b, *table, out), _jit.ranges(len(pts)))
        return out


@dataclass(frozen=True)
class Cells(_Grid):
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
        return (
            (self.count >= MIN_CELL_POINTS)
            & (self.flatness < MAX_FLATNESS)
            & (np.abs(self.normal[:, 2]) < MAX_WALL_TILT)
        )


@dataclass(frozen=True)
class Patches(_Grid):
    """The surface patches as the wall inliers' rule reads them (:func:`analysis.fit.kernels.surface_ok`):
    the grid of :class:`Cells` and per cell a float32 unit normal, NaN where the patch cannot
    tell which way it faces (fewer than MIN_CELL_POINTS points, or not flat: flatness at least
    MAX_FLATNESS), and the thickness of a patch that is not flat (m; 0 for the others).

    Not flat is not the same as not plane. A fixed grid cuts a wall into full cells and
    slivers; a sliver's points are a strip of the noise band (2 cm ALS noise makes every strip
    under about 20 cm "not flat" by the eigenvalue ratio), and which points fall into a sliver
    depends on their noise across the wall. Rejecting every patch that is not flat biased the
    ALS wall planes by half a sigma per wall, the same in every scan of a tower. A
    patch that is not flat is not plane when it is also thick, its points farther from one
    plane than the wall's inlier distance (a corner, a ledge's edge, a window's reveal,
    foliage); a flat one is judged by the way it faces."""

    lo: np.ndarray
    size: float
    dims: np.ndarray
    keys: np.ndarray
    normal: np.ndarray
    thickness: np.ndarray

    def arrays(self) -> tuple:
        """The table as the compiled rule takes it."""
        return (*self.grid(), self.normal, self.thickness)

    @staticmethod
    def none() -> "Patches":
        """No patches: the surface rule keeps every point."""
        return Patches(
            lo=np.zeros(3),
            size=1.0,
            dims=np.ones(3, dtype=np.int64),
            keys=np.empty(0, dtype=np.int64),
            normal=np.empty((0, 3), dtype=np.float32),
            thickness=np.empty(0, dtype=np.float32),
        )


def surface_cells(points: np.ndarray, size: float) -> Cells:
    """PCA plane of the points of every cubic cell of edge ``size`` (m); points (M, 3) centred."""
    lo, hi = bounds(points)
    lo = np.floor(lo / size) * size  # a grid that does not depend on the subsample
    key, n_keys = cell_keys(points, lo, hi, size)
    order, starts = sorted_groups(key, n_keys)
    count = np.diff(np.r_[starts, len(order)]).astype(np.float64)
    q = np.take(points, order, axis=0)  # rows by index: 3x faster than points[order] here (1M rows, 18 vs 50 ms)
    q -= lo
    s1 = np.stack([np.add.reduceat(q[:, a], starts) for a in range(3)], axis=1)
    mean = s1 / count[:, None]
    cov = np.empty((len(starts), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.add.reduceat(q[:, a] * q[:, b], starts) / count - mean[:, a] * mean[:, b]
    w, v = np.linalg.eigh(cov)
    flat = w[:, 0] / np.maximum(w[:, 1], 1e-12)
    dims = np.floor((hi - lo) / size).astype(np.int64) + 1
    return Cells(
        keys=key[order[starts]],
        count=count,
        mean=mean + lo,
        normal=v[:, :, 0],
        flatness=flat,
        thickness=np.sqrt(np.maximum(w[:, 0], 0.0)),
        size=size,
        lo=lo,
        dims=dims,
    )


def _cells_for(points: np.ndarray) -> Cells:
    """Patches of CELL_M, or of CELL_M_SPARSE where the walls are sampled too sparsely for the
    small ones (ALS): decided on the wall-like patches of the large cells, whose points a small
    cell would hold a quarter of (the ground's density must not decide for the walls)."""
    coarse = surface_cells(points, CELL_M_SPARSE)
    wl = coarse.wall_like()
    per_small = np.median(coarse.count[wl]) * (CELL_M / CELL_M_SPARSE) ** 2 if wl.any() else 0.0
    return coarse if per_small < SPARSE_MEDIAN_POINTS else surface_cells(points, CELL_M)
