"""Wall edges (spec section 4, Eq. 2-3 in the cross-product form of "Resolved")."""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import edge_lines
from analysis.errors import NotATowerError


def edges(normals: np.ndarray, d: np.ndarray, z_ref: float) -> tuple[np.ndarray, np.ndarray]:
    """Edge lines (j, j+1 mod N) of N planes.

    Parameters
    ----------
    normals : (N, 3) unit outward normals, ordered by azimuth.
    d : (N,) plane offsets (n.p + d = 0).
    z_ref : height (m) at which the edge points are taken (the segment's bottom).

    Returns
    -------
    P (N, 3): the point of each edge at z = z_ref; V (N, 3): unit directions with V_z > 0.
    """
    p, v, norm = edge_lines(normals, d, z_ref)
    if (norm < 1e-6).any():
        j = int(np.argmin(norm))
        raise NotATowerError(f"walls {j} and {(j + 1) % len(d)} are parallel: their edge is undefined.")
    if (v[:, 2] < 0.5).any():
        raise NotATowerError("an edge between neighbouring walls is far from vertical: the planes do not form a tower.")
    return p, v
