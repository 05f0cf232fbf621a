"""Each pipeline step against a plain reference implementation, plus invariants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from analysis.core.geometry import polygon_centroids, rotation_to_z, rz, wrap_deg
from analysis.core.ransac import ransac_plane
from analysis.derive.orient import cardinal_angle, wall_labels
from analysis.derive.pcse import pcse, reference_prism
from analysis.detect.extent import half_density_edge
from analysis.prepare import preprocess
from analysis.prepare.preprocess import keep_rows, remove_gross_outliers
from analysis.prepare.voxel import VoxelGrid
from analysis.reference.edges import edges
from analysis.reference.factors import RefLine, axial_factor, edge_factors, panel_angles
from analysis.reference.partition import partition


def test_voxel_centroids_match_a_dictionary_reference():
    """The voxel grid (analysis.prepare.voxel) against a dictionary of the cells about its origin."""
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 0.5, (5000, 3)) + 582000.0
    grid = VoxelGrid(0.05, origin=np.array([582000.0, 582000.0, 582000.0]))
    grid.add_xyz(p)
    got = grid.points().astype(float)
    cells: dict = {}
    for q in p:
        cells.setdefault(tuple(np.floor((q - 582000.0) / 0.05).astype(int)), []).append(q)
    ref = np.array([np.mean(v, axis=0) - 582000.0 for k, v in sorted(cells.items(), key=lambda kv: kv[0][::-1])])
    key = np.floor(got / 0.05).astype(int)
    got = got[np.lexsort((key[:, 0], key[:, 1], key[:, 2]))]
    assert got.shape == ref.shape
    assert np.allclose(got, ref, atol=1e-6)  # float32 centroids within 1 m of the origin


def test_gross_outliers_removed_surface_kept():
    rng = np.random.default_rng(1)
    wall = np.column_stack([rng.uniform(0, 5, 20000), np.zeros(20000), rng.uniform(0, 5, 20000)])
    stray = rng.uniform(-20, 20, (50, 3)) + [0, 10, 0]
    keep = remove_gross_outliers(np.vstack([wall, stray]))
    assert keep[:20000].mean() > 0.999 and keep[20000:].mean() < 0.1


@pytest.mark.parametrize("kept", [0.0, 0.5, 0.999, 1.0])
def test_rows_kept_in_place_equal_a_mask(kept, monkeypatch):
    """keep_rows (in place, block by block) against numpy's boolean index, with blocks smaller
    than the array so that kept rows move across block boundaries."""
    monkeypatch.setattr(preprocess, "ARRAY_CHUNK", 1000)
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(10_500, 3)).astype(np.float32)
    keep = rng.random(len(pts)) < kept
    want = pts[keep]
    got = keep_rows(pts.copy(), keep)
    assert got.shape == want.shape and np.array_equal(got, want)


def test_gross_outliers_on_a_sparse_extent_match_the_dense_count(monkeypatch):
    """The sorted path for a huge coarse grid keeps the same points as the bincount path."""
    rng = np.random.default_rng(4)
    wall = np.column_stack([rng.uniform(0, 5, 20000), np.zeros(20000), rng.uniform(0, 5, 20000)])
    cloud = np.vstack([wall, rng.uniform(-20, 20, (50, 3)) + [0, 10, 0]])
    dense = remove_gross_outliers(cloud)
    real_keys = preprocess.cell_keys
    monkeypatch.setattr(preprocess, "cell_keys", lambda *a: (real_keys(*a)[0], 10**9))  # the sorted path
    assert np.array_equal(remove_gross_outliers(cloud), dense)


def test_ransac_recovers_a_planted_plane_among_outliers():
    rng = np.random.default_rng(2)
    n_true = np.array([0.3, -0.2, 0.93])
    n_true /= np.linalg.norm(n_true)
    base = rng.uniform(-3, 3, (3000, 2))
    t1 = np.cross(n_true, [1, 0, 0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n_true, t1)
    on = base[:, :1] * t1 + base[:, 1:] * t2 + 2.0 * n_true + rng.normal(0, 0.002, (3000, 1)) * n_true
    out = rng.uniform(-3, 3, (2000, 3))
    fit = ransac_plane(np.vstack([on, out]), 0.006, np.random.default_rng(0))
    assert fit
    n = fit.normal if fit.normal @ n_true > 0 else -fit.normal
    assert np.degrees(np.arccos(min(1.0, n @ n_true))) < 0.1
    assert fit.inliers[:3000].mean() > 0.95 and fit.inliers[3000:].mean() < 0.01
    assert not ransac_plane(np.zeros((2, 3)), 0.01, np.random.default_rng(0))


@given(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.2, 1))
def test_rotation_to_z_takes_v_to_z_and_is_a_rotation(x, y, z):
    v = np.array([x, y, z]) / np.linalg.norm([x, y, z])
    r = rotation_to_z(v)
    assert np.allclose(r @ v, [0, 0, 1], atol=1e-12)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
    axis = np.cross(v, [0, 0, 1])
    if np.linalg.norm(axis) > 1e-9:  # minimal rotation: the horizontal axis v x Z is fixed
        assert np.allclose(r @ axis, axis, atol=1e-12)


@given(st.integers(3, 64), st.floats(0.5, 20), st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 6.3))
@settings(max_examples=50)
def test_polygon_centroid_of_a_regular_polygon_is_its_centre(n, r, cx, cy, rot):
    a = rot + 2 * np.pi * np.arange(n) / n
    xy = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=-1)[None]
    c, area = polygon_centroids(xy)
    assert np.allclose(c[0], [cx, cy], atol=1e-9 * r + 1e-9)
    assert area[0] == pytest.approx(0.5 * n * r * r * np.sin(2 * np.pi / n))


def test_polygon_centroid_matches_triangle_fan():
    xy = np.array([[0, 0], [4, 0], [5, 3], [1, 4], [-1, 2]], dtype=float)
    c, area = polygon_centroids(xy[None])
    tri_c, tri_a = [], []
    for k in range(1, len(xy) - 1):
        p, q, s = xy[0], xy[k], xy[k + 1]
        tri_a.append(0.5 * ((q - p)[0] * (s - p)[1] - (q - p)[1] * (s - p)[0]))
        tri_c.append((p + q + s) / 3)
    ref = np.sum(np.array(tri_c) * np.array(tri_a)[:, None], axis=0) / np.sum(tri_a)
    assert np.allclose(c[0], ref) and area[0] == pytest.approx(sum(tri_a))


def _regular(n, h=5.0, theta=0.0, taper=0.0):
    a = theta + 2 * np.pi * np.arange(n) / n
    b = np.radians(taper)
    normals = np.stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), np.full(n, np.sin(b))], axis=1)
    d = -h * np.cos(b) * np.ones(n)
    return normals, d


def test_edges_solve_the_three_plane_system():
    normals, d = _regular(7, taper=1.0)
    p, v = edges(normals, d, 2.0)
    for j in range(7):
        k = (j + 1) % 7
        a = np.array([normals[j], normals[k], [0, 0, 1]])
        ref = np.linalg.solve(a, [-d[j], -d[k], 2.0])
        assert np.allclose(p[j], ref)
        assert abs(normals[j] @ v[j]) < 1e-12 and abs(normals[k] @ v[j]) < 1e-12 and v[j, 2] > 0


def test_partition_matches_an_angular_reference():
    n = 8
    normals, d = _regular(n, theta=0.1)
    p, v = edges(normals, d, 0.0)
    rng = np.random.default_rng(3)
    ang = rng.uniform(0, 2 * np.pi, 5000)
    pts = np.column_stack([4.9 * np.cos(ang), 4.9 * np.sin(ang), rng.uniform(0, 3, 5000)])
    lab = partition(pts, p, v, np.array([0, 0, 1.5]), normals, d)
    edge_az = np.arctan2(p[:, 1], p[:, 0])  # edge j between walls j and j+1
    ref = np.empty(5000, dtype=int)
    for i, a in enumerate(ang):
        for j in range(n):
            lo, hi = edge_az[j - 1], edge_az[j]
            if (a - lo) % (2 * np.pi) < (hi - lo) % (2 * np.pi):
                ref[i] = j
    assert (lab == ref).mean() > 0.999


def test_cardinal_angle_and_numbering():
    n = 6
    step = 2 * np.pi / n
    phi = [np.array([0.2 + k * step for k in (3, 4, 5, 0, 1, 2)])]
    theta, num = cardinal_angle(phi, n)
    assert theta == pytest.approx(0.2) and list(num[0]) == [3, 4, 5, 0, 1, 2]
    theta, num = cardinal_angle([phi[0] + 0.5], n)  # beyond pi/N: renumbered
    assert -np.pi / n < theta <= np.pi / n and theta == pytest.approx(0.7 - step)


def test_wall_labels():
    assert wall_labels(8) == ["E", "NE", "N", "NW", "W", "SW", "S", "SE"]
    assert wall_labels(4) == ["E", "N", "W", "S"]
    assert wall_labels(6) == ["E", "NNE", "NNW", "W", "SSW", "SSE"]
    for n in range(3, 65):
        labels = wall_labels(n)
        assert len(set(labels)) == n


def test_axial_factor_signs():
    lean = np.radians(0.5)
    east = axial_factor(np.array([np.sin(lean), 0, np.cos(lean)]))
    assert east["hz_deg"] == pytest.approx(90.0) and east["dv_deg"] == pytest.approx(0.5)
    assert east["dl_mm_per_m"] == pytest.approx(1000 * np.tan(lean))
    north = axial_factor(np.array([0, np.sin(lean), np.cos(lean)]))
    assert north["hz_deg"] == pytest.approx(0.0)
    assert axial_factor(np.array([0.0, 0.0, 1.0]))["hz_deg"] is None


def test_panel_angles_signs():
    k = np.tan(np.radians(1.0))
    dn, ds = panel_angles(np.array([0.0, k, 1.0]))
    assert dn == pytest.approx(1.0) and ds == pytest.approx(0.0)  # leans inward with height
    assert panel_angles(np.array([0.0, -k, 1.0]))[1] == pytest.approx(180.0)  # overhang
    assert panel_angles(np.array([0.0, 0.0, -1.0])) == (0.0, None)


def test_pcse_of_the_prism_itself_is_zero_depth():
    n, r = 8, 6.0
    a, h = reference_prism(r, n)
    eta = np.arange(n)
    ang = 2 * np.pi * eta / n
    pts = np.column_stack([h * np.cos(ang), h * np.sin(ang), np.ones(n)])  # wall centres
    q = pcse(pts, eta, n, a, h)
    assert np.allclose(q[:, 2], 0) and np.allclose(q[:, 0], a * (2 * eta + 1) / 2) and np.allclose(q[:, 1], 1)
    # the unrolled perimeter is continuous: the vertex between walls eta and eta+1 has one x
    # seen from either wall (a (eta + 1)), on the prism (depth 0); the layout's middle is N a / 2
    va = 2 * np.pi * (eta + 0.5) / n
    vert = np.column_stack([r * np.cos(va), r * np.sin(va), np.zeros(n)])
    right, left = pcse(vert, eta, n, a, h), pcse(vert, (eta + 1) % n, n, a, h)
    assert np.allclose(right[:, 0], a * (eta + 1)) and np.allclose(left[:-1, 0], a * (eta[:-1] + 1))
    assert np.allclose(right[:, 2], 0, atol=1e-12) and np.allclose(left[:, 2], 0, atol=1e-12)
    assert np.mean(q[:, 0]) == pytest.approx(n * a / 2)


def test_edge_factors_of_known_edges():
    """Widen wall 0 by 2 cm to the right and push its right edge out by 1 cm: the factors say so."""
    n, r = 8, 6.0
    a, h = reference_prism(r, n)
    ang = 2 * np.pi * (np.arange(n) + 0.5) / n
    vert = np.column_stack([r * np.cos(ang), r * np.sin(ang), np.zeros(n)])  # vertex of edge (eta, eta+1)
    vert[0] += 0.02 * np.array([0, 1, 0]) + 0.01 * np.array([1, 0, 0])
    v = np.tile([0.0, 0.0, 1.0], (n, 1))
    f = edge_factors(vert, v, RefLine(0.0, 0.0), 0.5, n, a, h)
    assert f["dl_m"][0] == pytest.approx(0.02) and f["dm_m"][0] == pytest.approx(0.01)
    assert f["dz_right_m"][0] == pytest.approx(0.01) and f["dz_left_m"][0] == pytest.approx(0.0, abs=1e-12)
    assert f["dl_pct"][0] == pytest.approx(100 * 0.02 / a)
    assert f["delta_deg"][0] == pytest.approx(np.degrees(np.arctan(0.01 / h)))
    assert np.allclose(f["dl_m"][2:-1], 0, atol=1e-12)


@given(st.floats(-1e4, 1e4))
def test_wrap_deg(a):
    w = wrap_deg(a)
    assert -180 < w <= 180
    assert math.isclose((w - a) % 360, 0, abs_tol=1e-6) or math.isclose((w - a) % 360, 360, abs_tol=1e-6)


def test_rz_is_active():
    assert np.allclose(rz(np.pi / 2) @ [1, 0, 0], [0, 1, 0])


def test_a_window_under_a_transition_is_not_the_walls_end():
    """A wall's heights with a 0.6 m gap (a window) 0.5 m under its top at 10.5 m: read
    across gaps (the transition's reading), the edge is the top; the plain reading stops at
    the window's sill; either way down to the foot the same."""
    rng = np.random.default_rng(3)
    z = rng.uniform(7.0, 10.5, 40_000)
    z = z[(z < 9.4) | (z > 10.0)]
    through = half_density_edge(z, (8.5, 9.2), 11.5, through_gaps=True)
    plain = half_density_edge(z, (8.5, 9.2), 11.5)
    assert abs(through - 10.5) < 0.03 and abs(plain - 9.4) < 0.03, (through, plain)
    assert abs(half_density_edge(z, (8.0, 8.7), 6.0, through_gaps=True) - 7.0) < 0.03
    lone = np.concatenate([z, rng.uniform(10.9, 10.92, 3)])  # a few stray points are no continuation
    assert abs(half_density_edge(lone, (8.5, 9.2), 11.5, through_gaps=True) - 10.5) < 0.03
