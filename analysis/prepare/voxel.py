"""The voxel grid, filled while the cloud is read (spec 2: one point per cell, its centroid).

A reader hands its points over block by block (:meth:`VoxelGrid.add_xyz`, or
:meth:`VoxelGrid.add_scaled` with a LAS file's integer coordinates, scale and offset: no
float64 copy of the block is made); each block is merged into the grid at once and dropped,
so the memory is that of the grid, not of the file: a denser scan of the same tower fills the
same cells. Non-finite points and points outside the region of interest are counted and left
out in the same loop.

The cells are open-addressing hash tables of 63-bit keys (21 bits per axis: +-2^20 cells
about the local origin, +-10 km at 1 cm), one table per thread: thread t keeps the cells
whose (i + j + k) mod T is t, so the threads share nothing and the cells' order (thread by
thread, each in the order its cells were first met) does not depend on timing. Per cell, the
point count and the sums of the points' offsets from the cell's corner (float32: an offset is
below the cell's edge; summed in order, the mean keeps ~1e-7 of the edge up to ~10^5 points in
a cell, 0.6 um of a 1 cm cell at 10^6). The centroids come out centred on the local origin,
float32 (4 um at 50 m from it, 1 mm at the grid's 10 km reach at 1 cm).

The origin is whole metres: the roi's centre (and the middle of its heights) when it has one,
else the median of the first block's finite points, so that a stray return kilometres away
in the first block does not move it; a block with no finite point waits for the next.

With ``size = 0`` the same path keeps every point (float32, centred), 12 bytes per point.
"""

from __future__ import annotations

import math

import numpy as np

from analysis.core import jit as _jit
from analysis.errors import SceneError

KEY_BITS = 21
HALF = 1 << (KEY_BITS - 1)
_MASK = (1 << KEY_BITS) - 1
TABLE_START_BITS = 16  # 65,536 slots (256 KB) to start with, whatever the point count: cells are fewer
TABLE_GROWTH_BITS = 1  # x2 when MAX_LOAD full: every slot is touched, so the table is at most 2.7 slots (10.7 B) per
# cell; the rehashes move each cell about twice in all (10M-point LAZ at a load of 1/2: x4 growth left 2^24 slots
# per thread for 3.4M cells, 128 MB; x2 stopped at 2^23, 64 MB)
MAX_LOAD = 0.75  # the table doubles when 3/4 full. At 1/2, sparse-shuffled 25.2M (10.3M cells a part) held 2^25
# slots a part, 268 MB in all, the read's largest part after the cells; at 5/8 2^24 (prepare_file 1069 -> 1004 MiB),
# but a 30.0M-point export of one point per voxel (12.2M cells a part) doubled again: at 3/4 it keeps 2^24,
# prepare_file's peak 1159-1179 -> 1114 MB, 10.4-11.4 s either way. Fuller was slower while a probe read a key per
# slot it passed (linear probing: ~4 slots for a new cell at 5/8, ~8.5 at 3/4; 80.8M 30.1-30.3 s at 5/8, 32.2-33.8 at
# 3/4); with the entries' tags (_home) the slots it passes are one or two cache lines of the table. At 10M the same
# 2^23 slots, the same time and peak (sparse-shuffled 524-534 MB, denser 499-510)
RESERVE_MAX = 1 << 23  # cells reserved up front at most (8M, 192 MB of address space, which a job's memory cap
# counts though untouched pages cost no RSS): a file's announced count is an upper bound of its cells, or a lie
KEEP_REACH_M = 10_000.0  # voxel_size 0: points farther from the origin lose float32 precision (1 mm at 10 km)
GROWTH = 1.125  # the cell arrays grow by this factor beyond the reservation. ndarray.resize zero-fills the
# rows it adds, so the slack is resident: at x1.5, up to a third of the arrays (sparse-shuffled 80.8M, prepare_file:
# 2967 MiB; 25.2M: 1208 MiB); at x1.125 2405 and 1043-1067 MiB, and no slower (the grown rows are touched once
# either way; 23.6 vs 24.2 s, 6.6-6.9 vs 7.4-7.5 s)
_EMPTY = -1
BLOCK_MASK = ~np.int64((3 << (2 * KEY_BITS)) | (3 << KEY_BITS) | 3)  # a key less its 2 low bits per axis


@_jit.jit
def _home(key, bits, tag_bits):
    """Home slot and tag of a cell. The hash of its 4x4x4 block picks a run of 64 slots, the
    cell's place in the block its slot in the run, so neighbouring cells (a scan's consecutive
    points) share cache lines of the table. The tag (``tag_bits`` wide) is the hash's next bits
    mixed with that place: a slot's entry carries it beside the cell's index, so a probe passes
    another cell's slot without reading that cell's key (a cache miss a probe, the merge's
    largest cost where most points start a cell of their own)."""
    block = key & BLOCK_MASK
    product = np.uint64(block) * np.uint64(0x9E3779B97F4A7C15)
    h = np.int64(product >> np.uint64(64 - bits))
    local = (key & 3) | ((key >> (KEY_BITS - 2)) & 12) | ((key >> (2 * KEY_BITS - 4)) & 48)
    below = np.int64((product << np.uint64(bits)) >> np.uint64(64 - tag_bits)) if tag_bits > 0 else np.int64(0)
    return (h & ~np.int64(63)) | local, (below ^ (local * 37)) & ((np.int64(1) << tag_bits) - 1)


@_jit.jit
def _insert(block, start, frame, part, parts, cells, n_cells, limit, tally):
    """Merge points ``start``.. of the block (``block`` = xs, ys, zs, scale, offset: x = xs *
    scale + offset) whose cell belongs to ``part`` (of ``parts``, a power of two) until the
    block is done or the table holds ``limit`` cells. ``frame`` = (origin (3,), size, roi (6,):
    has-cylinder, cx, cy, r^2, z_min, z_max); ``cells`` = (bits, index_bits, table, keys, sums,
    counts), the part's hash table (an entry: its tag above ``index_bits``, the cell's index
    below). Part 0 tallies (4,): points kept, non-finite, outside roi, beyond the key range.
    Returns (next point, cells). Consecutive points in one cell skip the table."""
    xs, ys, zs, scale, offset = block
    origin, size, roi = frame
    bits, index_bits, table, keys, sums, counts = cells
    inv, mask, sel = 1.0 / size, (np.int64(1) << bits) - 1, np.int64(parts - 1)
    tag_bits = _entry_bits(table) - index_bits
    kept = nonfinite = outside = far = 0
    last_key, last_c = np.int64(-1), np.int64(0)
    i = start
    while i < xs.shape[0]:
        x, y, z = xs[i] * scale[0] + offset[0], ys[i] * scale[1] + offset[1], zs[i] * scale[2] + offset[2]
        i += 1
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            nonfinite += 1
            continue
        if (roi[0] > 0 and (x - roi[1]) ** 2 + (y - roi[2]) ** 2 > roi[3]) or z < roi[4] or z > roi[5]:
            outside += 1
            continue
        rx, ry, rz = x - origin[0], y - origin[1], z - origin[2]
        fx, fy, fz = np.floor(rx * inv), np.floor(ry * inv), np.floor(rz * inv)
        if abs(fx) >= HALF or abs(fy) >= HALF or abs(fz) >= HALF:
            far += 1
            continue
        ix, iy, iz = np.int64(fx) + HALF, np.int64(fy) + HALF, np.int64(fz) + HALF
        kept += 1
        if (ix + iy + iz) & sel != part:
            continue
        key = (iz << (2 * KEY_BITS)) | (iy << KEY_BITS) | ix
        if key != last_key:
            if n_cells >= limit:
                i, kept = i - 1, kept - 1
                break
            last_key, last_c = key, _find(key, bits, index_bits, tag_bits, mask, table, keys, n_cells)
            if last_c == n_cells:
                counts[last_c], sums[last_c, 0], sums[last_c, 1], sums[last_c, 2] = 0, 0.0, 0.0, 0.0
                n_cells += 1
        counts[last_c] += 1
        sums[last_c, 0] += np.float32(rx - fx * size)
        sums[last_c, 1] += np.float32(ry - fy * size)
        sums[last_c, 2] += np.float32(rz - fz * size)
    if part == 0:
        tally[0], tally[1], tally[2], tally[3] = (
            tally[0] + kept,
            tally[1] + nonfinite,
            tally[2] + outside,
            tally[3] + far,
        )
    return i, n_cells


@_jit.jit
def _find(key, bits, index_bits, tag_bits, mask, table, keys, n_cells):
    """The cell of ``key``: its index, or ``n_cells`` after entering it as new."""
    s, tag = _home(key, bits, tag_bits)
    low = (np.int64(1) << index_bits) - 1
    while True:
        e = np.int64(table[s])
        if e == _EMPTY:
            table[s] = (tag << index_bits) | n_cells
            keys[n_cells] = key
            return n_cells
        if (e >> index_bits) == tag and keys[e & low] == key:
            return e & low
        s = (s + 1) & mask


@_jit.jit
def _entry_bits(table):
    """The bits of a table entry below its sign (an empty slot is -1)."""
    return 8 * table.itemsize - 1


@_jit.jit
def _rehash(keys, n_cells, bits, index_bits, table):
    mask, tag_bits = (np.int64(1) << bits) - 1, _entry_bits(table) - index_bits
    for c in range(n_cells):
        s, tag = _home(keys[c], bits, tag_bits)
        while table[s] != _EMPTY:
            s = (s + 1) & mask
        table[s] = (tag << index_bits) | c


@_jit.jit
def _centroids(keys, sums, counts, n_cells, size):
    """Sums to centroids in place (float32, centred on the local origin)."""
    for c in range(n_cells):
        k = keys[c]
        n = np.float64(counts[c])
        sums[c, 0] = np.float32((np.float64(k & _MASK) - HALF) * size + np.float64(sums[c, 0]) / n)
        sums[c, 1] = np.float32((np.float64((k >> KEY_BITS) & _MASK) - HALF) * size + np.float64(sums[c, 1]) / n)
        sums[c, 2] = np.float32((np.float64((k >> (2 * KEY_BITS)) & _MASK) - HALF) * size + np.float64(sums[c, 2]) / n)


def _index_bits(cap: int) -> int:
    """The bits that number ``cap`` cells (0 .. cap - 1)."""
    return max(1, (cap - 1).bit_length())


class _Part:
    """One thread's table and cells."""

    def __init__(self, reserve: int):
        self.bits = TABLE_START_BITS
        self.cap = max(reserve, int(MAX_LOAD * (1 << self.bits)))
        self.index_bits = _index_bits(self.cap)
        self.table = np.full(1 << self.bits, _EMPTY, dtype=np.int64 if self.index_bits > 31 else np.int32)
        self.keys = np.empty(self.cap, dtype=np.int64)
        self.sums = np.empty((self.cap, 3), dtype=np.float32)
        self.counts = np.empty(self.cap, dtype=np.int32)
        self.n = 0

    def cells(self) -> tuple:
        return self.bits, self.index_bits, self.table, self.keys, self.sums, self.counts

    def limit(self) -> int:
        return min(int(MAX_LOAD * len(self.table)), self.cap)

    def grow(self) -> None:
        refill = False
        if self.n >= self.cap:
            # in place (realloc: a large block is remapped, not copied), so the old and the new
            # arrays are never both resident: at 25M one-point-per-voxel points both threads'
            # copies at once were the read's peak (1.5 GB)
            self.cap = int(self.cap * GROWTH) + 1
            for cells in (self.keys, self.sums, self.counts):
                cells.resize((self.cap, *cells.shape[1:]), refcheck=False)  # no view of them outlives a call
            refill = _index_bits(self.cap) != self.index_bits  # the entries' split moves: the tags narrow
        if self.n >= MAX_LOAD * len(self.table):
            self.bits += TABLE_GROWTH_BITS
            refill = True
        if refill:
            # the table holds only tags and cell indices and the keys are the cells', so the new table
            # is made in place of the old one (realloc), emptied and filled from the keys: never both
            # resident (sparse-shuffled 25.2M, prepare_file 1062 -> 1019-1021 MiB; 80.8M 2396 -> 2378)
            self.index_bits = _index_bits(self.cap)
            if self.index_bits > 31 and self.table.dtype != np.int64:  # more cells than an int32 can number
                self.table = np.empty(0, dtype=np.int64)
            self.table.resize(1 << self.bits, refcheck=False)
            self.table.fill(_EMPTY)
            _rehash(self.keys, self.n, self.bits, self.index_bits, self.table)

    def centroids(self, size: float) -> np.ndarray:
        """The part's centroids (n, 3) float32, in place of its sums (the part is spent)."""
        _centroids(self.keys, self.sums, self.counts, self.n, size)
        out, self.table, self.keys, self.counts, self.sums = self.sums, None, None, None, None
        out.resize((self.n, 3), refcheck=False)  # in place: the reserved rows beyond n are given back
        return out


_NO_SCALE, _NO_OFFSET = np.ones(3), np.zeros(3)


class VoxelGrid:
    """Cells of edge ``size`` (m) about a whole-metre ``origin`` (3,) (None: the first
    block's, :func:`block_origin`); ``roi`` (analysis.params.Roi) keeps the points inside it."""

    def __init__(self, size: float, origin: np.ndarray | None = None, roi=None):
        self.size = float(size)
        self.origin = None if origin is None else np.asarray(origin, dtype=float)
        self.roi = roi
        self._roi = _roi_table(roi)
        self.tally = np.zeros(4, dtype=np.int64)  # kept, non-finite, outside roi, beyond reach
        self._parts: list[_Part] | None = None
        self._expected = 0
        self._kept: list[np.ndarray] = []  # size 0: the points themselves

    @property
    def points_in(self) -> int:
        return int(self.tally[0])

    @property
    def nonfinite(self) -> int:
        return int(self.tally[1])

    @property
    def finite(self) -> int:
        """Finite points seen (kept, outside the roi, or beyond the grid's reach)."""
        return int(self.tally[0] + self.tally[2] + self.tally[3])

    def begin(self, count: int | None) -> None:
        """The reader's announced point count, when it has one (sizes the reservation)."""
        self._expected = int(count or 0)

    def add_xyz(self, block: np.ndarray) -> None:
        """Merge (C, 3) F0 points (float64)."""
        self._add(block[:, 0], block[:, 1], block[:, 2], _NO_SCALE, _NO_OFFSET)

    def add_scaled(self, xs, ys, zs, scale, offset) -> None:
        """Merge points given as integers: x = xs * scale[0] + offset[0] (LAS records)."""
        self._add(xs, ys, zs, np.asarray(scale, dtype=float), np.asarray(offset, dtype=float))

    def add_columns(self, xs, ys, zs) -> None:
        """Merge float64 columns (an E57 scan's) as they are: no (C, 3) copy."""
        self._add(xs, ys, zs, _NO_SCALE, _NO_OFFSET)

    def _add(self, xs, ys, zs, scale, offset) -> None:
        if not len(xs):
            return
        if self.origin is None:
            self.origin = block_origin(xs, ys, zs, scale, offset, self.roi)
            if self.origin is None:  # no finite point yet
                self.tally[1] += len(xs)
                return
        if self.size <= 0:
            self._keep(xs, ys, zs, scale, offset)
            return
        if self._parts is None:
            parts = 1 << int(math.log2(_jit.threads()))  # a power of two: the cell's part is a bit mask
            reserve = -(-min(self._expected or len(xs), RESERVE_MAX) // parts)  # 2^22, not 2^22 + 1: a tag bit
            self._parts = [_Part(reserve) for _ in range(parts)]
        tallies = _jit.run(
            lambda t, _: self._fill(t, xs, ys, zs, scale, offset), [(t, t + 1) for t in range(len(self._parts))]
        )
        self.tally += tallies[0]

    def _fill(self, t: int, xs, ys, zs, scale, offset) -> np.ndarray:
        p, tally, start = self._parts[t], np.zeros(4, dtype=np.int64), 0
        block, frame = (xs, ys, zs, scale, offset), (self.origin, self.size, self._roi)
        while start < len(xs):
            start, p.n = _insert(block, start, frame, t, len(self._parts), p.cells(), p.n, p.limit(), tally)
            if start < len(xs):
                p.grow()
        return tally

    def _keep(self, xs, ys, zs, scale, offset) -> None:
        block = np.column_stack([xs * scale[0] + offset[0], ys * scale[1] + offset[1], zs * scale[2] + offset[2]])
        ok = np.isfinite(block).all(axis=1)
        self.tally[1] += len(block) - int(ok.sum())
        if self.roi is not None:
            inside = self.roi.mask(block)
            self.tally[2] += int((ok & ~inside).sum())
            ok &= inside
        far = ok & (np.abs(block - self.origin) > KEEP_REACH_M).any(axis=1)
        self.tally[3] += int(far.sum())
        ok &= ~far
        self.tally[0] += int(ok.sum())
        self._kept.append((block[ok] - self.origin).astype(np.float32))

    def points(self) -> np.ndarray:
        """The centroids (M, 3) float32, centred on ``origin``; the grid is spent after this."""
        if self.tally[3]:
            reach = (HALF * self.size if self.size > 0 else KEEP_REACH_M) / 1000
            raise SceneError(
                f"{int(self.tally[3]):,} points lie more than {reach:,.1f} km from the cloud's local origin: at "
                f"voxel_size {self.size} m the grid reaches that far. Give roi (the tower's centre and a radius), crop "
                "the file, or raise voxel_size."
            )
        if self.size <= 0:
            out = np.concatenate(self._kept) if self._kept else np.empty((0, 3), dtype=np.float32)
            self._kept = []
            return out
        if self._parts is None:
            return np.empty((0, 3), dtype=np.float32)
        parts, self._parts = self._parts, None
        # every part's centroids first, each in place of its sums with its table, keys and counts
        # dropped: growing the first part's rows while another part still held its cells was the
        # read's peak (sparse-shuffled 25.2M: 1000 MiB against 926 before the centroids)
        rows = [p.centroids(self.size) for p in parts]
        del parts
        out, n = rows[0], len(rows[0])
        out.resize((sum(len(r) for r in rows), 3), refcheck=False)  # grown in place where it can be
        for k in range(1, len(rows)):  # each part's rows after the one before, each dropped once copied
            out[n : n + len(rows[k])] = rows[k]
            n += len(rows[k])
            rows[k] = None
        return out


def _roi_table(roi) -> np.ndarray:
    """(6,) has-cylinder, cx, cy, r^2, z_min, z_max of an analysis.params.Roi (None: all)."""
    if roi is None:
        return np.array([0.0, 0.0, 0.0, 0.0, -np.inf, np.inf])
    has = roi.center is not None
    return np.array(
        [
            1.0 if has else 0.0,
            *(roi.center if has else (0.0, 0.0)),
            (roi.radius or 0.0) ** 2,
            -np.inf if roi.z_min is None else roi.z_min,
            np.inf if roi.z_max is None else roi.z_max,
        ]
    )


def block_origin(xs, ys, zs, scale=_NO_SCALE, offset=_NO_OFFSET, roi=None) -> np.ndarray | None:
    """Whole-metre origin of the grid (exact in float64, so adding it back is lossless, and a
    shift of the cloud by whole metres shifts it by as much): the roi's centre and the middle
    of its heights where it gives them, else the median of the block's finite points (robust
    to strays); None when the block has no finite point."""
    cols = [np.asarray(c, dtype=float) * scale[k] + offset[k] for k, c in enumerate((xs, ys, zs))]
    finite = np.isfinite(cols[0]) & np.isfinite(cols[1]) & np.isfinite(cols[2])
    if not finite.any():
        return None
    # the median of each contiguous column: the same numbers as np.median(axis=0) of the (M, 3) rows, without
    # them (an E57 scan's 2.5M points: 0.10-0.11 -> 0.025-0.039 s)
    every = finite.all()
    out = np.floor(np.array([np.median(c if every else c[finite]) for c in cols]))
    if roi is not None and roi.center is not None:
        out[:2] = np.floor(np.asarray(roi.center, dtype=float))
    if roi is not None and roi.z_min is not None and roi.z_max is not None:
        out[2] = np.floor(0.5 * (roi.z_min + roi.z_max))
    return out
