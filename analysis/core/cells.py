"""Cubic cells of a point set: its bounds, each point's cell key, and the points grouped by
cell, without an array of the grid's size (the gross-outlier filter and the surface patches
share them)."""

from __future__ import annotations

import numpy as np

from analysis.errors import TooFewPointsError

CHUNK = 1 << 16  # rows per contiguous copy of the columns (a few hundred KB: in cache)


def columns(points: np.ndarray):
    """Row chunks of (N, 3) points as contiguous (3, C) copies: reductions and arithmetic on
    contiguous rows vectorise; on the strided columns of (N, 3) they are ~5x slower."""
    for s in range(0, len(points), CHUNK):
        yield s, np.ascontiguousarray(points[s : s + CHUNK].T)


def distinct(values: np.ndarray) -> np.ndarray:
    """The distinct values of an integer array, sorted: a sort and a comparison of neighbours.
    ``np.unique`` without ``return_inverse`` takes numpy 2.4's hashing path, ~30x slower here
    (1.5M integers: 0.72-0.94 s, this 0.03 s)."""
    values = np.sort(values)
    return values[np.r_[True, values[1:] != values[:-1]]] if len(values) else values


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min (3,), max (3,)) of (N, 3) points."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for _, c in columns(points):
        np.minimum(lo, c.min(axis=1), out=lo)
        np.maximum(hi, c.max(axis=1), out=hi)
    return lo, hi


def cell_keys(points: np.ndarray, lo: np.ndarray, hi: np.ndarray, size: float) -> tuple[np.ndarray, int]:
    """One int64 cell key per point and the number of possible keys, computed in row chunks
    (no full-size temporaries)."""
    inv = 1.0 / size
    dims = np.floor((hi - lo) * inv).astype(np.int64) + 1
    if np.prod(dims.astype(np.float64)) >= 2.0**62:
        raise TooFewPointsError("the cloud is too large for this voxel size; raise voxel_size.")
    key = np.empty(len(points), dtype=np.int64)
    top = (dims - 1)[:, None]
    for s, c in columns(points):
        c -= lo[:, None]
        c *= inv
        ijk = c.astype(np.int64)  # truncation = floor (all >= 0)
        np.minimum(ijk, top, out=ijk)
        key[s : s + c.shape[1]] = (ijk[2] * dims[1] + ijk[1]) * dims[0] + ijk[0]
    return key, int(np.prod(dims))


def sorted_groups(key: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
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
