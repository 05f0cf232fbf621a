"""The HBIM factors: axial (spec section 12, Eq. 19-23), wall panels' (section 13,
Eq. 24-25) and wall edges' (section 14, Eq. 26-36)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import line_at_z
from analysis.core.ransac import PlaneFit, ransac_plane
from analysis.derive.factors import DN_EPS_DEG, LEAN_EPS_RAD


def axial_factor(v: np.ndarray) -> dict:
    """hz_deg, dv_deg, dl_mm_per_m of an axis direction ``v`` (3,) already turned by R_Z."""
    vx, vy, vz = v
    lean = np.arctan2(np.hypot(vx, vy), vz)
    hz = None if lean < LEAN_EPS_RAD else float(np.degrees(np.arctan2(vx, vy)) % 360.0)
    return {
        "hz_deg": hz,
        # arccos(V_z/|V|) written as atan2: well conditioned for the small angles of towers
        "dv_deg": float(np.degrees(lean)),
        "dl_mm_per_m": float(1000 * np.hypot(vx, vy) / vz),
    }


def panel_angles(normal: np.ndarray) -> tuple[float, float | None]:
    """(dn_deg, ds_deg) of a PCSE plane normal (3,) oriented with N_z > 0 (Eq. 24-25 as
    resolved: ds = 0 for a wall leaning inward with height)."""
    n = normal if normal[2] > 0 else -normal
    dn = float(np.degrees(np.arctan2(np.hypot(n[0], n[1]), n[2])))  # = arccos(N_z/|N|), well conditioned
    ds = None if dn < DN_EPS_DEG else float(np.degrees(np.arctan2(n[0], n[1])))
    if ds is not None and ds <= -180.0:
        ds += 360.0
    return dn, ds


def _facing_pcse(normals: np.ndarray) -> np.ndarray:
    # a PCSE wall plane is close to z_pcse = const: its normal is near +-z
    return np.abs(normals[:, 2]) > np.cos(np.radians(30.0))


def wall_panel_fit(pts: np.ndarray, threshold: float, rng: np.random.Generator) -> PlaneFit:
    """RANSAC + LS plane of one wall's PCSE points (M, 3); normal oriented N_z > 0."""
    fit = ransac_plane(pts, threshold, rng, accept=_facing_pcse, min_inliers=10)
    if fit and fit.normal[2] < 0:
        fit = PlaneFit(normal=-fit.normal, d=-fit.d, inliers=fit.inliers, rms_m=fit.rms_m)
    return fit


@dataclass(frozen=True)
class RefLine:
    """z_ref(y) = d0 + d1 y (Eq. 26-27, no x term)."""

    d0: float
    d1: float

    def __call__(self, y):
        return self.d0 + self.d1 * np.asarray(y)


def reference_line(n: float, sy: float, sz: float, syy: float, syz: float) -> RefLine:
    """Least squares z = d0 + d1 y from the sums over all inliers of a segment."""
    det = n * syy - sy * sy
    d1 = (n * syz - sy * sz) / det
    d0 = (sz - d1 * sy) / n
    return RefLine(float(d0), float(d1))


def edge_factors(
    p_card: np.ndarray, v_card: np.ndarray, ref: RefLine, y: float, n_sides: int, a: float, h: float
) -> dict[str, np.ndarray]:
    """Wall edges' factor of every wall at height ``y`` (verticalized frame).

    p_card, v_card (N, 3): the actual edges in the cardinal frame, edge e between walls e and
    e+1. Returns arrays (N,) keyed dl_m, dl_pct, dm_m, delta_deg, dz_left_m, dz_right_m."""
    f = line_at_z(p_card, v_card, np.full(n_sides, y))  # edge e's point at height y
    z_ref = float(ref(y))
    g = h + z_ref  # the theoretical apothem at y (Eq. 28)
    half = g * np.tan(np.pi / n_sides)  # the theoretical half-width (Eq. 29)
    out = {k: np.empty(n_sides) for k in ("dl_m", "dl_pct", "dm_m", "delta_deg", "dz_left_m", "dz_right_m")}
    for eta in range(n_sides):
        ang = 2 * np.pi * eta / n_sides
        normal, along = np.array([np.cos(ang), np.sin(ang), 0.0]), np.array([-np.sin(ang), np.cos(ang), 0.0])
        middle = a * (2 * eta + 1) / 2  # the wall's centre on the unrolled perimeter (Eq. 18)
        left, right = f[eta - 1], f[eta]  # edges (eta-1, eta) and (eta, eta+1)
        x_left, x_right = left @ along + middle, right @ along + middle  # Eq. 30
        width_dev = (x_right - x_left) - 2 * half  # Eq. 32
        axis_dev = (x_right + x_left) / 2 - middle  # Eq. 34
        out["dl_m"][eta], out["dl_pct"][eta] = width_dev, 100 * abs(width_dev) / (2 * half)  # Eq. 33
        out["dm_m"][eta], out["delta_deg"][eta] = axis_dev, np.degrees(np.arctan(axis_dev / g))  # Eq. 35
        out["dz_left_m"][eta] = (left @ normal - h) - z_ref  # Eq. 31, 36
        out["dz_right_m"][eta] = (right @ normal - h) - z_ref
    return out


def edge_values(bot: dict[str, np.ndarray], top: dict[str, np.ndarray], eta: int) -> dict[str, float]:
    """Wall eta's edge quantities under their report keys (``dl_bot_m``, ``dz_top_left_m``...)
    from :func:`edge_factors` at the bottom and at the top: the position goes after the first
    word of each name."""
    out = {}
    for pos, f in (("bot", bot), ("top", top)):
        for name, arr in f.items():
            head, rest = name.split("_", 1)
            out[f"{head}_{pos}_{rest}"] = float(arr[eta])
    return out
