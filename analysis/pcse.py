"""Prismatic PCSE coordinates (spec section 11, Eq. 18)."""

from __future__ import annotations

import numpy as np


def reference_prism(radius: float, n_sides: int) -> tuple[float, float]:
    """(side a, apothem h) of the regular reference prism of circumradius ``radius`` (m)."""
    return 2 * radius * np.sin(np.pi / n_sides), radius * np.cos(np.pi / n_sides)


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
