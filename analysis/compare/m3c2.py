"""Distances that measure the tower, not the sampling: M3C2 (Lague et al. 2013) through
py4dgeo, on core points on the sparser cloud's walls (spec 15).

Core points sit on a regular grid of the sparser analysis's unrolled walls (PCSE, CORE_CELL_M
cells): each cell's wall inliers give one core point, their centroid, with the fitted wall
plane's outward normal; a cell whose points are off the plane (a bulge beyond the inlier
distance, a broken corner) gives the centroid of its points with their own plane's normal. A
cell is left out where its cylinder would reach another surface (a cell within its reach is
missing or at another depth: the wall's edges, a window's reveal, a ledge), because the two
scans sample such a mix differently and it reads as a change. B is brought into A's frame by
the registration (:mod:`analysis.compare.registration`) first, so the distance is B - A
along the outward normal: positive where B lies outside A. Every core point's level of
detection at 95 % adds the registration's covariance, propagated to that point and normal,
to Lague's spread terms:

    LoD95 = t_0.975(nu) sqrt(s_A^2 / n_A + s_B^2 / n_B + sigma_reg^2)

with nu the Welch-Satterthwaite degrees of freedom (1.96 for many points; see
:func:`level_of_detection`), and a core point is significant where |d| > LoD95.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from analysis.compare.registration import Registration
from analysis.derive.unroll import unroll
from analysis.results import Report

CORE_CELL_M = 0.25  # spec 15: the core points' grid on the unrolled walls
MIN_CELL_POINTS = 5  # a cell gives a core point from at least this many of the sparser cloud's points
# the cylinder holds about this many of the sparser cloud's points (Lague: 20-50 for a stable
# mean), within [half a cell (cylinders of neighbouring core points do not overlap), MAX_RADIUS_M]
CYLINDER_POINTS = 50
MAX_RADIUS_M = 0.5
MAX_DEPTH_M = 0.10  # the cylinder's half-length: five ALS noise sigmas, less than a window's reveal
LOD_Z = 1.96  # the level of detection at 95 % for many points (the t quantile's limit)
LOD_LEVEL = 0.975  # the two-sided 95 % quantile
FLAT_RATIO = 0.2  # a cell's own plane: smallest over middle eigenvalue below this, else no normal
# a cell is on its wall (its core point the inliers' centroid, the wall plane's normal) when at
# least this share of its points are inliers: ALS noise of 2 cm puts 13 % of a plane's points
# beyond a 3 cm inlier distance
MIN_INLIER_SHARE = 0.5
# a core point is left out where a cell within its cylinder's reach lies this much deeper or
# higher than its own (m): a window's reveal, a ledge, the next wall beyond a corner, which the
# two scans sample differently (they flag 21 % of such cells on the demo TLS/ALS pair, against
# 5.6 % of the rest). A smooth bulge of 1 cm over 2 m changes by 1.25 mm per cell.
DEPTH_STEP_M = 0.015


@dataclass(frozen=True)
class CorePoints:
    """The core points (K) in A's frame F0: position and outward unit normal (K, 3); the
    segment (1-based) and wall (eta) each lies on; its cell of the sparser analysis's PCSE
    grid (column, row) and that cell's centre (x_pcse, y_pcse, m); ``on_wall``: its normal is
    the fitted wall plane's (else the cell's own plane)."""

    xyz: np.ndarray
    normal: np.ndarray
    segment: np.ndarray
    eta: np.ndarray
    col: np.ndarray
    row: np.ndarray
    x_pcse: np.ndarray
    y_pcse: np.ndarray
    on_wall: np.ndarray
    density: float  # the sparser cloud's points per m^2 of wall (median over its cells)
    radius_m: float  # the cylinders' radius
    mixed: int  # cells left out: a cylinder there would meet another surface


@dataclass(frozen=True)
class Distances:
    """M3C2 at every core point: ``distance`` (K,) B - A along the normal (m, NaN where a
    cylinder holds no point of one cloud), ``lod95`` (K,), ``random`` (K,) the sigma of the
    spread terms alone, ``registration`` (K,) the registration's sigma there, ``significant``
    (K,), the cylinder radius and half-length (m), and which cloud the core points are on."""

    core: CorePoints
    distance: np.ndarray
    lod95: np.ndarray
    random: np.ndarray
    registration: np.ndarray
    significant: np.ndarray
    radius_m: float
    depth_m: float
    sparse: str


def _thresholds(report: Report) -> np.ndarray:
    """The wall inlier distance (m) of every segment, as the analysis used it."""
    thr = report.preprocessing.get("ransac_threshold_m") or [0.03] * len(report.segments)
    return np.array([t if t is not None else 0.03 for t in thr], dtype=float)


def _grouped(keys: np.ndarray):
    """(order, starts, unique keys) of points grouped by an int64 key."""
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]]) if len(k) else np.zeros(0, dtype=np.int64)
    return order, starts, k[starts]


def _cells(pts: np.ndarray, inlier: np.ndarray, order: np.ndarray, starts: np.ndarray) -> dict:
    """Per cell (group): the count of its points and of its wall inliers, the centroid of
    each, and its points' own plane: unit normal and flatness (smallest over middle
    eigenvalue). Sums one coordinate product at a time, so memory stays O(points)."""
    q, w = pts[order], inlier[order].astype(float)
    count = np.diff(np.r_[starts, len(q)]).astype(float)
    n_in = np.add.reduceat(w, starts)
    mean = np.add.reduceat(q, starts, axis=0) / count[:, None]
    mean_in = np.add.reduceat(q * w[:, None], starts, axis=0) / np.maximum(n_in, 1.0)[:, None]
    d = q - np.repeat(mean, count.astype(int), axis=0)
    cov = np.empty((len(starts), 3, 3))
    for a, b in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        cov[:, a, b] = cov[:, b, a] = np.add.reduceat(d[:, a] * d[:, b], starts) / count
    ev, v = np.linalg.eigh(cov)
    return {
        "count": count,
        "n_in": n_in,
        "mean": mean,
        "mean_in": mean_in,
        "normal": v[:, :, 0],
        "flat": ev[:, 0] / np.maximum(ev[:, 1], 1e-18),
    }


def _clean(keys: np.ndarray, depth: np.ndarray, ring: int) -> np.ndarray:
    """(C,) the cells whose every neighbour within ``ring`` cells (on the same wall) holds a
    core point at a depth within DEPTH_STEP_M of theirs: a cylinder there meets one surface.
    ``keys`` sorted cell keys (:func:`_cell_key`), ``depth`` their centroids' offsets (m)."""
    ok = np.ones(len(keys), dtype=bool)
    for dc in range(-ring, ring + 1):
        for dr in range(-ring, ring + 1):
            want = keys + (dc << 20) + dr
            at = np.clip(np.searchsorted(keys, want), 0, max(len(keys) - 1, 0))
            found = keys[at] == want if len(keys) else np.zeros(0, bool)
            ok &= found & (np.abs(depth[at] - depth) <= DEPTH_STEP_M)
    return ok


def _cell_key(segment: np.ndarray, eta: np.ndarray, col: np.ndarray, row: np.ndarray) -> np.ndarray:
    """One int64 per cell: the wall in the high bits, then the column and the row (20 bits each)."""
    return ((segment.astype(np.int64) * 1024 + eta) << 40) + ((col + 2**19) << 20) + (row + 2**19)


def core_points(points: np.ndarray, report: Report, to_a=None, turn=None, radius: float | None = None) -> CorePoints:
    """The core points of the sparser cloud ``points`` (M, 3, its own frame F0) analysed as
    ``report``: one per PCSE cell (module docstring) where the cylinders of ``radius`` (m;
    None: :func:`cylinder_radius` of the cloud's density) meet one surface. ``to_a``/``turn``
    map its points and directions into A's frame (None: it is A)."""
    u = unroll(points, report)
    col = np.floor(u.xyz[:, 0] / CORE_CELL_M).astype(np.int64)
    row = np.floor(u.xyz[:, 1] / CORE_CELL_M).astype(np.int64)
    pts = np.asarray(points, dtype=float)[u.source]
    planes = np.array([[w.plane for w in s.walls] for s in report.segments], dtype=float)  # (S, N, 4)
    plane = planes[u.segment - 1, u.eta]
    inlier = np.abs(np.einsum("ij,ij->i", pts, plane[:, :3]) + plane[:, 3]) < _thresholds(report)[u.segment - 1]
    order, starts, keys = _grouped(_cell_key(u.segment, u.eta, col, row))
    first = order[starts]
    cells = _cells(pts, inlier, order, starts)
    seg, eta = u.segment[first], u.eta[first]
    wall_n, wall_d = planes[seg - 1, eta, :3], planes[seg - 1, eta, 3]
    on = (cells["n_in"] >= MIN_CELL_POINTS) & (cells["n_in"] >= MIN_INLIER_SHARE * cells["count"])
    off = ~on & (cells["count"] >= MIN_CELL_POINTS) & (cells["flat"] < FLAT_RATIO)
    centroid = np.where(on[:, None], cells["mean_in"], cells["mean"])  # the inliers' where the wall is seen
    depth = np.einsum("ij,ij->i", centroid, wall_n) + wall_d
    density = float(np.median(cells["n_in"][on])) / CORE_CELL_M**2 if on.any() else 0.0
    r = cylinder_radius(density) if radius is None else radius
    core = on | off
    clean = np.zeros(len(keys), dtype=bool)
    clean[core] = _clean(keys[core], depth[core], max(1, int(np.ceil(r / CORE_CELL_M))))
    own = cells["normal"] * np.where(np.einsum("ij,ij->i", cells["normal"], wall_n) < 0, -1.0, 1.0)[:, None]
    xyz = centroid[clean]
    normal = np.where(on[:, None], wall_n, own)[clean]
    if to_a is not None:
        xyz, normal = to_a(xyz), turn(normal)
    c, rw = col[first][clean], row[first][clean]
    return CorePoints(
        xyz=xyz,
        normal=normal / np.linalg.norm(normal, axis=1, keepdims=True),
        segment=seg[clean],
        eta=eta[clean],
        col=c,
        row=rw,
        x_pcse=(c + 0.5) * CORE_CELL_M,
        y_pcse=(rw + 0.5) * CORE_CELL_M,
        on_wall=on[clean],
        density=density,
        radius_m=r,
        mixed=int((core & ~clean).sum()),
    )


def cylinder_radius(density: float) -> float:
    """The radius (m) that holds about CYLINDER_POINTS points of a cloud of ``density`` (per
    m^2), within [CORE_CELL_M / 2, MAX_RADIUS_M]."""
    r = np.sqrt(CYLINDER_POINTS / (np.pi * max(density, 1e-9)))
    return float(np.clip(r, CORE_CELL_M / 2, MAX_RADIUS_M))


def _py4dgeo():
    """py4dgeo (the field's M3C2: its KD-tree and cylinder search; imported only for a
    comparison), its logging made ours: on import it logs every step to stdout and appends to a
    ``py4dgeo.log`` in the working directory; its warnings go to the service's log instead."""
    import py4dgeo

    log = logging.getLogger("py4dgeo")
    for handler in log.handlers[:]:
        handler.close()
        log.removeHandler(handler)
    log.setLevel(logging.WARNING)
    log.propagate = True
    return py4dgeo


def level_of_detection(unc, sig_reg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the spread terms' variance, LoD95) (K,) of py4dgeo's per-core-point ``unc`` (spread,
    num_samples of each cloud) and the registration's sigma: Lague's form, with the Student t
    quantile of the Welch-Satterthwaite degrees of freedom in place of 1.96 (as CloudCompare's
    M3C2 for small samples: a cylinder of 20 points has a spread known to 16 %, which a
    normal quantile would let flag 6.5 % of unchanged core points instead of 5 %)."""
    from scipy.stats import t as student

    n1, n2 = unc["num_samples1"].astype(float), unc["num_samples2"].astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = unc["spread1"] ** 2 / n1, unc["spread2"] ** 2 / n2
        total = r1 + r2 + sig_reg**2
        dof = total**2 / (r1**2 / (n1 - 1) + r2**2 / (n2 - 1))
        quantile = student.ppf(LOD_LEVEL, np.where(np.isfinite(dof) & (dof > 1), dof, 1.0))
    return r1 + r2, quantile * np.sqrt(total)


def m3c2(centred_a: np.ndarray, centred_b: np.ndarray, core: CorePoints, reg: Registration, sparse: str) -> Distances:
    """M3C2 (py4dgeo) from A to B at ``core``, both clouds (M, 3) in A's frame about the
    registration's centre (P'_min: py4dgeo's KD-tree then works near the origin); LoD95 with
    the registration's covariance (module docstring)."""
    py4dgeo = _py4dgeo()
    radius = core.radius_m
    epochs = (py4dgeo.Epoch(np.ascontiguousarray(centred_a)), py4dgeo.Epoch(np.ascontiguousarray(centred_b)))
    algo = py4dgeo.M3C2(
        epochs=epochs,
        corepoints=np.ascontiguousarray(core.xyz - reg.centre),
        corepoint_normals=np.ascontiguousarray(core.normal),
        cyl_radius=radius,
        max_distance=MAX_DEPTH_M,
    )
    dist, unc = algo.run()
    sig_reg = reg.normal_sigma(core.xyz, core.normal)
    rand2, lod = level_of_detection(unc, sig_reg)
    ok = np.isfinite(dist) & np.isfinite(lod) & (unc["num_samples1"] > 1) & (unc["num_samples2"] > 1)
    dist, lod = np.where(ok, dist, np.nan), np.where(ok, lod, np.nan)
    return Distances(
        core=core,
        distance=dist,
        lod95=lod,
        random=np.sqrt(np.where(ok, rand2, np.nan)),
        registration=sig_reg,
        significant=ok & (np.abs(dist) > lod),
        radius_m=radius,
        depth_m=MAX_DEPTH_M,
        sparse=sparse,
    )
