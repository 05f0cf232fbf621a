"""Compiled per-point rules shared by the wall-plane fits and the final pass (internal).

Each function decides for one point what a numpy step decides for an array, with the same
arithmetic: :func:`wall_of` is ``_geometry.wedge_labels`` (spec 8), :func:`label_points` the
inlier rule of the wall planes (within the threshold of a fitted wall, on a patch that is not
thick and does not face away from it, away from the segment's ends; ``wall_planes`` and
``tower.Patches`` document why each), the patch cell is ``patches.cell_index``.
"""

from __future__ import annotations

import numpy as np

from analysis.core import jit as _jit
from analysis.detect.patches import cell_index

N_MOMENTS = 10  # count, sums x y z, second-moment sums xx xy xz yy yz zz (analysis.fit.moments)


@_jit.inline
def wall_of(x, y, z, divm, dive, wn, wd, s, pos):
    """The wedge of segment s the point lies in: between division planes q_{j-1} (positive)
    and q_j; the nearest wall plane when in none or in two. ``pos`` (N,) bool scratch."""
    n = divm.shape[1]
    for j in range(n):
        pos[j] = x * divm[s, j, 0] + y * divm[s, j, 1] + z * divm[s, j, 2] + dive[s, j] > 0
    lab, hits = 0, 0
    prev = pos[n - 1]
    for j in range(n):  # wedge j: q_{j-1} positive, q_j not (no modulo: an integer division per wall)
        here = pos[j]
        if prev and not here:
            if hits == 0:
                lab = j
            hits += 1
        prev = here
    if hits != 1:
        best = np.inf
        for j in range(n):
            dj = abs(x * wn[s, j, 0] + y * wn[s, j, 1] + z * wn[s, j, 2] + wd[s, j])
            if dj < best:
                best, lab = dj, j
    return lab


@_jit.inline
def add_moments(a, r, qx, qy, qz):
    """One point's MOMENT_KEYS into row ``r`` of ``a`` (R, >= 10): indexed in place, since a
    row view per point costs as much as the sums."""
    a[r, 0] += 1.0
    a[r, 1] += qx
    a[r, 2] += qy
    a[r, 3] += qz
    a[r, 4] += qx * qx
    a[r, 5] += qx * qy
    a[r, 6] += qx * qz
    a[r, 7] += qy * qy
    a[r, 8] += qy * qz
    a[r, 9] += qz * qz


@_jit.inline
def faces_like(px, py, pz, wx, wy, wz, cos_slack):
    """A patch normal (NaN: too sparse or too narrow to tell) agrees with a wall's normal: True
    when NaN or within the slack (float32 products, as ``wall_planes.surface_agrees``)."""
    dot = abs(np.float32(px) * np.float32(wx) + np.float32(py) * np.float32(wy) + np.float32(pz) * np.float32(wz))
    return not dot <= cos_slack


@_jit.inline
def surface_ok(x, y, z, wx, wy, wz, thr, patches, cos_slack):
    """The surface rule of a wall inlier (``tower.Patches``): its patch is not a thick one (not
    flat, and thicker than the inlier distance ``thr``) and does not face away from the wall
    (w); no patch: True. ``patches``: the ``Patches.arrays()`` tuple."""
    lo, size, dims, keys, index, normal, thick = patches
    pos = cell_index(x, y, z, lo, size, dims, keys, index)
    if pos < 0:
        return True
    if thick[pos] >= thr:
        return False
    return faces_like(normal[pos, 0], normal[pos, 1], normal[pos, 2], wx, wy, wz, cos_slack)


@_jit.inline
def off_ends(x, y, z, bot, top, s, margin):
    """Farther than ``margin`` from segment s's bottom and top planes (n, d)."""
    return (
        abs(x * bot[s, 0] + y * bot[s, 1] + z * bot[s, 2] + bot[s, 3]) > margin
        and abs(x * top[s, 0] + y * top[s, 1] + z * top[s, 2] + top[s, 3]) > margin
    )


@_jit.jit
def label_points(pts, start, stop, patches, walls, labels, reach, dist, mom):
    """Wall planes of one segment (index 0 of the tables): per point its wedge's distance
    ``dist``, ``reach`` (the wall when within the threshold of a fitted wall, else -1) and
    ``labels`` (the inlier's wall, else -1); the inliers' moments about ``shift`` per wall
    into ``mom`` (N, 10). ``patches``: the ``tower.Patches`` arrays (lo, size, dims, keys,
    normal, thickness; an empty ``keys`` applies no surface rule); ``walls``: (divm, dive, wn,
    wd, fitted, thr, bot, top, end_margin, cos_slack, shift), the segment's tables."""
    divm, dive, wn, wd, fitted, thr, bot, top, end_margin, cos_slack, shift = walls
    pos = np.empty(divm.shape[1], dtype=np.bool_)
    for i in range(start, stop):
        x, y, z = np.float64(pts[i, 0]), np.float64(pts[i, 1]), np.float64(pts[i, 2])
        lab = wall_of(x, y, z, divm, dive, wn, wd, 0, pos)
        d = abs(x * wn[0, lab, 0] + y * wn[0, lab, 1] + z * wn[0, lab, 2] + wd[0, lab])
        dist[i] = d
        labels[i] = -1
        reach[i] = -1
        if d >= thr or not fitted[0, lab]:
            continue
        reach[i] = lab
        if not surface_ok(x, y, z, wn[0, lab, 0], wn[0, lab, 1], wn[0, lab, 2], thr, patches, cos_slack):
            continue
        if not off_ends(x, y, z, bot, top, 0, end_margin):
            continue
        labels[i] = lab
        add_moments(mom, lab, x - shift[0], y - shift[1], z - shift[2])
