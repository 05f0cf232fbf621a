"""Prismatic PCSE coordinates (spec section 11, Eq. 18)."""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import line_at_z


def reference_prism(radius: float, n_sides: int) -> tuple[float, float]:
    """(side a, apothem h) of the regular reference prism of circumradius ``radius`` (m)."""
    return 2 * radius * np.sin(np.pi / n_sides), radius * np.cos(np.pi / n_sides)


def auto_reference_radius(edge_points: np.ndarray, edge_dirs: np.ndarray, z_min: float, p_min: np.ndarray) -> float:
    """Spec section 1: the largest distance from P'_min to a vertex of the segment-1 polygon
    (Eq. 4) at the height of P'_min, rounded up to the next 0.5 m. edge_points, edge_dirs
    (N, 3) are segment 1's edges; p_min (3,) is P'_min."""
    verts = line_at_z(edge_points, edge_dirs, np.full(len(edge_points), z_min))
    return float(np.ceil(np.max(np.linalg.norm(verts - p_min, axis=1)) / 0.5 - 1e-9) * 0.5)


def wall_frame(eta, n_sides: int):
    """n_eta and t_eta (..., 3) for wall index array ``eta``."""
    ang = 2 * np.pi * np.asarray(eta) / n_sides
    z = np.zeros_like(ang, dtype=float)
    n = np.stack([np.cos(ang), np.sin(ang), z], axis=-1)
    t = np.stack([-np.sin(ang), np.cos(ang), z], axis=-1)
    return n, t


def pcse(points: np.ndarray, eta: np.ndarray, n_sides: int, a: float, h: float) -> np.ndarray:
    """PCSE coordinates (M, 3) = (x_pcse, y_pcse, z_pcse) of cardinal-frame points (M, 3)
    assigned to walls ``eta`` (M,)."""
    ang = 2 * np.pi * eta / n_sides
    c, s = np.cos(ang), np.sin(ang)
    out = np.empty_like(points)
    out[:, 0] = -points[:, 0] * s + points[:, 1] * c + a * (2 * eta + 1) / 2
    out[:, 1] = points[:, 2]
    out[:, 2] = points[:, 0] * c + points[:, 1] * s - h
    return out
