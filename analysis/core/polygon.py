"""The regular-polygon model of one segment's walls (spec section 20), shared by the wall-plane
step (imputing an unseen wall) and the uncertainty step (the spread of an imputed wall).

A regular N-gon of walls has one centre c, one apothem a at a reference height, one
inclination beta (taper) and its walls' azimuths 2 pi / N apart. Fitted to the walls that were
measured, it implies the plane of a wall that was not: same apothem and inclination as the
mean of the measured walls, azimuth 2 pi / N from its neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import wrap_rad

# Assumed scatter of a historic tower's walls about its regular polygon, used only when the
# measured walls leave no redundancy to estimate it (N <= 4 with one wall imputed): a few
# centimetres of apothem and a few tenths of a degree of inclination and azimuth (the synthetic
# towers' per-wall jitter is 1.5-2 cm and 0.2-0.3 deg; real towers are rarely more regular).
PRIOR_APOTHEM_M = 0.05
PRIOR_ANGLE_RAD = np.radians(0.5)


@dataclass(frozen=True)
class PolygonModel:
    """Centre (2,) and apothem a (m) at height ``z_ref``, inclination beta and orientation
    theta (rad); per measured wall the residuals of its apothem, inclination and azimuth."""

    centre: np.ndarray
    apothem: float
    beta: float
    theta: float
    z_ref: float
    res_apothem: np.ndarray
    res_beta: np.ndarray
    res_azimuth: np.ndarray
    spread: tuple[float, float, float]  # (apothem m, beta rad, azimuth rad) scatter of one wall


def fit_polygon(normals: np.ndarray, d: np.ndarray, known: np.ndarray, z_ref: float) -> PolygonModel:
    """Regular polygon of the ``known`` walls (N,) bool of planes (N, 3), (N,), walls in
    azimuth order (wall j at theta + 2 pi j / N)."""
    n_sides = len(d)
    step = 2 * np.pi / n_sides
    j = np.flatnonzero(known)
    nk = normals[j]
    hn = np.linalg.norm(nk[:, :2], axis=1)
    h = nk[:, :2] / hn[:, None]
    s = -(nk[:, 2] * z_ref + d[j]) / hn  # each wall's line h . x = s at z_ref
    sol, *_ = np.linalg.lstsq(np.column_stack([h, np.ones(len(j))]), s, rcond=None)
    centre, apothem = sol[:2], float(sol[2])
    phi = np.arctan2(nk[:, 1], nk[:, 0])
    theta = float(np.angle(np.mean(np.exp(1j * (phi - j * step)))))
    beta_j = np.arcsin(np.clip(nk[:, 2], -1, 1))
    res_a = s - h @ centre - apothem
    res_b = beta_j - beta_j.mean()
    res_f = wrap_rad(phi - theta - j * step)
    dof = len(j) - 3
    if dof >= 1:
        spread = (
            float(np.sqrt(np.sum(res_a**2) / dof)),
            float(np.std(res_b, ddof=1)),
            float(np.sqrt(np.sum(res_f**2) / (len(j) - 1))),
        )
    else:
        spread = (PRIOR_APOTHEM_M, PRIOR_ANGLE_RAD, PRIOR_ANGLE_RAD)
    return PolygonModel(
        centre=centre,
        apothem=apothem,
        beta=float(beta_j.mean()),
        theta=theta,
        z_ref=z_ref,
        res_apothem=res_a,
        res_beta=res_b,
        res_azimuth=res_f,
        spread=spread,
    )


def implied_plane(
    model: PolygonModel,
    k: int,
    normals: np.ndarray,
    known: np.ndarray,
    offsets: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, float]:
    """The plane (n (3,), d) the polygon implies for wall k: its azimuth 2 pi / N from its
    measured neighbours (the polygon's own direction when neither is measured), the model's
    inclination and apothem; ``offsets`` (apothem m, beta rad, azimuth rad) move it by one
    draw of a wall's scatter about the polygon (the uncertainty step)."""
    n_sides = len(known)
    step = 2 * np.pi / n_sides
    votes = [
        np.arctan2(normals[m, 1], normals[m, 0]) + s * step
        for m, s in (((k - 1) % n_sides, 1), ((k + 1) % n_sides, -1))
        if known[m]
    ]
    phi = float(np.angle(np.mean(np.exp(1j * np.array(votes))))) if votes else model.theta + k * step
    phi += offsets[2]
    beta = model.beta + offsets[1]
    n = np.array([np.cos(beta) * np.cos(phi), np.cos(beta) * np.sin(phi), np.sin(beta)])
    foot = model.centre + (model.apothem + offsets[0]) * np.array([np.cos(phi), np.sin(phi)])
    return n, float(-(n @ np.r_[foot, model.z_ref]))
