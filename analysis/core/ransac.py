"""RANSAC plane estimation followed by least squares on the inliers (spec section 3, 13).

Hypotheses are drawn in batches and scored together as one matrix product on a bounded
evaluation subset, so the cost does not grow with the cloud size. A failed fit returns a
falsy :class:`PlaneFit` that carries its reason (scikit-image style), not an exception.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core import jit as _jit
from analysis.core.geometry import fit_plane


@dataclass(frozen=True)
class PlaneFit:
    """A plane n.p + d = 0 (unit normal), the inlier mask over the input points and the RMS
    (m) of the inliers' orthogonal distances. ``reason`` is set (and the fit falsy) on failure."""

    normal: np.ndarray | None = None
    d: float = 0.0
    inliers: np.ndarray | None = None
    rms_m: float = float("nan")
    reason: str = ""

    def __bool__(self) -> bool:
        return self.normal is not None


def hypotheses(points: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Planes through the point triples ``idx`` (H, 3): normals (H, 3), d (H,), valid (H,)."""
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    n = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(n, axis=1)
    valid = norm > 1e-12
    n[valid] /= norm[valid, None]
    d = -np.einsum("ij,ij->i", n, p0)
    return n, d, valid


@_jit.jit
def _count_within(points, normals, d, threshold, out):
    for h in range(normals.shape[0]):
        nx, ny, nz, dh = normals[h, 0], normals[h, 1], normals[h, 2], d[h]
        c = 0
        for i in range(points.shape[0]):
            if abs(points[i, 0] * nx + points[i, 1] * ny + points[i, 2] * nz + dh) < threshold:
                c += 1
        out[h] = c


def score(points: np.ndarray, normals: np.ndarray, d: np.ndarray, threshold: float) -> np.ndarray:
    """Inlier counts (H,) of H planes on (E, 3) centred points (one compiled loop, no (E, H)
    array).

    In float32: ranking hypotheses needs ~1e-6 m on centred coordinates. The refinement that
    follows is float64."""
    out = np.empty(len(normals), dtype=np.int64)
    _count_within(
        np.ascontiguousarray(points, dtype=np.float32),
        np.ascontiguousarray(normals, dtype=np.float32),
        np.ascontiguousarray(d, dtype=np.float32),
        np.float32(threshold),
        out,
    )
    return out


REFINE_MAX = 200_000


def refine(
    points: np.ndarray,
    normal: np.ndarray,
    d: float,
    threshold: float,
    iterations: int = 3,
    rng: np.random.Generator | None = None,
) -> PlaneFit:
    """Least squares (PCA) on the inliers, re-selecting the inliers each time. With ``rng``
    and many points, the first rounds run on a subsample and the last on every point."""
    for it in range(iterations):
        last = it == iterations - 1
        pts = points
        if rng is not None and not last and len(points) > REFINE_MAX:
            pts = points[np.sort(rng.choice(len(points), REFINE_MAX, replace=False))]
        inl = np.abs(pts @ normal + d) < threshold
        if inl.sum() < 3:
            return PlaneFit(reason="fewer than 3 inliers")
        n_new, d_new, _ = fit_plane(pts[inl])
        if n_new @ normal < 0:
            n_new, d_new = -n_new, -d_new
        normal, d = n_new, d_new
    dist = points @ normal + d
    inl = np.abs(dist) < threshold
    if inl.sum() < 3:
        return PlaneFit(reason="fewer than 3 inliers")
    return PlaneFit(normal=normal, d=d, inliers=inl, rms_m=float(np.sqrt(np.mean(dist[inl] ** 2))))


def ransac_plane(
    points: np.ndarray,
    threshold: float,
    rng: np.random.Generator,
    *,
    n_hypotheses: int = 256,
    eval_max: int = 10000,
    accept=None,
    min_inliers: int = 3,
) -> PlaneFit:
    """Best plane of ``points`` (M, 3) by RANSAC, then least squares on its inliers.

    ``accept(normals) -> bool mask`` restricts the admissible orientations (for example
    near-vertical walls); ``eval_max`` bounds the evaluation subset.
    """
    m = len(points)
    if m < max(3, min_inliers):
        return PlaneFit(reason=f"only {m} points")
    idx = rng.integers(0, m, size=(n_hypotheses, 3))
    normals, d, valid = hypotheses(points, idx)
    if accept is not None:
        valid &= accept(normals)
    if not valid.any():
        return PlaneFit(reason="no admissible plane hypothesis")
    normals, d = normals[valid], d[valid]
    ev = points if m <= eval_max else points[rng.choice(m, eval_max, replace=False)]
    best = int(np.argmax(score(ev, normals, d, threshold)))
    fit = refine(points, normals[best], float(d[best]), threshold, rng=rng)
    if fit and fit.inliers.sum() < min_inliers:
        return PlaneFit(reason=f"best plane has {int(fit.inliers.sum())} inliers, {min_inliers} needed")
    return fit
