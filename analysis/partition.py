"""Partition of a segment's points by the actual edges (spec section 8, Eq. 12-13).

Division plane q_j contains edge (j, j+1) and the segment's mid-axis point Po; its signed
value grows counter-clockwise about the axis. Wall j is the wedge between q_{j-1} and q_j.
"""

from __future__ import annotations

import numpy as np

CHUNK = 1_000_000


def division_planes(p: np.ndarray, v: np.ndarray, po: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals (N, 3) and offsets (N,) of the division planes q_j (value m.x + e)."""
    m = np.cross(po - p, v)
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    e = -np.einsum("ij,ij->i", m, p)
    # orient: the next edge's point is counter-clockwise of edge j
    nxt = np.roll(p, -1, axis=0)
    side = np.einsum("ij,ij->i", m, nxt) + e
    flip = side < 0
    m[flip] *= -1
    e[flip] *= -1
    return m, e


def partition(points: np.ndarray, p: np.ndarray, v: np.ndarray, po: np.ndarray,
              normals: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Wall index (M,) of every point of a segment (centred frame).

    A point belongs to wall j when q_{j-1}(x) > 0 and q_j(x) <= 0. The few points that fall
    in no wedge or in two (far above or below the segment, where the planes cross) go to the
    nearest wall plane (``normals``, ``d``), so every point gets exactly one wall."""
    m, e = division_planes(p, v, po)
    out = np.empty(len(points), dtype=np.int32)
    for s in range(0, len(points), CHUNK):
        q = points[s : s + CHUNK]
        val = q @ m.T + e  # (C, N)
        pos = val > 0
        inside = np.roll(pos, 1, axis=1) & ~pos  # q_{j-1} > 0 and q_j <= 0
        hits = inside.sum(axis=1)
        lab = np.argmax(inside, axis=1).astype(np.int32)
        bad = hits != 1
        if bad.any():
            lab[bad] = np.argmin(np.abs(q[bad] @ normals.T + d), axis=1)
        out[s : s + CHUNK] = lab
    return out
