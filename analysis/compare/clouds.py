"""The clouds of a comparison (spec 15): registration, M3C2 with its level of detection, the
patches that changed, spec 15's point-to-plane C2C and the paper's ``c2c_nn``, in one call.

:func:`compare_clouds` is the only path: the comparison job and ``hbim-symmetry compare``
both come here (through :mod:`service.runs.comparison`). The clouds are the analyses' own
(read through each analysis's voxel grid and roi); they are centred and moved in place, so
the caller hands over arrays it does not need again (memory: the two grids plus the search
trees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.compare.c2c import (
    C2C_MAX_POINTS,
    C2C_NEIGHBOURS,
    C2C_SEED,
    CloudDistances,
    c2c_nn,
    point_to_plane,
    sample_of,
    truncated_stats,
)
from analysis.compare.m3c2 import CORE_CELL_M, LOD_Z, Distances, core_points, m3c2
from analysis.compare.params import MIN_PATCH_M2, THRESHOLD_M
from analysis.compare.patches import Patch, Summary, patches_and_summaries
from analysis.compare.registration import PARAMETERS, Registration, register
from analysis.derive.orient import wall_labels
from analysis.results import Report

# the core points are found on at most this many of the sparser cloud's points (a seeded
# sample): 2M points on the demo tower's ~1500 m^2 of wall are ~80 per 0.25 m cell, far more
# than MIN_CELL_POINTS; finding them costs ~1.5 s and ~0.45 GB (at 4M it was 0.9 GB, the
# comparison's peak)
CORE_MAX_POINTS = 2_000_000
# the point-to-plane C2C fits its planes to at most this many of the denser cloud's points:
# at the demo TLS's 1 cm grid the 20 neighbours then span ~8 cm, and the tree takes ~3 s
PLANE_MAX_POINTS = 4_000_000
# M3C2 searches at most this many points of each cloud (a seeded sample): py4dgeo builds its
# KD-tree at ~0.45 s per million points, single-threaded; 4M points on the demo tower's walls
# still put ~100 of them in a cylinder of the smallest radius (CORE_CELL_M / 2)
M3C2_MAX_POINTS = 4_000_000
# the JSON lists at most this many patches (largest first); the rest are counted
MAX_PATCHES_LISTED = 200


@dataclass(frozen=True)
class CloudComparison:
    """What the clouds of two analyses say: the registration, the M3C2 distances, their
    patches and per-wall/segment summaries, the C2C distances (point-to-plane, sparser cloud's
    sample) and the paper's nearest-neighbour statistics, and what the user must know."""

    registration: Registration
    distances: Distances
    patches: list[Patch]
    walls: list[Summary]
    segments: list[Summary]
    c2c: CloudDistances
    c2c_nn: dict
    min_patch_m2: float
    warnings: list[dict]

    def reported_patches(self) -> list[Patch]:
        """The patches of at least ``min_patch_m2``: the BCF topics, the outlined ones."""
        return [p for p in self.patches if p.area_m2 >= self.min_patch_m2 - 1e-12]

    def to_dict(self) -> dict:
        """What comparison.json gains from the clouds: ``registration``, ``m3c2``,
        ``cloud_to_cloud`` (spec 15's point-to-plane C2C), ``c2c_nn`` (the paper's statistic)
        and ``cloud_warnings``."""
        return {
            "registration": self.registration.to_dict(),
            "m3c2": self.m3c2_dict(),
            "cloud_to_cloud": {**self.c2c.stats, "method": "point_to_plane", "neighbours": C2C_NEIGHBOURS},
            "c2c_nn": {**self.c2c_nn, "method": "nearest_neighbour_subsampled"},
            "cloud_warnings": list(self.warnings),
        }

    def m3c2_dict(self) -> dict:
        """comparison.json's ``m3c2``."""
        d = self.distances
        ok = np.isfinite(d.distance)
        big = self.reported_patches()
        return {
            "core_points": int(len(d.distance)),
            "cells_left_out": int(d.core.mixed),
            "measured": int(ok.sum()),
            "core_cell_m": CORE_CELL_M,
            "cylinder_radius_m": d.radius_m,
            "max_depth_m": d.depth_m,
            "core_points_on": d.sparse,
            "median_m": _stat(np.median, d.distance[ok]),
            "mean_abs_m": _stat(np.mean, np.abs(d.distance[ok])),
            "lod95_median_m": _stat(np.median, d.lod95[ok]),
            "registration_sigma_median_m": _stat(np.median, d.registration[ok]),
            "significant_fraction": float(d.significant[ok].mean()) if ok.any() else 0.0,
            "significant_area_m2": float(d.significant.sum()) * CORE_CELL_M**2,
            "lod_z": LOD_Z,
            "min_patch_m2": self.min_patch_m2,
            "patches": [p.to_dict() for p in big[:MAX_PATCHES_LISTED]],
            "patches_listed": min(len(big), MAX_PATCHES_LISTED),
            "patches_total": len(self.patches),
            "per_wall": [w.to_dict() for w in self.walls],
            "per_segment": [s.to_dict() for s in self.segments],
        }


def _stat(fn, values: np.ndarray):
    return float(fn(values)) if values.size else None


def _outward(report: Report, centre: np.ndarray):
    """outward(q) (K, 3): the horizontal direction from A's axis (its segments' axis lines,
    by height) to each point q (A's frame, about ``centre``)."""
    z = np.array([[s.z_bottom_m, s.z_top_m] for s in report.segments]) - centre[2]
    bots = np.array([s.axis.bottom for s in report.segments], dtype=float) - centre
    dirs = np.array([s.axis.direction for s in report.segments], dtype=float)

    def outward(q: np.ndarray) -> np.ndarray:
        i = np.clip(np.searchsorted(z[:, 1], q[:, 2]), 0, len(z) - 1)
        t = (q[:, 2] - bots[i, 2]) / dirs[i, 2]
        r = q - (bots[i] + t[:, None] * dirs[i])
        r[:, 2] = 0.0
        return r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)

    return outward


def _plane_c2c(sparse_q, dense_q, sparse: str, ra: Report, centre, threshold_m: float, seed: int):
    """Spec 15's C2C of a sample of the sparser cloud against the denser's local planes, both
    centred in A's frame; the points returned in A's frame F0."""
    from scipy.spatial import cKDTree

    q = sample_of(sparse_q, C2C_MAX_POINTS, seed)
    ref = sample_of(dense_q, PLANE_MAX_POINTS, seed + 1)
    tree = cKDTree(ref, balanced_tree=False, compact_nodes=False)

    def neighbours(x, k):
        dist, idx = tree.query(x, k=k, workers=-1)
        return ref[idx], dist[:, 0]

    d = point_to_plane(q, neighbours, _outward(ra, centre), 1.0 if sparse == "b" else -1.0, threshold_m)
    return CloudDistances(q + centre, d, sparse, truncated_stats(d, threshold_m, sparse))


def _warnings(reg: Registration, ra: Report, rb: Report) -> list[dict]:
    out = []
    if reg.unconstrained:
        sig = np.sqrt(np.diag(reg.covariance))
        named = ", ".join(
            f"{n} (sigma {sig[PARAMETERS.index(n)] * (1000 if 'translation' in n else 57.29578):.2f}"
            f" {'mm' if 'translation' in n else 'deg'})"
            for n in reg.unconstrained
        )
        out.append(
            {
                "code": "registration_unconstrained",
                "message": f"the matched walls do not constrain {named}: the registration keeps the paper's "
                "transform there, with its sigma; distances along the walls' normals are barely affected.",
            }
        )
    excluded = [r for r in reg.residuals if not r.used]
    if excluded:
        names = ", ".join(f"segment {r.segment} wall {r.label}" for r in excluded[:8])
        out.append(
            {
                "code": "walls_moved",
                "message": f"{len(excluded)} wall(s) disagree with the rigid motion of the rest beyond chance and "
                f"are left out of the registration (changed between the scans?): {names}"
                + (" ..." if len(excluded) > 8 else ""),
            }
        )
    if ra.tower_id != rb.tower_id:
        out.append(
            {
                "code": "tower_ids_differ",
                "message": f"the analyses have different tower ids ({ra.tower_id!r}, {rb.tower_id!r}): the BCF "
                "topics name A's walls, whose GlobalIds B's model does not share.",
            }
        )
    return out


def compare_clouds(
    pa: np.ndarray,
    ra: Report,
    pb: np.ndarray,
    rb: Report,
    *,
    threshold_m: float = THRESHOLD_M,
    min_patch_m2: float = MIN_PATCH_M2,
    seed: int = C2C_SEED,
) -> CloudComparison:
    """Registration, M3C2, patches and C2C of clouds ``pa``, ``pb`` (M, 3, each analysis's F0)
    analysed as ``ra``, ``rb`` (see the module; the arrays are moved in place).
    PairError (``bad_pair``) when the analyses' walls agree with no rigid motion."""
    reg = register(ra, rb)
    nn = c2c_nn(pa, ra, pb, rb, threshold_m=threshold_m, seed=seed, max_points=C2C_MAX_POINTS).stats
    if pb is pa:  # a cloud against itself: two arrays to move
        pb = pa.copy()
    sparse = "a" if len(pa) <= len(pb) else "b"
    if sparse == "a":
        core = core_points(sample_of(pa, CORE_MAX_POINTS, seed), ra)
    else:
        core = core_points(sample_of(pb, CORE_MAX_POINTS, seed), rb, to_a=reg.apply, turn=reg.turn)
    c = reg.centre
    pa -= c
    reg.centre_in_place(pb)  # B in A's frame, about A's P'_min
    dist = m3c2(sample_of(pa, M3C2_MAX_POINTS, seed + 2), sample_of(pb, M3C2_MAX_POINTS, seed + 3), core, reg, sparse)
    patches, walls, segments = patches_and_summaries(dist, wall_labels(ra.n_sides))
    sq, dq = (pa, pb) if sparse == "a" else (pb, pa)
    c2c = _plane_c2c(sq, dq, sparse, ra, c, threshold_m, seed)
    return CloudComparison(reg, dist, patches, walls, segments, c2c, nn, min_patch_m2, _warnings(reg, ra, rb))
