"""Verticalization (spec section 9, Eq. 14)."""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import rotation_to_z


def segment_rotation(axis_dir: np.ndarray) -> np.ndarray:
    """R_i (3, 3): the minimal rotation taking the segment axis to +Z."""
    return rotation_to_z(axis_dir)


def verticalize(points: np.ndarray, rot: np.ndarray, bot: np.ndarray, height: float) -> np.ndarray:
    """p -> R_i (p - bot_i) + (0, 0, H_i) for (M, 3) points."""
    out = (points - bot) @ rot.T
    out[:, 2] += height
    return out
