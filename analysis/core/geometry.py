"""Small vectorised geometry helpers shared by the pipeline steps (internal)."""

from __future__ import annotations

import numpy as np

EZ = np.array([0.0, 0.0, 1.0])
COMPASS16 = ["E", "ENE", "NE", "NNE", "N", "NNW", "NW", "WNW", "W", "WSW", "SW", "SSW", "S", "SSE", "SE", "ESE"]


def compass16(az_deg: float) -> str:
    """The 16-point compass name nearest to a math azimuth (deg from +X, counter-clockwise;
    ties: the earlier name in COMPASS16), spec section 0."""
    dist = [abs(((az_deg - k * 22.5) + 180) % 360 - 180) for k in range(16)]
    return COMPASS16[min(range(16), key=lambda k: (round(dist[k], 9), k))]


def unit(v: np.ndarray) -> np.ndarray:
    """Normalise vectors along the last axis."""
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """(2, 3): a wall's horizontal direction along it (counter-clockwise seen from above) and the
    in-plane direction up it, for its outward unit ``normal`` (3,): the axes in which a plane's
    tilts are read (a wall's ``plane_cov``)."""
    along = unit(np.cross(EZ, normal))
    return np.stack([along, np.cross(normal, along)])


def rz(angle: float) -> np.ndarray:
    """Active rotation (3, 3) by ``angle`` radians about +Z (R_Z of spec section 0)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_to_z(v: np.ndarray) -> np.ndarray:
    """Minimal rotation (3, 3) taking unit vector ``v`` (v_z > 0) to +Z, about ``v x Z``
    (Rodrigues). Spec section 9."""
    v = unit(v)
    axis = np.cross(v, EZ)
    s = np.linalg.norm(axis)
    if s < 1e-15:
        return np.eye(3)
    return rodrigues(axis / s, s, v @ EZ)


def rodrigues(k: np.ndarray, s, c) -> np.ndarray:
    """Rotations (..., 3, 3) about unit axes ``k`` (..., 3) by the angles whose sines ``s`` and
    cosines ``c`` (...) are given: I + s K + (1 - c) K^2, K the cross-product matrix of k
    (Rodrigues' formula; the one implementation, single or batched)."""
    k, s, c = np.asarray(k, dtype=np.float64), np.asarray(s, dtype=np.float64), np.asarray(c, dtype=np.float64)
    kx = np.zeros((*k.shape[:-1], 3, 3))
    kx[..., 0, 1], kx[..., 0, 2], kx[..., 1, 0] = -k[..., 2], k[..., 1], k[..., 2]
    kx[..., 1, 2], kx[..., 2, 0], kx[..., 2, 1] = -k[..., 0], -k[..., 1], k[..., 0]
    return np.eye(3) + s[..., None, None] * kx + (1 - c)[..., None, None] * (kx @ kx)


def plane_from_moments(n: float, s1: np.ndarray, s2: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares (PCA) plane from the count ``n``, the coordinate sums ``s1`` (3,) and the
    second-moment sums ``s2`` (3, 3). Returns (unit normal, d, centroid) with n.p + d = 0."""
    c = s1 / n
    cov = s2 / n - np.outer(c, c)
    w, v = np.linalg.eigh(cov)
    normal = v[:, 0]
    return normal, float(-normal @ c), c


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """PCA plane of (M, 3) points: (unit normal, d, centroid). Centred before the product."""
    c = points.mean(axis=0)
    q = points - c
    w, v = np.linalg.eigh(q.T @ q)
    normal = v[:, 0]
    return normal, float(-normal @ c), c


def fit_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """PCA line of (K, 3) points: (mean point, unit direction with V_z > 0, RMS of the
    orthogonal distances in metres)."""
    c = points.mean(axis=0)
    q = points - c
    w, v = np.linalg.eigh(q.T @ q)
    d = v[:, -1]
    if d[2] < 0:
        d = -d
    perp = q - np.outer(q @ d, d)
    rms = float(np.sqrt(np.mean(np.sum(perp**2, axis=1))))
    return c, d, rms


def line_at_z(p: np.ndarray, v: np.ndarray, z) -> np.ndarray:
    """Point(s) of the line(s) (P, V) at height(s) z (Eq. 4). Broadcasts over leading axes."""
    p = np.asarray(p)
    v = np.asarray(v)
    t = (np.asarray(z)[..., None] - p[..., 2:3]) / v[..., 2:3]
    return p + t * v


def line_plane(p: np.ndarray, v: np.ndarray, n: np.ndarray, d: float) -> np.ndarray:
    """Intersection of the line (P, V) with the plane n.x + d = 0 (Eq. 10)."""
    t = -(n @ p + d) / (n @ v)
    return p + t * v


def polygon_centroids(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area centroids (K, 2) and signed areas (K,) of K polygons given as (K, N, 2) vertex
    arrays in order (shoelace formula, Eq. 5)."""
    x, y = xy[..., 0], xy[..., 1]
    xn, yn = np.roll(x, -1, axis=-1), np.roll(y, -1, axis=-1)
    cross = x * yn - xn * y
    area = 0.5 * cross.sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):  # a degenerate polygon's centroid is NaN
        cx = ((x + xn) * cross).sum(axis=-1) / (6 * area)
        cy = ((y + yn) * cross).sum(axis=-1) / (6 * area)
    return np.stack([cx, cy], axis=-1), area


def wrap_rad(a):
    """Angles (radians) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a), 2 * np.pi)


def wrap_deg(a):
    """Wrap degrees to (-180, 180]."""
    a = np.asarray(a, dtype=np.float64)
    w = -((-a + 180.0) % 360.0 - 180.0)
    return w if w.ndim else float(w)


def circular_mean(angles: np.ndarray, weights: np.ndarray | None = None) -> float:
    """Circular mean (radians) of angles (radians)."""
    w = np.ones_like(angles) if weights is None else weights
    return float(np.arctan2(np.sum(w * np.sin(angles)), np.sum(w * np.cos(angles))))


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) between two lines' directions, via atan2 (exact for small angles)."""
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), abs(float(a @ b)))))


def edge_lines(normals: np.ndarray, d: np.ndarray, z_ref: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersection lines (j, j+1 mod N) of N planes (spec section 4): points (N, 3) at height
    ``z_ref``, unit directions (N, 3) with V_z >= 0, and the norms (N,) of the raw cross products
    (near 0: parallel neighbours). :func:`analysis.reference.edges.edges` checks them."""
    nj, nk = normals, np.roll(normals, -1, axis=0)
    dj, dk = d, np.roll(d, -1)
    v = np.cross(nj, nk)
    norm = np.linalg.norm(v, axis=1)
    v = v / np.where(norm > 0, norm, 1.0)[:, None]
    v[v[:, 2] < 0] *= -1
    a = np.stack([nj[:, :2], nk[:, :2]], axis=1)  # (N, 2, 2)
    b = np.stack([-dj - nj[:, 2] * z_ref, -dk - nk[:, 2] * z_ref], axis=1)
    ok = np.abs(np.linalg.det(a)) > 1e-12
    xy = np.zeros((len(d), 2))
    xy[ok] = np.linalg.solve(a[ok], b[ok][..., None])[..., 0]
    return np.column_stack([xy, np.full(len(d), z_ref)]), v, norm


def polygon_at(p: np.ndarray, v: np.ndarray, heights: np.ndarray) -> np.ndarray:
    """Vertices W (K, N, 3) of the edges (P, V) (N, 3) at K heights (Eq. 4)."""
    return line_at_z(p[None, :, :], v[None, :, :], heights[:, None])


WEDGE_CHUNK = 1_000_000


def division_planes(p: np.ndarray, v: np.ndarray, po: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals (N, 3) and offsets (N,) of the division planes q_j (spec 8): through edge j
    and the axis point ``po``, the signed value growing counter-clockwise about the axis."""
    m = np.cross(po - p, v)
    m /= np.linalg.norm(m, axis=1, keepdims=True)
    e = -np.einsum("ij,ij->i", m, p)
    nxt = np.roll(p, -1, axis=0)  # the next edge's point is counter-clockwise of edge j
    flip = np.einsum("ij,ij->i", m, nxt) + e < 0
    m[flip] *= -1
    e[flip] *= -1
    return m, e


def wedge_labels(
    points: np.ndarray, p: np.ndarray, v: np.ndarray, po: np.ndarray, normals: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """Wall index (M,) of every point: wall j is the wedge between division planes q_{j-1}
    (positive side) and q_j (negative or zero side). The few points in no wedge or in two (far
    above or below, where the planes cross) go to the nearest wall plane (``normals``, ``d``)."""
    m, e = division_planes(p, v, po)
    out = np.empty(len(points), dtype=np.int32)
    for s in range(0, len(points), WEDGE_CHUNK):
        q = points[s : s + WEDGE_CHUNK]
        pos = q @ m.T + e > 0
        inside = np.roll(pos, 1, axis=1) & ~pos  # q_{j-1} > 0 and q_j <= 0
        lab = np.argmax(inside, axis=1).astype(np.int32)
        bad = inside.sum(axis=1) != 1
        if bad.any():
            lab[bad] = np.argmin(np.abs(q[bad] @ normals.T + d), axis=1)
        out[s : s + WEDGE_CHUNK] = lab
    return out
