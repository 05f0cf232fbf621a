"""The compiled passes against the numpy rules they replace.

The voxel grid against a group-by of the same cells, whatever the blocks, the integer or
float input, the region of interest; streaming a file against reading it whole, for every
real file of every format; the wall-plane labelling kernel against ``wedges``,
``surface_agrees`` and ``away_from_ends``.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_readers import REAL

from analysis.detect.patches import CELL_M, Patches, surface_cells
from analysis.errors import SceneError
from analysis.fit.moments import MOMENT_KEYS
from analysis.fit.wall_planes import END_SLACK_M, _label, away_from_ends, surface_agrees, wedges
from analysis.io import read_cloud, stream_cloud
from analysis.params import Roi
from analysis.prepare.preprocess import prepare, prepare_file
from analysis.prepare.voxel import VoxelGrid
from analysis.simulate import synthetic as sy

F32_REL = 2e-7  # a float32 centroid holds ~7 digits of its distance from the origin


def _reference_voxels(points: np.ndarray, origin: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (centred) and counts of the cells floor((p - origin) / size), sorted."""
    rel = points - origin
    keys = np.floor(rel / size).astype(np.int64)
    uniq, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(uniq), 3))
    np.add.at(sums, inv.ravel(), rel)
    return _sorted(sums / counts[:, None]), np.sort(counts)


def _sorted(c: np.ndarray) -> np.ndarray:
    return c[np.lexsort((c[:, 2], c[:, 1], c[:, 0]))]


def _same_set(got: np.ndarray, ref: np.ndarray, atol: float) -> bool:
    """Every reference point has a point of ``got`` within ``atol`` and the sizes agree (a
    sort would reorder near-equal float32 coordinates)."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(got.astype(float)).query(ref)
    return len(got) == len(ref) and float(dist.max()) <= atol and len(np.unique(idx)) == len(ref)


@pytest.fixture(scope="module")
def cloud():
    """200k points of a georeferenced box with many points per 2 cm cell."""
    rng = np.random.default_rng(3)
    return np.array([582000.0, 6061000.0, 120.0]) + rng.uniform(-4, 4, (200_000, 3)) * [1, 1, 0.5]


@pytest.mark.parametrize("block", [1, 777, 1 << 20])
def test_grid_equals_a_group_by_of_its_cells(cloud, block):
    origin = np.floor(cloud.mean(axis=0))
    grid = VoxelGrid(0.02, origin=origin)
    grid.begin(len(cloud) if block > 1 else None)  # also without a count: the tables grow
    for s in range(0, len(cloud), block * 50 if block == 1 else block):
        grid.add_xyz(cloud[s : s + (block * 50 if block == 1 else block)])
    got = grid.points()
    ref, _ = _reference_voxels(cloud, origin, 0.02)
    assert got.dtype == np.float32 and got.shape == ref.shape
    assert _same_set(got, ref, 10 * F32_REL)
    assert grid.points_in == len(cloud) and grid.nonfinite == 0


@pytest.mark.parametrize("threads", [1, 3])
def test_grid_of_one_part_and_of_an_odd_thread_count(cloud, threads, monkeypatch):
    """One usable core (one part: a container limited to one CPU) and three (two parts, a
    power of two): the same cells."""
    from analysis.core import jit

    monkeypatch.setattr(jit, "threads", lambda: threads)
    origin = np.floor(cloud.mean(axis=0))
    grid = VoxelGrid(0.02, origin=origin)
    grid.add_xyz(cloud)
    assert len(grid._parts) == (1 if threads == 1 else 2)
    got = grid.points()
    ref, _ = _reference_voxels(cloud, origin, 0.02)
    assert got.shape == ref.shape and _same_set(got, ref, 10 * F32_REL)


@pytest.mark.parametrize("index_bits,dtype", [(30, np.int32), (31, np.int32), (40, np.int64), ("+15", np.int64)])
def test_grid_whatever_the_width_of_its_tags(cloud, index_bits, dtype, monkeypatch):
    """A table entry is a tag above the cell's index: with 1 tag bit (every other probe reads a
    key), none (every probe does, as with more cells than an int32's tags can spare), an int64
    table from the start (more cells than an int32 numbers) and one that turns int64 as its
    cells grow (31 index bits, then 32), the same cells; the tables grow from an unknown count."""
    from analysis.prepare import voxel

    natural = voxel._index_bits
    wider = (lambda cap: natural(cap) + 15) if index_bits == "+15" else (lambda cap: max(natural(cap), index_bits))
    monkeypatch.setattr(voxel, "_index_bits", wider)
    origin = np.floor(cloud.mean(axis=0))
    grid = VoxelGrid(0.02, origin=origin)
    grid.add_xyz(cloud[:5_000])
    assert grid._parts[0].table.dtype == (np.int32 if index_bits == "+15" else dtype)
    for s in range(5_000, len(cloud), 5_000):
        grid.add_xyz(cloud[s : s + 5_000])
    assert grid._parts[0].table.dtype == dtype
    got = grid.points()
    ref, _ = _reference_voxels(cloud, origin, 0.02)
    assert got.shape == ref.shape and _same_set(got, ref, 10 * F32_REL)


def test_scaled_integers_equal_floats(cloud):
    scale, offset = np.array([0.001, 0.001, 0.001]), np.array([581000.0, 6060000.0, 100.0])
    ints = np.round((cloud - offset) / scale).astype(np.int32)
    exact = ints * scale + offset
    a, b = VoxelGrid(0.01), VoxelGrid(0.01)
    a.add_scaled(ints[:, 0], ints[:, 1], ints[:, 2], scale, offset)
    b.add_xyz(exact)
    assert np.array_equal(a.origin, b.origin)
    assert _same_set(a.points(), b.points().astype(float), 1e-6)


def test_roi_nonfinite_and_far_points(cloud):
    pts = cloud.copy()
    pts[::1000] = np.nan
    c = np.floor(cloud.mean(axis=0))
    roi = Roi(center=(c[0], c[1]), radius=2.5, z_min=c[2] - 1.0, z_max=c[2] + 1.5)
    grid = VoxelGrid(0.05, origin=c, roi=roi)
    grid.add_xyz(pts)
    ok = np.isfinite(pts).all(axis=1)
    inside = ok.copy()
    inside[ok] = roi.mask(pts[ok])
    assert grid.nonfinite == int((~ok).sum()) and grid.points_in == int(inside.sum())
    ref, _ = _reference_voxels(pts[inside], c, 0.05)
    assert _same_set(grid.points(), ref, 10 * F32_REL)
    far = VoxelGrid(0.01, origin=c)
    far.add_xyz(np.vstack([cloud[:10], cloud[:1] + [50_000.0, 0, 0]]))
    with pytest.raises(SceneError, match="km from the cloud's local origin"):
        far.points()


def test_origin_ignores_a_stray_return_and_empty_blocks(cloud):
    """A return 25 km away in the first block does not move the origin (the median does not
    follow it; with a roi its centre is the origin); a first block with no finite point waits
    for the next; voxel_size 0 refuses points beyond float32's reach instead of rounding them."""
    c = np.floor(np.median(cloud, axis=0))
    stray = np.vstack([cloud[:1] + [25_000.0, 0, 0], cloud])
    grid = VoxelGrid(0.02)
    grid.add_xyz(stray)
    assert np.array_equal(grid.origin, c)
    with pytest.raises(SceneError):  # the stray itself is beyond the grid's reach: named, not rounded
        grid.points()
    roi = Roi(center=(c[0] + 0.4, c[1] - 0.2), radius=50.0)
    inside = VoxelGrid(0.02, roi=roi)
    inside.add_xyz(stray)
    assert np.array_equal(inside.origin[:2], np.floor([c[0] + 0.4, c[1] - 0.2]))
    assert inside.points_in == len(cloud) and len(inside.points()) > 0
    late = VoxelGrid(0.02)
    late.add_xyz(np.full((500, 3), np.nan))
    late.add_xyz(cloud)
    assert late.nonfinite == 500 and np.array_equal(late.origin, c)
    ref, _ = _reference_voxels(cloud, c, 0.02)
    assert _same_set(late.points(), ref, 10 * F32_REL)
    keep = VoxelGrid(0.0)
    keep.add_xyz(stray)
    with pytest.raises(SceneError, match="km from the cloud's local origin"):
        keep.points()


def test_reservation_is_bounded_by_cells_not_the_announced_count(cloud):
    """A header announcing 10^9 points reserves at most RESERVE_MAX cells of address space
    (a job's memory cap counts it)."""
    from analysis.prepare.voxel import RESERVE_MAX

    grid = VoxelGrid(0.02)
    grid.begin(10**9)
    grid.add_xyz(cloud[:1000])
    assert sum(p.cap for p in grid._parts) <= RESERVE_MAX + len(grid._parts)


def test_size_zero_keeps_every_point_in_order(cloud):
    grid = VoxelGrid(0.0)
    grid.add_xyz(cloud[:1000])
    grid.add_xyz(cloud[1000:3000])
    got = grid.points().astype(float) + grid.origin
    assert np.allclose(got, cloud[:3000], rtol=0, atol=8 * F32_REL)  # within 8 m of the origin


def test_prepare_of_an_array_equals_the_reference(cloud):
    prep = prepare(cloud, 0.02)
    ref, _ = _reference_voxels(cloud, prep.origin, 0.02)
    assert prep.after_voxel == len(ref) and prep.input_count == len(cloud)
    assert prep.outliers_removed == 0  # a uniform box has no isolated cell
    assert _same_set(prep.points, ref, 10 * F32_REL)


@pytest.mark.parametrize("name", sorted(REAL))
def test_streaming_equals_reading_whole(real_clouds, name):
    """Every real file of every format: the points streamed (voxel 0) are the points read,
    in order, with the same counts; the voxelized stream is the group-by of those points."""
    whole = read_cloud(real_clouds / name)
    grid = VoxelGrid(0.0)
    meta = stream_cloud(real_clouds / name, grid, chunk_points=997)
    assert meta == whole.metadata
    kept = grid.points()
    assert grid.points_in == len(whole.points) == len(kept)
    tol = F32_REL * (1.0 + np.abs(whole.points - grid.origin).max())
    assert np.allclose(kept.astype(float) + grid.origin, whole.points, rtol=0, atol=tol)
    vox = prepare_file(real_clouds / name, 0.05, chunk_points=997)
    ref, _ = _reference_voxels(whole.points, vox.origin, 0.05)
    assert vox.after_voxel == len(ref)


@pytest.fixture(scope="module")
def segment():
    """One segment of the hexagon: its points (local), exact planes, and its surface patches
    with every branch of the rule made common: a third too sparse or narrow to tell (NaN),
    a fifth facing a random way, a seventh thicker than the threshold."""
    spec, sampling = sy.preset("hexagon")
    syn = sy.generate(spec, sampling)
    geo = syn.geometry
    local = syn.points - np.array(spec.origin)
    z0, z1 = geo.bounds[0], geo.bounds[1]
    pts = local[(local[:, 2] > z0 - 0.3) & (local[:, 2] < z1 + 0.3)]
    rng = np.random.default_rng(5)
    cells = surface_cells(pts, CELL_M)
    normal = cells.normal.astype(np.float32)
    turned = rng.normal(size=normal[::5].shape).astype(np.float32)
    normal[::5] = turned / np.linalg.norm(turned, axis=1, keepdims=True)
    normal[::3] = np.nan
    thick = cells.thickness.astype(np.float32)
    thick[::7] = 0.02
    pn = Patches(lo=cells.lo, size=cells.size, dims=cells.dims, keys=cells.keys, normal=normal, thickness=thick)
    ends = (np.array([0.0, 0.0, 1.0]), -z0), (np.array([0.0, 0.0, 1.0]), -z1)
    return pts, pn, geo.normals[0], geo.d[0], ends, (z0 + z1) / 2


@pytest.mark.parametrize("with_patches", [True, False])
def test_wall_labels_equal_the_numpy_rules(segment, with_patches):
    pts, pn, normals, d, ends, z_mid = segment
    pn = pn if with_patches else None
    fitted = np.ones(len(d), dtype=bool)
    fitted[2] = False
    thr = 0.012
    shift = pts.mean(axis=0)
    labels, reach, dist, mom = _label(pts, pn, normals, d, fitted, thr, ends, z_mid, shift)
    lab = wedges(pts, normals, d, z_mid)
    ref_dist = np.abs(np.einsum("ij,ij->i", pts, normals[lab]) + d[lab])
    assert np.allclose(dist, ref_dist, rtol=0, atol=1e-12)
    ref_reach = np.where((ref_dist < thr) & fitted[lab], lab, -1)
    assert np.array_equal(reach, ref_reach)
    ok = (ref_reach >= 0) & surface_agrees(pn, pts, normals, lab, thr) & away_from_ends(pts, *ends, thr)
    assert np.array_equal(labels, np.where(ok, lab, -1))
    assert 0 < ok.sum() < (ref_reach >= 0).sum() or not with_patches
    for j in range(len(d)):
        q = pts[labels == j] - shift
        ref = [
            len(q),
            *q.sum(axis=0),
            *(q[:, a] @ q[:, b] for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))),
        ]
        assert np.allclose(mom[j], ref, rtol=1e-9, atol=1e-9), j
    assert len(MOMENT_KEYS) == mom.shape[1] and END_SLACK_M >= 0


def _reference_lookup(points: np.ndarray, cells) -> np.ndarray:
    """The patch cell of each point by a search of every key (the rule the row index serves)."""
    with np.errstate(invalid="ignore"):
        f = np.floor((points - cells.lo) / cells.size)
    inside = np.isfinite(f).all(axis=1) & ((f >= 0) & (f < cells.dims)).all(axis=1)
    ijk = np.where(inside[:, None], f, 0).astype(np.int64)
    key = (ijk[:, 2] * cells.dims[1] + ijk[:, 1]) * cells.dims[0] + ijk[:, 0]
    pos = np.clip(np.searchsorted(cells.keys, key), 0, max(len(cells.keys) - 1, 0))
    hit = inside & (len(cells.keys) > 0) & (cells.keys[pos] == key if len(cells.keys) else False)
    return np.where(hit, pos, -1)


@pytest.mark.parametrize("index_max", [None, 7], ids=["a row an entry", "rows grouped"])
def test_patch_lookup_equals_a_search_of_every_key(cloud, index_max, monkeypatch):
    """The compiled lookup by row index finds the cell a search of all keys finds, for points
    of the cloud, beyond the grid, on cell edges and not finite; also with the rows grouped
    (a grid of more rows than ROW_INDEX_MAX); no patches find no cell."""
    import analysis.detect.patches as patches

    if index_max is not None:
        monkeypatch.setattr(patches, "ROW_INDEX_MAX", index_max)
    pts = cloud - cloud.mean(axis=0)
    cells = surface_cells(pts, CELL_M)
    rng = np.random.default_rng(3)
    probe = np.concatenate(
        [
            pts[rng.choice(len(pts), 20_000, replace=False)],
            rng.uniform(-30, 30, (5_000, 3)),  # most beyond the grid or in empty cells
            cells.lo + CELL_M * rng.integers(0, 8, (2_000, 3)),  # exactly on cell corners
            np.array([[np.nan, 0, 0], [0, np.inf, 0], [0, 0, -np.inf], [1e300, 0, 0]]),
        ]
    )
    got = cells.lookup(probe)
    assert (got >= 0).sum() >= 20_000  # the cloud's own points find their cells
    assert np.array_equal(got, _reference_lookup(probe, cells))
    empty = Patches.none()
    assert (empty.lookup(probe) == -1).all()


def test_passes_run_in_a_forked_child_after_the_parents():
    """The process's pass pool (analysis.core.jit) is forgotten in a forked child, which makes
    its own: a pass after the fork finishes instead of waiting on the parent's threads."""
    import os
    import select
    import time

    from analysis.core import jit

    spans = [(0, 1), (1, 2)]
    # the parent's pool with both threads started and idle (a slow span each): a child that
    # kept it would hand its spans to threads that the fork did not copy
    assert jit.run(lambda lo, hi: time.sleep(0.05) or lo, spans) == [0, 1]
    time.sleep(0.1)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: one pass, its answer down the pipe, then out at once
        try:
            os.write(w, bytes(jit.run(lambda lo, hi: 10 + lo, spans)))
        finally:
            os._exit(0)
    os.close(w)
    ready, _, _ = select.select([r], [], [], 30)
    answer = os.read(r, 2) if ready else b""
    os.close(r)
    if not ready:
        os.kill(pid, 9)
    os.waitpid(pid, 0)
    assert answer == bytes([10, 11])


def test_a_pass_inside_a_pass_runs_in_its_thread():
    from analysis.core import jit

    inner = lambda lo, hi: sum(jit.run(lambda a, b: a + b, [(lo, lo + 1), (lo + 1, lo + 2)]))  # noqa: E731
    assert jit.run(inner, [(0, 1), (10, 11)]) == [1 + 3, 21 + 23]


def test_a_failing_span_is_raised_after_every_span_has_ended():
    """A pass whose span raises (the memory cap in the voxel grid's growth) comes back only
    when its other spans have ended: none keeps writing into the caller's arrays after it."""
    import time

    from analysis.core import jit

    done = []

    def span(lo, hi):
        if lo == 0:
            time.sleep(0.05)
            raise MemoryError("planted")
        time.sleep(0.3)
        done.append(lo)

    with pytest.raises(MemoryError, match="planted"):
        jit.run(span, [(0, 1), (1, 2)])
    assert done == [1]
