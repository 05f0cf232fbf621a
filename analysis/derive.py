"""From wall planes and inlier moments to every number of the report (spec sections 4-14),
for a batch of R plane sets at once.

Replicate 0 is the estimate; the others are the uncertainty step's replicates (spec 19):
the same chain of formulas on resampled moments, so the spread of the replicates is the
spread of the estimate. Every function here takes a leading replicate axis; the step modules
(edges, axis, topology, orient, factors) keep the one-tower versions, which the synthetic
truth uses and the tests compare this fast path with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis._geometry import line_at_z, polygon_centroids
from analysis.moments import SegmentMoments, planes_from_moments, second_moments

LEAN_EPS_RAD = 1e-9
DN_EPS_DEG = 1e-6
MIN_SLAB_POINTS = 8  # a cross-section needs this many points on every wall (spec 5)


@dataclass(frozen=True)
class Frame:
    """What the estimate fixes for every replicate: per segment the section heights (K,), the
    height its edges' points are taken at, the walls fitted from their points (N,) bool and
    the polygon index of each azimuth-order wall (N,) (the cardinal numbering, spec 10); the
    cardinal shift, the reference prism (radius, side a, apothem h) and the slab thickness."""

    n_sides: int
    heights: list
    z_edges: list
    fitted: list
    numbering: list
    shift: int
    radius: float
    a: float
    h: float
    thickness: float


@dataclass
class Batch:
    """R plane sets of one tower: per segment normals (R, N, 3) and d (R, N) (azimuth order,
    centred frame); per transition plane normal (R, 3) and d (R,); the tower's ends (R,)."""

    normals: list
    d: list
    trans_n: list
    trans_d: list
    z_min: np.ndarray
    z_max: np.ndarray


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def edge_lines(normals: np.ndarray, d: np.ndarray, z_ref: float):
    """Edges (j, j+1) of plane sets (R, N, 3), (R, N): points at ``z_ref`` and unit upward
    directions, both (R, N, 3) (spec 4)."""
    nj, nk = normals, np.roll(normals, -1, axis=-2)
    dj, dk = d, np.roll(d, -1, axis=-1)
    v = unit(np.cross(nj, nk))
    v = np.where(v[..., 2:3] < 0, -v, v)
    a = np.stack([nj[..., :2], nk[..., :2]], axis=-2)
    b = np.stack([-dj - nj[..., 2] * z_ref, -dk - nk[..., 2] * z_ref], axis=-1)
    xy = np.linalg.solve(a, b[..., None])[..., 0]
    return np.concatenate([xy, np.full((*xy.shape[:-1], 1), z_ref)], axis=-1), v


def fit_lines(points: np.ndarray, weights: np.ndarray | None = None):
    """PCA lines of point sets (R, K, 3), each point weighted (R, K) (None: 1): mean points
    (R, 3), unit directions with V_z > 0 (R, 3), and the weighted RMS of the orthogonal
    distances (R,)."""
    w = np.ones(points.shape[:2]) if weights is None else weights
    sw = np.maximum(w.sum(axis=1), 1e-300)
    c = np.einsum("rk,rki->ri", w, points) / sw[:, None]
    q = points - c[:, None]
    cov = np.einsum("rk,rki,rkj->rij", w, q, q) / sw[:, None, None]
    _, vec = np.linalg.eigh(cov)
    d = vec[..., -1]
    d = np.where(d[:, 2:3] < 0, -d, d)
    along = np.einsum("rki,ri->rk", q, d)
    perp = q - along[..., None] * d[:, None]  # explicitly: |q|^2 - along^2 cancels to rounding noise
    perp2 = np.einsum("rki,rki->rk", perp, perp)
    return c, d, np.sqrt(np.maximum(np.einsum("rk,rk->r", w, perp2) / sw, 0.0))


def planes_axis(p: np.ndarray, v: np.ndarray, heights: np.ndarray):
    """Axes from edges (R, N, 3) (Eq. 4-5): section centroids at K heights, then PCA."""
    w = line_at_z(p[:, None], v[:, None], heights[None, :, None])
    c2, _ = polygon_centroids(w[..., :2])
    pts = np.concatenate([c2, np.broadcast_to(heights[None, :, None], (*c2.shape[:2], 1))], axis=-1)
    return fit_lines(pts)


def sections_axis(slab: np.ndarray, heights: np.ndarray, shift: np.ndarray):
    """Cross-sections axes (spec 5, Eq. 6) from slab moments (R, K, N, 6) of points minus
    ``shift``: per section and wall an orthogonal line, neighbours intersected, polygon
    centroids, PCA over the sections where every wall has MIN_SLAB_POINTS. Returns (point,
    direction, rms, sections used (R,)); rows of replicates with fewer than 3 sections are NaN."""
    n = slab[..., 0]
    safe = np.maximum(n, 1e-300)
    mx, my = slab[..., 1] / safe, slab[..., 2] / safe
    cxx = slab[..., 3] / safe - mx * mx
    cxy = slab[..., 4] / safe - mx * my
    cyy = slab[..., 5] / safe - my * my
    ang = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    nrm = np.stack([-np.sin(ang), np.cos(ang)], axis=-1)
    m = np.stack([mx, my], axis=-1)
    n2, m2 = np.roll(nrm, -1, axis=-2), np.roll(m, -1, axis=-2)
    a = np.stack([nrm, n2], axis=-2)
    b = np.stack([(nrm * m).sum(-1), (n2 * m2).sum(-1)], axis=-1)
    det = np.linalg.det(a)
    good = (n >= MIN_SLAB_POINTS).all(axis=-1) & (np.abs(det) > 1e-9).all(axis=-1)
    a = np.where(good[..., None, None, None], a, np.eye(2))
    verts = np.linalg.solve(a, b[..., None])[..., 0] + shift[:2]
    c2, _ = polygon_centroids(verts)
    c2 = np.where(good[..., None], c2, 0.0)
    pts = np.concatenate([c2, np.broadcast_to(heights[None, :, None], (*c2.shape[:2], 1))], axis=-1)
    point, direction, rms = fit_lines(pts, good.astype(float))
    used = good.sum(axis=1)
    few = used < 3
    return (np.where(few[:, None], np.nan, point), np.where(few[:, None], np.nan, direction),
            np.where(few, np.nan, rms), used)


def line_plane(p, v, n, d):
    """Intersections (R, 3) of lines (R, 3) with planes n (R, 3), d (R,) (Eq. 10)."""
    t = -(np.einsum("ri,ri->r", n, p) + d) / np.einsum("ri,ri->r", n, v)
    return p + t[:, None] * v


def rotation_to_z(v: np.ndarray) -> np.ndarray:
    """Minimal rotations (R, 3, 3) taking unit vectors (R, 3) to +Z (Rodrigues, spec 9)."""
    v = unit(v)
    axis = np.cross(v, [0.0, 0.0, 1.0])
    s = np.linalg.norm(axis, axis=1)
    c = v[:, 2]
    k = axis / np.where(s > 1e-15, s, 1.0)[:, None]
    kx = np.zeros((len(v), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 0] = -k[:, 2], k[:, 1], k[:, 2]
    kx[:, 1, 2], kx[:, 2, 0], kx[:, 2, 1] = -k[:, 0], -k[:, 1], k[:, 0]
    return np.eye(3) + s[:, None, None] * kx + (1 - c)[:, None, None] * (kx @ kx)


def rz(angle: np.ndarray) -> np.ndarray:
    """Active rotations (R, 3, 3) about +Z."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((len(angle), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


@dataclass
class Geometry:
    """Edges, axes and topology of a batch (spec 4, 5, 7): per segment edge points and
    directions (R, N, 3), axis point/direction (R, 3) and RMS (R,); bot/top/po (R, S, 3),
    t (R, S-1, 3), heights H (R, S+1)."""

    p: list
    v: list
    axis_point: list
    axis_dir: list
    axis_rms: list
    bot: np.ndarray
    top: np.ndarray
    po: np.ndarray
    t: np.ndarray
    heights: np.ndarray


def geometry(batch: Batch, frame: Frame) -> Geometry:
    """Edges, the planes-method axes and the axis topology of every replicate."""
    s_count = len(batch.normals)
    p, v, ap, ad, ar = [], [], [], [], []
    for i in range(s_count):
        pi, vi = edge_lines(batch.normals[i], batch.d[i], frame.z_edges[i])
        c, dirs, rms = planes_axis(pi, vi, frame.heights[i])
        p.append(pi), v.append(vi), ap.append(c), ad.append(dirs), ar.append(rms)
    r = len(batch.z_min)
    bot, top = np.empty((r, s_count, 3)), np.empty((r, s_count, 3))
    bot[:, 0] = line_at_z(ap[0], ad[0], batch.z_min)  # P'_min (Eq. 7)
    top[:, -1] = line_at_z(ap[-1], ad[-1], batch.z_max)  # P'_max (Eq. 8)
    for i in range(s_count - 1):
        top[:, i] = line_plane(ap[i], ad[i], batch.trans_n[i], batch.trans_d[i])  # Pb_i (Eq. 10)
        bot[:, i + 1] = line_plane(ap[i + 1], ad[i + 1], batch.trans_n[i], batch.trans_d[i])
    heights = np.concatenate([np.zeros((r, 1)), np.cumsum(np.linalg.norm(top - bot, axis=2), axis=1)], axis=1)
    return Geometry(p=p, v=v, axis_point=ap, axis_dir=ad, axis_rms=ar, bot=bot, top=top, po=(bot + top) / 2,
                    t=bot[:, 1:] - top[:, :-1], heights=heights)


def cardinal(batch: Batch, geo: Geometry, frame: Frame):
    """theta (R,) (spec 10) with the estimate's wall numbering, the segments' verticalization
    rotations (list of (R, 3, 3)) and the cardinal rotations R_Z(2 c pi / N - theta) (R, 3, 3)."""
    step = 2 * np.pi / frame.n_sides
    rots = [rotation_to_z(d) for d in geo.axis_dir]
    dev = []
    for i, rot in enumerate(rots):
        nv = np.einsum("rij,rnj->rni", rot, batch.normals[i])
        phi = np.arctan2(nv[..., 1], nv[..., 0])
        # every wall: theta is the mean over the polygon's walls (spec 10), an imputed wall's
        # azimuth with the scatter the replicates draw for it
        dev.append(phi - frame.numbering[i] * step)
    dev = np.concatenate(dev, axis=1)
    theta = np.angle(np.mean(np.exp(1j * dev), axis=1))
    return theta, rots, rz(2 * frame.shift * np.pi / frame.n_sides - theta)


def axial(direction: np.ndarray, r_card: np.ndarray) -> dict[str, np.ndarray]:
    """hz_deg, dv_deg, dl_mm_per_m (R,) of axes (R, 3) turned by R_Z (spec 12)."""
    vr = np.einsum("rij,rj->ri", r_card, direction)
    lean = np.arctan2(np.hypot(vr[:, 0], vr[:, 1]), vr[:, 2])
    hz = np.degrees(np.arctan2(vr[:, 0], vr[:, 1])) % 360.0
    return {"hz_deg": np.where(lean < LEAN_EPS_RAD, np.nan, hz), "dv_deg": np.degrees(lean),
            "dl_mm_per_m": 1000 * np.hypot(vr[:, 0], vr[:, 1]) / vr[:, 2]}


def panel_angles(big_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dn_deg, ds_deg) of PCSE plane normals (..., 3) (spec 13, Eq. 24-25 as resolved)."""
    n = np.where(big_n[..., 2:3] < 0, -big_n, big_n)
    dn = np.degrees(np.arctan2(np.hypot(n[..., 0], n[..., 1]), n[..., 2]))
    ds = np.degrees(np.arctan2(n[..., 0], n[..., 1]))
    ds = np.where(ds <= -180.0, ds + 360.0, ds)
    return dn, np.where(dn < DN_EPS_DEG, np.nan, ds)


def _eta_order(frame: Frame, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(eta (N,) of each azimuth-order wall, perm (N,): the azimuth index of wall eta)."""
    n = frame.n_sides
    eta = np.mod(frame.numbering[i] + frame.shift, n)
    perm = np.empty(n, dtype=int)
    perm[eta] = np.arange(n)
    return eta, perm


def reference_line(mom: np.ndarray, fitted: np.ndarray, eta: np.ndarray, rot: np.ndarray, base: np.ndarray,
                   frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """(d0, d1) (R,) of z_pcse = d0 + d1 y_pcse over every fitted wall's inliers (spec 14),
    from their moments (R, N, 10) (azimuth order, points minus the moments' shift): the PCSE
    coordinates are affine in the points, p_card = rot q + base (``base`` (R, 3))."""
    sums = np.zeros((len(rot), 5))  # n, y, z, yy, yz
    ay = rot[:, 2, :]
    by = base[:, 2]
    for k in np.flatnonzero(fitted):
        ang = 2 * np.pi * eta[k] / frame.n_sides
        ne = np.array([np.cos(ang), np.sin(ang), 0.0])
        az = np.einsum("j,rji->ri", ne, rot)
        bz = base @ ne - frame.h
        m = mom[:, k]
        s0, s1, s2 = m[:, 0], m[:, 1:4], second_moments(m)
        ys1, zs1 = np.einsum("ri,ri->r", ay, s1), np.einsum("ri,ri->r", az, s1)
        sums[:, 0] += s0
        sums[:, 1] += ys1 + s0 * by
        sums[:, 2] += zs1 + s0 * bz
        sums[:, 3] += np.einsum("ri,rij,rj->r", ay, s2, ay) + 2 * by * ys1 + s0 * by * by
        sums[:, 4] += np.einsum("ri,rij,rj->r", ay, s2, az) + by * zs1 + bz * ys1 + s0 * by * bz
    n, sy, sz, syy, syz = sums.T
    d1 = (n * syz - sy * sz) / (n * syy - sy * sy)
    return (sz - d1 * sy) / n, d1


def edge_factors(pe: np.ndarray, ve: np.ndarray, d0, d1, y: np.ndarray, frame: Frame) -> dict[str, np.ndarray]:
    """Wall edges' factor (spec 14) at heights y (R,) from cardinal-frame edges (R, N, 3),
    edge eta between walls eta and eta+1: arrays (R, N) keyed like analysis.factors'."""
    n = frame.n_sides
    eta = np.arange(n)
    ang = 2 * np.pi * eta / n
    nn = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1)
    tt = np.stack([-np.sin(ang), np.cos(ang), np.zeros(n)], axis=1)
    right = line_at_z(pe, ve, y[:, None])
    left = np.roll(right, 1, axis=1)
    centre = frame.a * (2 * eta + 1) / 2
    x_r, x_l = np.einsum("rnj,nj->rn", right, tt) + centre, np.einsum("rnj,nj->rn", left, tt) + centre
    z_r, z_l = np.einsum("rnj,nj->rn", right, nn) - frame.h, np.einsum("rnj,nj->rn", left, nn) - frame.h
    zr = (d0 + d1 * y)[:, None]
    g = frame.h + zr
    w = g * np.tan(np.pi / n)
    dl = (x_r - x_l) - 2 * w
    dm = (x_r + x_l) / 2 - centre
    return {"dl_m": dl, "dl_pct": 100 * np.abs(dl) / (2 * w), "dm_m": dm, "delta_deg": np.degrees(np.arctan(dm / g)),
            "dz_left_m": z_l - zr, "dz_right_m": z_r - zr}


def segment_walls(i: int, batch: Batch, geo: Geometry, rot: np.ndarray, frame: Frame, mom: SegmentMoments,
                  weights: np.ndarray | None, origin: np.ndarray) -> dict[str, np.ndarray]:
    """Every wall quantity of segment i (spec 3, 13, 14) as arrays (R, N) (planes (R, N, 4)),
    walls in eta order, and the segment's reference line and cardinal-frame edges."""
    eta, perm = _eta_order(frame, i)
    normals = batch.normals[i]
    moms = mom.per_wall(weights)
    _, _, rms = planes_from_moments(moms, mom.shift)
    nc = np.einsum("rij,rnj->rni", rot, normals)
    ang = 2 * np.pi * eta / frame.n_sides
    big_n = np.stack([-nc[..., 0] * np.sin(ang) + nc[..., 1] * np.cos(ang), nc[..., 2],
                      nc[..., 0] * np.cos(ang) + nc[..., 1] * np.sin(ang)], axis=-1)
    dn, ds = panel_angles(big_n)
    bot, h_i = geo.bot[:, i], geo.heights[:, i]
    base = np.einsum("rij,rj->ri", rot, mom.shift - bot) + np.stack([0 * h_i, 0 * h_i, h_i], axis=1)
    d0, d1 = reference_line(moms, frame.fitted[i], eta, rot, base, frame)
    pe = np.einsum("rij,rnj->rni", rot, geo.p[i][:, perm] - bot[:, None]) + np.stack([0 * h_i, 0 * h_i, h_i], 1)[:, None]
    ve = np.einsum("rij,rnj->rni", rot, geo.v[i][:, perm])
    out = {"dn_deg": dn[:, perm], "ds_deg": ds[:, perm],
           "rms_m": np.where(frame.fitted[i][perm], rms[:, perm], np.nan)}
    out["rms_pcse_m"] = out["rms_m"]  # the PCSE map is rigid per wall: the same fit (spec 13)
    for pos, y in (("bot", geo.heights[:, i]), ("top", geo.heights[:, i + 1])):
        for name, arr in edge_factors(pe, ve, d0, d1, y, frame).items():
            head, rest = name.split("_", 1)
            out[f"{head}_{pos}_{rest}"] = arr
    nf = normals[:, perm]
    out["plane"] = np.concatenate([nf, (batch.d[i][:, perm] - nf @ origin)[..., None]], axis=-1)
    out["reference_line"] = np.stack([d0, d1], axis=-1)
    out["edge_point"], out["edge_dir"] = geo.p[i][:, perm], geo.v[i][:, perm]
    return out


def derive(batch: Batch, frame: Frame, moments: list[SegmentMoments], weights: list | None,
           origin: np.ndarray) -> tuple[dict, Geometry]:
    """Every quantity of the report for R replicates (``weights``: per segment the cells'
    weights for their moments and their slab moments, each (R, C); None: the estimate only): {"tower": {key: (R,)}, "axes": [per
    segment {key: (R,) or (R, 3)}], "walls": [per segment {key: (R, N)}], "t_mm": (R, S-1, 3)}."""
    geo = geometry(batch, frame)
    theta, rots, r_card = cardinal(batch, geo, frame)
    axes, walls = [], []
    for i, mom in enumerate(moments):
        w, ws = (None, None) if weights is None else weights[i]
        rot = np.einsum("rij,rjk->rik", r_card, rots[i])
        walls.append(segment_walls(i, batch, geo, rot, frame, mom, w, origin))
        ax = axial(geo.axis_dir[i], r_card)
        _, sdir, srms, used = sections_axis(mom.per_slab(ws), frame.heights[i], mom.shift)
        cross = np.linalg.norm(np.cross(sdir, geo.axis_dir[i]), axis=1)
        ax.update(rms_m=geo.axis_rms[i], sections_rms_m=srms,
                  sections_angle_deg=np.degrees(np.arctan2(cross, np.abs(np.einsum("ri,ri->r", sdir, geo.axis_dir[i])))),
                  sections_used=used, bottom=geo.bot[:, i] + origin, top=geo.top[:, i] + origin,
                  direction=geo.axis_dir[i],
                  # the two axes' difference as a small horizontal angle vector (rad): the angle's sigma
                  # is read on it (see uncertainty.magnitude_sigma)
                  sections_tilt=sdir[:, :2] / sdir[:, 2:3] - geo.axis_dir[i][:, :2] / geo.axis_dir[i][:, 2:3])
        axes.append(ax)
    t_mm = 1000 * np.einsum("rij,rsj->rsi", r_card, geo.t)
    return {"tower": {"cardinal_angle_deg": np.degrees(theta)}, "axes": axes, "walls": walls, "t_mm": t_mm}, geo
