"""The HBIM factors of a batch (spec sections 12-14): axial, wall panels' and wall edges',
and every wall quantity of a segment, for R replicates at once."""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import line_at_z
from analysis.derive.geometry import Batch, Frame, Geometry
from analysis.fit.moments import SegmentMoments, planes_from_moments, second_moments

# below these the lean's azimuth (hz) and the slope's direction (ds) are undefined: null (spec 12, 13)
LEAN_EPS_RAD = 1e-9
DN_EPS_DEG = 1e-6


def axial(direction: np.ndarray, r_card: np.ndarray) -> dict[str, np.ndarray]:
    """hz_deg, dv_deg, dl_mm_per_m (R,) of axes (R, 3) turned by R_Z (spec 12)."""
    vr = np.einsum("rij,rj->ri", r_card, direction)
    lean = np.arctan2(np.hypot(vr[:, 0], vr[:, 1]), vr[:, 2])
    hz = np.degrees(np.arctan2(vr[:, 0], vr[:, 1])) % 360.0
    return {
        "hz_deg": np.where(lean < LEAN_EPS_RAD, np.nan, hz),
        "dv_deg": np.degrees(lean),
        "dl_mm_per_m": 1000 * np.hypot(vr[:, 0], vr[:, 1]) / vr[:, 2],
    }


def panel_angles(big_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dn_deg, ds_deg) of PCSE plane normals (..., 3) (spec 13, Eq. 24-25 as resolved)."""
    n = np.where(big_n[..., 2:3] < 0, -big_n, big_n)
    dn = np.degrees(np.arctan2(np.hypot(n[..., 0], n[..., 1]), n[..., 2]))
    ds = np.degrees(np.arctan2(n[..., 0], n[..., 1]))
    ds = np.where(ds <= -180.0, ds + 360.0, ds)
    return dn, np.where(dn < DN_EPS_DEG, np.nan, ds)


def eta_order(frame: Frame, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(eta (N,) of each azimuth-order wall, perm (N,): the azimuth index of wall eta)."""
    n = frame.n_sides
    eta = np.mod(frame.numbering[i] + frame.shift, n)
    perm = np.empty(n, dtype=int)
    perm[eta] = np.arange(n)
    return eta, perm


def reference_line(
    mom: np.ndarray, fitted: np.ndarray, eta: np.ndarray, rot: np.ndarray, base: np.ndarray, frame: Frame
) -> tuple[np.ndarray, np.ndarray]:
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
    edge eta between walls eta and eta+1: arrays (R, N) keyed like analysis.reference.factors'."""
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
    return {
        "dl_m": dl,
        "dl_pct": 100 * np.abs(dl) / (2 * w),
        "dm_m": dm,
        "delta_deg": np.degrees(np.arctan(dm / g)),
        "dz_left_m": z_l - zr,
        "dz_right_m": z_r - zr,
    }


def segment_walls(
    i: int,
    batch: Batch,
    geo: Geometry,
    rot: np.ndarray,
    frame: Frame,
    mom: SegmentMoments,
    weights: np.ndarray | None,
    origin: np.ndarray,
) -> dict[str, np.ndarray]:
    """Every wall quantity of segment i (spec 3, 13, 14) as arrays (R, N) (planes (R, N, 4)),
    walls in eta order, and the segment's reference line and cardinal-frame edges."""
    eta, perm = eta_order(frame, i)
    normals = batch.normals[i]
    moms = mom.per_wall(weights)
    _, _, rms = planes_from_moments(moms, mom.shift)
    nc = np.einsum("rij,rnj->rni", rot, normals)
    ang = 2 * np.pi * eta / frame.n_sides
    big_n = np.stack(
        [
            -nc[..., 0] * np.sin(ang) + nc[..., 1] * np.cos(ang),
            nc[..., 2],
            nc[..., 0] * np.cos(ang) + nc[..., 1] * np.sin(ang),
        ],
        axis=-1,
    )
    dn, ds = panel_angles(big_n)
    bot, h_i = geo.bot[:, i], geo.heights[:, i]
    base = np.einsum("rij,rj->ri", rot, mom.shift - bot) + np.stack([0 * h_i, 0 * h_i, h_i], axis=1)
    d0, d1 = reference_line(moms, frame.fitted[i], eta, rot, base, frame)
    pe = (
        np.einsum("rij,rnj->rni", rot, geo.p[i][:, perm] - bot[:, None]) + np.stack([0 * h_i, 0 * h_i, h_i], 1)[:, None]
    )
    ve = np.einsum("rij,rnj->rni", rot, geo.v[i][:, perm])
    out = {"dn_deg": dn[:, perm], "ds_deg": ds[:, perm], "rms_m": np.where(frame.fitted[i][perm], rms[:, perm], np.nan)}
    out["rms_pcse_m"] = out["rms_m"]  # the PCSE map is rigid per wall: the same fit (spec 13)
    for pos, y in (("bot", geo.heights[:, i]), ("top", geo.heights[:, i + 1])):
        for name, arr in edge_factors(pe, ve, d0, d1, y, frame).items():
            head, rest = name.split("_", 1)
            out[f"{head}_{pos}_{rest}"] = arr
    nf = normals[:, perm]
    out["plane"] = np.concatenate([nf, (batch.d[i][:, perm] - nf @ origin)[..., None]], axis=-1)
    n_in = np.maximum(moms[..., 0], 1.0)
    centre = moms[..., 1:4] / n_in[..., None]
    scatter = second_moments(moms) / n_in[..., None, None] - np.einsum("...i,...j->...ij", centre, centre)
    out["plane_point"] = (centre + mom.shift + origin)[:, perm]  # the inliers' centroid, F0
    out["plane_scatter"] = scatter[:, perm]  # their covariance (3, 3), m^2
    out["reference_line"] = np.stack([d0, d1], axis=-1)
    out["edge_point"], out["edge_dir"] = geo.p[i][:, perm], geo.v[i][:, perm]
    return out
