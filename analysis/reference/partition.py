"""Partition of a segment's points by the actual edges (spec section 8, Eq. 12-13).

Division plane q_j contains edge (j, j+1) and the segment's mid-axis point Po; its signed
value grows counter-clockwise about the axis. Wall j is the wedge between q_{j-1} and q_j.
"""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import division_planes, wedge_labels

__all__ = ["division_planes", "partition"]


def partition(
    points: np.ndarray, p: np.ndarray, v: np.ndarray, po: np.ndarray, normals: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """Wall index (M,) of every point of a segment (centred frame): a point belongs to wall j
    when q_{j-1}(x) > 0 and q_j(x) <= 0; every point gets exactly one wall (spec 8)."""
    return wedge_labels(points, p, v, po, normals, d)
