"""A wall's plane from the patches that face one polygon direction: the plane search that
finding the segments (:mod:`analysis.detect.segments`) and fitting the wall planes
(:mod:`analysis.fit.wall_planes`) share, before the points' noise is known."""

from __future__ import annotations

import numpy as np

from analysis.core.ransac import ransac_plane

MAX_WALL_TILT_DEG = 30.0  # walls steeper than 60 deg from horizontal are not walls
COARSE_THRESHOLD_M = 0.05  # the inlier distance before the noise is known, for few sides
DIRECTION_SLACK = 0.3  # a wall's RANSAC normal: within 0.3 of a step of its polygon direction


def _vertical_ok(normals: np.ndarray) -> np.ndarray:
    return np.abs(normals[:, 2]) < np.sin(np.radians(MAX_WALL_TILT_DEG))


def coarse_threshold(points: np.ndarray, centre: np.ndarray, n_sides: int) -> float:
    """Inlier distance (m) for finding the planes, before the noise is known: 5 cm, but for
    many sides less. A neighbouring wall turns away by 2 pi / N; within this distance of a
    wall's plane it may lie over no more than ~15 % of its side, or planes that straddle two
    walls outscore the walls themselves."""
    r = float(np.median(np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1])))
    side = 2 * r * np.tan(np.pi / n_sides)
    return float(np.clip(0.15 * side * np.sin(2 * np.pi / n_sides), 0.01, COARSE_THRESHOLD_M))


def direction_plane(
    points: np.ndarray, direction: np.ndarray, step: float, threshold: float, rng: np.random.Generator, min_support: int
):
    """The plane of the wall facing ``direction`` (unit (2,)) from its patches' points
    (K, 3): RANSAC restricted to near-vertical normals within DIRECTION_SLACK steps of it.
    (normal (3,) outward, d, support) or None."""
    if len(points) < max(min_support, 10):
        return None

    def accept(normals):
        h = normals[:, :2] / np.maximum(np.linalg.norm(normals[:, :2], axis=1, keepdims=True), 1e-12)
        off = np.arccos(np.clip(np.abs(h @ direction), -1, 1))  # the normal's sign is not fixed yet
        return _vertical_ok(normals) & (off < DIRECTION_SLACK * step)

    fit = ransac_plane(points, threshold, rng, accept=accept, min_inliers=min_support)
    if not fit:
        return None
    n, d = fit.normal, fit.d
    if n[:2] @ direction < 0:
        n, d = -n, -d
    return n, d, int(fit.inliers.sum())
