"""Cardinal orientation (spec section 10, Eq. 15-17), the wall labels (section 0), and the
segments' verticalization (section 9) and cardinal rotations of a batch of replicates."""

from __future__ import annotations

import numpy as np

from analysis.core.geometry import circular_mean, compass16, rodrigues, rz
from analysis.derive.geometry import Batch, Frame, Geometry, unit


def cardinal_angle(
    phi: list[np.ndarray], n_sides: int, use: list[np.ndarray] | None = None
) -> tuple[float, list[np.ndarray]]:
    """theta (radians) in (-pi/N, pi/N] and the wall numbering j of every segment.

    ``phi`` holds per segment the azimuths (N,) of the horizontal parts of the verticalized
    wall normals, walls in azimuth order but with an arbitrary first wall. Wall j of each
    segment is the one nearest to the direction theta + j 2 pi / N; theta is the circular mean
    of phi_ij - j 2 pi / N over all walls (least squares with the interior angles fixed).
    ``use`` (per segment (N,) bool) restricts theta to the walls measured from their points:
    an imputed wall's azimuth comes from the others."""
    step = 2 * np.pi / n_sides
    use = use if use is not None else [np.ones(len(ph), dtype=bool) for ph in phi]
    allphi = np.concatenate([ph[u] for ph, u in zip(phi, use)])
    theta0 = np.arctan2(np.sum(np.sin(n_sides * allphi)), np.sum(np.cos(n_sides * allphi))) / n_sides
    numbering = []
    for ph in phi:
        j = np.mod(np.rint((ph - theta0) / step).astype(int), n_sides)
        if len(set(j.tolist())) != n_sides:
            raise ValueError("walls of a segment do not map one-to-one onto the polygon directions")
        numbering.append(j)
    dev = np.concatenate([(ph - j * step)[u] for ph, j, u in zip(phi, numbering, use)])
    theta = circular_mean(dev)
    shift = int(np.rint(theta / step))
    theta -= shift * step
    if theta <= -np.pi / n_sides:
        theta += step
        shift -= 1
    numbering = [np.mod(j + shift, n_sides) for j in numbering]
    return float(theta), numbering


def cardinal_rotation(theta: float, shift: int, n_sides: int) -> np.ndarray:
    """R_Z(2 c pi / N - theta) (Eq. 17)."""
    return rz(2 * shift * np.pi / n_sides - theta)


def wall_labels(n_sides: int) -> list[str]:
    """Compass label of each wall eta (its normal at azimuth eta 360/N, math angle from +X):
    the nearest of the 16 points (ties: the earlier in COMPASS16), suffixed with eta where
    two walls would share one."""
    names = [compass16(eta * 360.0 / n_sides) for eta in range(n_sides)]
    return [f"{nm}{eta}" if names.count(nm) > 1 else nm for eta, nm in enumerate(names)]


def rotations_to_z(v: np.ndarray) -> np.ndarray:
    """Minimal rotations (R, 3, 3) taking unit vectors (R, 3) to +Z (Rodrigues, spec 9)."""
    v = unit(v)
    axis = np.cross(v, [0.0, 0.0, 1.0])
    s = np.linalg.norm(axis, axis=1)
    return rodrigues(axis / np.where(s > 1e-15, s, 1.0)[:, None], s, v[:, 2])


def rotations_about_z(angle: np.ndarray) -> np.ndarray:
    """Active rotations (R, 3, 3) about +Z."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((len(angle), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def cardinal(batch: Batch, geo: Geometry, frame: Frame):
    """theta (R,) (spec 10) with the estimate's wall numbering, the segments' verticalization
    rotations (list of (R, 3, 3)) and the cardinal rotations R_Z(2 c pi / N - theta) (R, 3, 3)."""
    step = 2 * np.pi / frame.n_sides
    rots = [rotations_to_z(d) for d in geo.axis_dir]
    dev = []
    for i, rot in enumerate(rots):
        nv = np.einsum("rij,rnj->rni", rot, batch.normals[i])
        phi = np.arctan2(nv[..., 1], nv[..., 0])
        # every wall: theta is the mean over the polygon's walls (spec 10), an imputed wall's
        # azimuth with the scatter the replicates draw for it
        dev.append(phi - frame.numbering[i] * step)
    dev = np.concatenate(dev, axis=1)
    theta = np.angle(np.mean(np.exp(1j * dev), axis=1))
    return theta, rots, rotations_about_z(2 * frame.shift * np.pi / frame.n_sides - theta)
