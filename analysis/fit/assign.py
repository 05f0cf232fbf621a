"""Assign once: every prepared point to its segment, wall and cell, in one pass (spec 3, 8, 13, 19).

The tower, the segments and the wall planes are found on a bounded sample of the cloud (a
plane fit needs a few hundred thousand points to be exact to the noise). What needs every
point is the last step: the partition of each segment by its actual edges (spec 8), the
inliers of the final least squares (a fitted wall's points within its threshold, on a patch
facing like it, away from its ends) and their moments per cell (:mod:`analysis.fit.moments`). That
is one compiled loop over the points, on both cores, accumulating into a dense grid of
(segment, wall, section row, column) cells; it replaces a dozen numpy passes per segment.

The loop makes the same decisions as the numpy steps it replaces (``Tower.inside``,
``Segmentation.assign``, ``partition``, ``surface_agrees``, ``away_from_ends``), so a cloud
small enough to be its own sample gets the same partition and inliers either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core import jit as _jit
from analysis.detect.tower import BELOW_M, Tower, inside_point
from analysis.fit.kernels import add_moments, off_ends, surface_ok, wall_of
from analysis.fit.moments import CELL_M, MOMENT_KEYS, SLAB_KEYS, SegmentMoments
from analysis.fit.wall_planes import END_SLACK_M, SURFACE_SLACK_DEG, panel_corners

COL_MARGIN_M = 0.5  # the column grid reaches this far beyond a panel's edges (inliers hug the edges)
MAX_COLS = 4096  # 1 km of wall at 0.25 m: a larger grid is a wrong plane, clipped
DENSE_BYTES = 64 << 20  # the cell grid of one pass, all threads: beyond this the pass runs in blocks
_WIDTH = len(MOMENT_KEYS) + len(SLAB_KEYS)


@dataclass(frozen=True)
class Plan:
    """What the pass needs, as flat arrays (S segments, N walls, B tower bands, K_s section
    rows of segment s, C columns): see :func:`plan`."""

    band_z: np.ndarray
    band_c: np.ndarray
    band_a: np.ndarray
    dirs: np.ndarray
    z_floor: float
    z_lo: float
    z_hi: float
    trans: np.ndarray
    divm: np.ndarray
    dive: np.ndarray
    wn: np.ndarray
    wd: np.ndarray
    fitted: np.ndarray
    thr: np.ndarray
    bot: np.ndarray
    top: np.ndarray
    end_margin: np.ndarray
    shift: np.ndarray
    tdir: np.ndarray
    u0: np.ndarray
    ncols: int
    heights: np.ndarray
    hoff: np.ndarray
    goff: np.ndarray
    thick_half: float
    patches: tuple  # tower.Patches.arrays()

    @property
    def cells(self) -> int:
        return int(self.goff[-1])

    @property
    def tables(self) -> tuple:
        """The pass's tables as the compiled code takes them: the tower's bands, the
        segments' planes and rules, the cell grid."""
        tower = (self.band_z, self.band_c, self.band_a, self.dirs, self.z_floor)
        segments = (
            self.z_lo,
            self.z_hi,
            self.trans,
            self.divm,
            self.dive,
            self.wn,
            self.wd,
            self.fitted,
            self.thr,
            self.bot,
            self.top,
            self.end_margin,
            self.shift,
            self.tdir,
            self.u0,
        )
        grid = (self.ncols, self.heights, self.hoff, self.goff, self.thick_half)
        return tower, segments, grid


def _plane4(plane) -> np.ndarray:
    n, d = plane
    return np.r_[np.asarray(n, dtype=float), float(d)]


def plan(tower: Tower, bounds: np.ndarray, trans_planes: list, segments: list[dict], thickness: float) -> Plan:
    """The pass's tables. ``segments``: per segment a dict of ``divm`` (N, 3) and ``dive`` (N,)
    (division planes, spec 8), ``normals`` (N, 3), ``d`` (N,), ``fitted`` (N,), ``threshold``,
    ``bottom``/``top`` planes (n, d), ``shift`` (3,) (the moments' origin), ``heights`` (K,) and
    ``z_mid``."""
    n = tower.n_sides
    t = np.cross([0.0, 0.0, 1.0], np.stack([s["normals"] for s in segments]))
    t /= np.linalg.norm(t, axis=2, keepdims=True)
    u0, widths = [], []
    for i, s in enumerate(segments):
        corners = panel_corners(s["normals"], s["d"], s["bottom"], s["top"], s["z_mid"])  # (N, 4, 3)
        u = np.einsum("nkj,nj->nk", corners - s["shift"], t[i])
        lo, hi = np.nanmin(u, axis=1) - COL_MARGIN_M, np.nanmax(u, axis=1) + COL_MARGIN_M
        lo = np.where(np.isfinite(lo), lo, -COL_MARGIN_M)
        u0.append(lo)
        widths.append(np.where(np.isfinite(hi - lo), hi - lo, 2 * COL_MARGIN_M))
    ncols = int(np.clip(np.ceil(np.max(widths) / CELL_M), 1, MAX_COLS))
    k = np.array([len(s["heights"]) for s in segments], dtype=np.int64)
    return Plan(
        band_z=np.ascontiguousarray(tower.band_z, dtype=float),
        band_c=np.ascontiguousarray(tower.band_centre, dtype=float),
        band_a=np.ascontiguousarray(tower.band_apothem, dtype=float).reshape(-1, 1),
        dirs=np.ascontiguousarray(tower.directions()),
        z_floor=float(tower.z_lo - BELOW_M),
        z_lo=float(bounds[0]),
        z_hi=float(bounds[-1]),
        trans=np.array([_plane4(p) for p in trans_planes], dtype=float).reshape(-1, 4),
        divm=np.stack([s["divm"] for s in segments]).astype(float),
        dive=np.stack([s["dive"] for s in segments]).astype(float),
        wn=np.stack([s["normals"] for s in segments]).astype(float),
        wd=np.stack([s["d"] for s in segments]).astype(float),
        fitted=np.stack([s["fitted"] for s in segments]).astype(np.bool_),
        thr=np.array([s["threshold"] for s in segments], dtype=float),
        bot=np.stack([_plane4(s["bottom"]) for s in segments]),
        top=np.stack([_plane4(s["top"]) for s in segments]),
        end_margin=np.array([s["threshold"] + END_SLACK_M for s in segments], dtype=float),
        shift=np.stack([s["shift"] for s in segments]).astype(float),
        tdir=np.ascontiguousarray(t),
        u0=np.stack(u0),
        ncols=ncols,
        heights=np.concatenate([np.asarray(s["heights"], dtype=float) for s in segments]),
        hoff=np.r_[0, np.cumsum(k)].astype(np.int64),
        goff=np.r_[0, np.cumsum(k * n * ncols)].astype(np.int64),
        thick_half=0.5 * float(thickness),
        patches=tower.patches.arrays(),
    )


@_jit.inline
def _add(a, r, qx, qy, qz, in_slab):
    """One point's moments (MOMENT_KEYS, then SLAB_KEYS when in its row's slab) into cell row ``r``."""
    add_moments(a, r, qx, qy, qz)
    if in_slab:
        a[r, 10] += 1.0
        a[r, 11] += qx
        a[r, 12] += qy
        a[r, 13] += qx * qx
        a[r, 14] += qx * qy
        a[r, 15] += qy * qy


@_jit.inline
def _segment_of(x, y, z, trans):
    """The segment of a point: how many transition planes it lies above."""
    s = 0
    for t in range(trans.shape[0]):
        if x * trans[t, 0] + y * trans[t, 1] + z * trans[t, 2] + trans[t, 3] >= 0:
            s += 1
    return s


@_jit.inline
def _cell_of(s, lab, qx, qy, qz, z, tdir, u0, grid):
    """(the point's cell index in the pass's grid, its section row) of wall ``lab`` of segment
    ``s``: the column along the wall (CELL_M), the row of the nearest section height."""
    ncols, heights, hoff, goff, _ = grid
    u = qx * tdir[s, lab, 0] + qy * tdir[s, lab, 1] + qz * tdir[s, lab, 2]
    col = min(max(np.int64(np.floor((u - u0[s, lab]) / CELL_M)), 0), ncols - 1)
    k_s = hoff[s + 1] - hoff[s]
    row = 0
    if k_s > 1:
        step = heights[hoff[s] + 1] - heights[hoff[s]]
        row = min(max(np.int64(np.rint((z - heights[hoff[s]]) / step)), 0), k_s - 1)
    return goff[s] + (lab * k_s + row) * ncols + col, row


@_jit.jit
def _pass(pts, start, stop, tower, segments, grid, patches, cos_slack, g_lo, acc, part, used, count_parts):
    """Points ``start..stop`` of the tower: their segment and wall (spec 8), counted in
    ``part``; the final inliers' moments (and slab moments) into the cells ``g_lo..`` of
    ``acc`` (spec 3, 19)."""
    band_z, band_c, band_a, dirs, z_floor = tower
    z_lo, z_hi, trans, divm, dive, wn, wd, fitted, thr, bot, top, end_margin, shift, tdir, u0 = segments
    heights, hoff, thick_half = grid[1], grid[2], grid[4]
    pos = np.empty(divm.shape[1], dtype=np.bool_)
    g_hi = g_lo + acc.shape[0]
    for i in range(start, stop):
        x, y, z = np.float64(pts[i, 0]), np.float64(pts[i, 1]), np.float64(pts[i, 2])
        if z < z_lo or z > z_hi or not inside_point(x, y, z, band_z, band_c, band_a, dirs, z_floor):
            continue
        s = _segment_of(x, y, z, trans)
        lab = wall_of(x, y, z, divm, dive, wn, wd, s, pos)
        if count_parts:
            used[s] += 1
            part[s, lab] += 1
        if not fitted[s, lab]:
            continue
        if abs(x * wn[s, lab, 0] + y * wn[s, lab, 1] + z * wn[s, lab, 2] + wd[s, lab]) >= thr[s]:
            continue
        if not surface_ok(x, y, z, wn[s, lab, 0], wn[s, lab, 1], wn[s, lab, 2], thr[s], patches, cos_slack):
            continue
        if not off_ends(x, y, z, bot, top, s, end_margin[s]):
            continue
        qx, qy, qz = x - shift[s, 0], y - shift[s, 1], z - shift[s, 2]
        g, row = _cell_of(s, lab, qx, qy, qz, z, tdir, u0, grid)
        if g < g_lo or g >= g_hi:
            continue
        _add(acc, g - g_lo, qx, qy, qz, abs(z - heights[hoff[s] + row]) <= thick_half)


def _block(points: np.ndarray, p: Plan, g_lo: int, g_hi: int, count_parts: bool):
    s_count, n = p.wn.shape[:2]
    cos_slack = float(np.float32(np.cos(np.radians(SURFACE_SLACK_DEG))))
    tables = p.tables

    def one(start: int, stop: int):
        acc = np.zeros((g_hi - g_lo, _WIDTH))
        part = np.zeros((s_count, n), dtype=np.int64)
        used = np.zeros(s_count, dtype=np.int64)
        _pass(points, start, stop, *tables, p.patches, cos_slack, g_lo, acc, part, used, count_parts)
        return acc, part, used

    parts = _jit.run(one, _jit.ranges(len(points)))
    return (sum(r[0] for r in parts), sum(r[1] for r in parts), sum(r[2] for r in parts))


@dataclass(frozen=True)
class Assigned:
    """Per segment the inliers' cell moments; the points the partition gives each wall (S, N);
    the points of each segment (S,)."""

    moments: list
    part: np.ndarray
    used: np.ndarray


def assign(points: np.ndarray, p: Plan) -> Assigned:
    """The pass over ``points`` (M, 3) (float32 or float64, centred), in blocks of cells that
    keep its grid within DENSE_BYTES."""
    pts = np.ascontiguousarray(points)
    per_cell = _WIDTH * 8 * _jit.threads()
    block = max(1, DENSE_BYTES // per_cell)
    acc = []
    part = used = None
    for g_lo in range(0, max(p.cells, 1), block):
        a, pa, us = _block(pts, p, g_lo, min(g_lo + block, p.cells), count_parts=g_lo == 0)
        acc.append(a)
        if g_lo == 0:
            part, used = pa, us
    grid = np.concatenate(acc) if len(acc) > 1 else acc[0]
    return Assigned(moments=_segment_moments(grid, p), part=part, used=used)


def _segment_moments(grid: np.ndarray, p: Plan) -> list[SegmentMoments]:
    """The occupied cells of every segment, in (wall, row, column) order."""
    s_count, n = p.wn.shape[:2]
    out = []
    for s in range(s_count):
        k_s = int(p.hoff[s + 1] - p.hoff[s])
        g = grid[p.goff[s] : p.goff[s + 1]]
        occ = np.flatnonzero(g[:, 0] > 0)
        out.append(
            SegmentMoments(
                shift=p.shift[s].copy(),
                wall=occ // (k_s * p.ncols),
                row=(occ // p.ncols) % k_s,
                moments=g[occ, : len(MOMENT_KEYS)].copy(),
                slab=g[occ, len(MOMENT_KEYS) :].copy(),
                n_sides=n,
                heights=p.heights[p.hoff[s] : p.hoff[s + 1]].copy(),
            )
        )
    return out
