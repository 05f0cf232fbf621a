"""Cloud-to-cloud distances between two analysed clouds of one tower (spec 15).

:func:`point_to_plane` is spec 15's C2C: from each point of the sparser cloud to the denser
cloud's local least-squares plane (its C2C_NEIGHBOURS nearest points), both clouds in A's
frame by the registration (:mod:`analysis.compare.registration`), signed outward (B outside
A positive) and truncated at a threshold. :func:`c2c_nn` is the paper's literal statistic,
kept only to set beside the paper's figure: nearest-neighbour distances after subsampling the
denser cloud to the sparser's count, each cloud in its own cardinal frame (the paper's rigid
harmonization: segment 1's verticalization, the cardinal R_Z, the shift to P'_min). Its mean
is mostly the sparser cloud's point spacing, not geometry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.compare.params import THRESHOLD_M
from analysis.core.geometry import rotation_to_z
from analysis.derive.orient import cardinal_rotation
from analysis.params import AnalysisParams, Roi
from analysis.prepare.preprocess import prepare_file
from analysis.results import Report

# a local plane is fitted to this many of the denser cloud's nearest points (the issue's
# k = 20: at the demo TLS's density a disc of ~5 cm, small against a wall's curvature, large
# against its noise)
C2C_NEIGHBOURS = 20
# distances are measured from at most this many points of the sparser cloud (a seeded sample):
# the statistics move by < 1 % against all points, the queries take ~1 s
C2C_MAX_POINTS = 200_000
C2C_SEED = 0
C2C_CHUNK = 50_000  # points per batch of neighbour queries: (chunk, k, 3) float64 is 24 MB


def cardinal_transform(report: Report) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)) of the rigid map p -> R (p - P'_min): segment 1's verticalization,
    then the cardinal R_Z (spec section 15's harmonization)."""
    seg1 = report.segments[0].axis
    r = cardinal_rotation(np.radians(report.cardinal_angle_deg), report.cardinal_shift, report.n_sides) @ rotation_to_z(
        np.asarray(seg1.direction, dtype=float)
    )
    return r, np.asarray(seg1.bottom, dtype=float)


@dataclass(frozen=True)
class CloudDistances:
    """Cloud-to-cloud distances (spec 15): ``points`` (K, 3) the sparser cloud's points in its
    own input frame F0 (m), ``distances`` (K,) from each (m, not truncated; signed B - A
    outward for :func:`point_to_plane`, >= 0 for :func:`c2c_nn`), ``source`` "a" or "b" (which
    cloud ``points`` are of); ``stats`` the truncated statistics (threshold_m, points,
    fraction_within, mean_m, median_m, rms_m, std_m, from; signed: signed_median_m)."""

    points: np.ndarray
    distances: np.ndarray
    source: str
    stats: dict


# the clouds of a comparison are read into a voxel grid of this cell as they decode, so its
# memory is the grids', not the files' (two 100M-point scans would need 4.8 GB as float64):
# the analysis's default voxel_size, below the millimetres-to-centimetres the distances resolve
C2C_VOXEL_M = AnalysisParams().voxel_size


def c2c_cloud(path, voxel_size: float = C2C_VOXEL_M, roi=None) -> np.ndarray:
    """The points (M, 3) F0 float64 that a comparison measures of the file at ``path``:
    streamed into the voxel grid (``voxel_size`` > 0; the analysis's roi, if any), isolated
    cells removed, as the analysis prepares its cloud (spec 2)."""
    return prepare_file(path, voxel_size if voxel_size > 0 else C2C_VOXEL_M, roi).points_f0()


def analysis_cloud(path, report: Report) -> np.ndarray:
    """The points (M, 3) F0 of the file at ``path`` as ``report``'s analysis read them: through
    its voxel grid and its roi (the comparison's one way to read a cloud)."""
    params = report.parameters or {}
    return c2c_cloud(path, float(params.get("voxel_size") or C2C_VOXEL_M), Roi.of(params.get("roi")))


def truncated_stats(d: np.ndarray, threshold_m: float, source: str) -> dict:
    """Spec 15's statistics of distances ``d`` (K,): of |d| within ``threshold_m``, their mean,
    median, RMS and standard deviation, the fraction within, and the signed median."""
    a = np.abs(d)
    within = a <= threshold_m
    dw = a[within]
    stats = {"mean_m": None, "median_m": None, "rms_m": None, "std_m": None, "signed_median_m": None}
    if dw.size:
        stats = {
            "mean_m": float(dw.mean()),
            "median_m": float(np.median(dw)),
            "rms_m": float(np.sqrt(np.mean(dw**2))),
            "std_m": float(dw.std()),
            "signed_median_m": float(np.median(d[within])),
        }
    fraction = float(within.mean()) if len(d) else 0.0
    return {"threshold_m": threshold_m, "points": int(len(d)), "fraction_within": fraction, **stats, "from": source}


def _sample(n: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """k of range(n) without replacement, in order: the k smallest of n uniform keys (O(n),
    where ``rng.choice`` takes 0.5 s for 7M)."""
    if k >= n:
        return np.arange(n)
    return np.sort(np.argpartition(rng.random(n), k)[:k])


def c2c_nn(
    points_a: np.ndarray,
    report_a: Report,
    points_b: np.ndarray,
    report_b: Report,
    *,
    threshold_m: float = THRESHOLD_M,
    seed: int = 0,
    max_points: int | None = None,
) -> CloudDistances:
    """Nearest-neighbour distances from the sparser cloud to the denser one (the denser
    subsampled to the sparser's count), both in their cardinal frames. ``max_points`` caps
    the points the distances are measured from (a seeded sample of the sparser cloud; None:
    every point); the denser cloud is still sampled to the sparser's whole count, so the cap
    changes only how many distances estimate the statistics, and a cloud against itself is 0."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    a_sparse = len(points_a) <= len(points_b)
    (sp, sp_rep), (de, de_rep) = (
        ((points_a, report_a), (points_b, report_b)) if a_sparse else ((points_b, report_b), (points_a, report_a))
    )
    de = de[_sample(len(de), len(sp), rng)] if len(de) > len(sp) else de.copy()
    if max_points is not None and len(sp) > max_points:
        sp = sp[_sample(len(sp), max_points, rng)]
    (rs, ts), (rd, td) = cardinal_transform(sp_rep), cardinal_transform(de_rep)
    de -= td  # the sample is ours: moved in place, one copy of the denser cloud less at 10M points
    cloud = de @ rd.T
    del de
    tree = cKDTree(cloud, balanced_tree=False, compact_nodes=False)  # 3x faster to build, as fast to ask
    d, _ = tree.query((sp - ts) @ rs.T, k=1, workers=-1)
    source = "a" if a_sparse else "b"
    stats = truncated_stats(d, threshold_m, source)
    stats.pop("signed_median_m")  # a nearest neighbour's distance has no side
    return CloudDistances(np.asarray(sp), d, source, stats)


def sample_of(points: np.ndarray, max_points: int | None, seed: int) -> np.ndarray:
    """A seeded sample of at most ``max_points`` of ``points`` (in their order)."""
    if max_points is None or len(points) <= max_points:
        return points
    return points[_sample(len(points), max_points, np.random.default_rng(seed))]


def point_to_plane(sparse_in_a: np.ndarray, neighbours, outward, sign: float, threshold_m: float) -> np.ndarray:
    """Spec 15's C2C: the signed distance (K,) from each point of ``sparse_in_a`` (K, 3, A's
    frame) to the plane of its C2C_NEIGHBOURS nearest points of the denser cloud, which
    ``neighbours(q, k)`` returns as (K, k, 3) with the distance to the nearest; the plane's
    normal turned along ``outward(q)`` (K, 3), the distance multiplied by ``sign`` (+1 when the
    sparser cloud is B, -1 when it is A: B - A). Where even the nearest point is beyond
    ``threshold_m`` the distance is that nearest distance (no plane is there to fit)."""
    out = np.empty(len(sparse_in_a))
    for lo in range(0, len(sparse_in_a), C2C_CHUNK):
        q = sparse_in_a[lo : lo + C2C_CHUNK]
        nb, nearest = neighbours(q, C2C_NEIGHBOURS)
        mean = nb.mean(axis=1)
        d = nb - mean[:, None]
        _, v = np.linalg.eigh(np.einsum("kmi,kmj->kij", d, d))
        n = v[:, :, 0]
        n *= np.where(np.einsum("ki,ki->k", n, outward(q)) < 0, -1.0, 1.0)[:, None]
        dist = sign * np.einsum("ki,ki->k", q - mean, n)
        out[lo : lo + C2C_CHUNK] = np.where(nearest > threshold_m, sign * nearest, dist)
    return out
