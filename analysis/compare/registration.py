"""The rigid transform that brings analysis B into A's frame, with its covariance (spec 15).

The paper's harmonization (each scan's segment-1 verticalization, cardinal R_Z and shift to
P'_min, composed: :func:`start`) is the starting value and the prior; it is refined by a
weighted least squares of the matched wall planes (segment and cardinal label), each wall
weighted by the covariance of its plane at its inliers' centroid (the report's
``plane_point`` and ``plane_cov``, from the bootstrap, spec 19). A wall whose planes disagree
beyond chance (a changed wall, a segment that moved) is left out, and the fit repeated, so a
change between epochs does not bend the registration. The transform, about A's P'_min ``c``:

    p_A = c + R (p_B - c) + t

Rotations are small-angle vectors (rad) in A's frame. A direction that the planes cannot
constrain (a single segment's walls say little about the height) keeps the paper's value and
its uncertainty, and is named in ``unconstrained``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.compare.c2c import cardinal_transform
from analysis.core.geometry import plane_basis, rodrigues
from analysis.errors import PairError
from analysis.results import Report
from analysis.uncertainty.bootstrap import SIGMA_FLOOR

# a matched wall whose three residuals (offset, two tilts) pass this chi-square (3 degrees of
# freedom, 0.1 %) is taken as changed between the scans and left out of the fit
CHI2_CUT = 16.27
# the registration fails (bad_pair) when its median wall residual is beyond this many sigmas
BAD_PAIR_SIGMAS = 10.0
# ... or when fewer walls than this (or than half the matched ones) agree with it
MIN_WALLS = 4
MAX_ITERATIONS = 12
CONVERGED = 1e-10  # the last step's size, rad and m
PARAMETERS = (
    "rotation about x",
    "rotation about y",
    "rotation about z",
    "translation x",
    "translation y",
    "translation z",
)


@dataclass(frozen=True)
class WallResidual:
    """One matched wall: segment (1-based), eta, label; B's plane against A's at A's plane point
    after the registration: offset (m, B outside A positive), tilts along and up the wall
    (rad); chi2 (3 dof); used in the fit or left out as changed."""

    segment: int
    eta: int
    label: str
    offset_m: float
    tilt_along_rad: float
    tilt_up_rad: float
    chi2: float
    used: bool


@dataclass(frozen=True)
class Registration:
    """``p_A = centre + rotation (p_B - centre) + translation``; ``covariance`` (6, 6) of the
    (rotation vector rad, translation m) about the estimate; ``start_*`` the paper's transform;
    ``residuals`` per matched wall; ``unconstrained`` the parameters the planes do not fix."""

    centre: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    start_rotation: np.ndarray
    start_translation: np.ndarray
    residuals: tuple[WallResidual, ...]
    unconstrained: tuple[str, ...]

    def apply(self, points_b: np.ndarray) -> np.ndarray:
        """Points (M, 3) of B's frame in A's frame."""
        return self.centre + (np.asarray(points_b, dtype=float) - self.centre) @ self.rotation.T + self.translation

    def centre_in_place(self, points_b: np.ndarray) -> None:
        """Points (M, 3) float64 of B's frame made A's frame less ``centre``, in place (one
        temporary of M x 3 instead of three: two 10M-point clouds are 480 MB)."""
        points_b -= self.centre
        points_b[:] = points_b @ self.rotation.T
        points_b += self.translation

    def turn(self, vectors_b: np.ndarray) -> np.ndarray:
        """Directions (M, 3) of B's frame in A's frame."""
        return np.asarray(vectors_b, dtype=float) @ self.rotation.T

    def normal_sigma(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """The sigma (M,) (m) of where B's mapped surface lies along ``normals`` at ``points``
        (both (M, 3), A's frame): the registration's covariance propagated to each point."""
        lever = np.cross(points - self.centre, normals)  # d(n . p) / d(rotation vector)
        jac = np.concatenate([lever, normals], axis=1)  # (M, 6)
        return np.sqrt(np.maximum(np.einsum("mi,ij,mj->m", jac, self.covariance, jac), 0.0))

    @property
    def rotation_vector(self) -> np.ndarray:
        return _rotation_vector(self.rotation)

    def to_dict(self) -> dict:
        sig = np.sqrt(np.maximum(np.diag(self.covariance), 0.0))
        used = [r for r in self.residuals if r.used]
        norm = np.sqrt([r.chi2 / 3 for r in used]) if used else np.zeros(0)
        return {
            "centre_m": self.centre.tolist(),
            "rotation_deg": np.degrees(self.rotation_vector).tolist(),
            "rotation_sigma_deg": np.degrees(sig[:3]).tolist(),
            "translation_m": self.translation.tolist(),
            "translation_sigma_m": sig[3:].tolist(),
            "covariance": self.covariance.tolist(),
            "covariance_units": "rotation vector (rad, 3), translation (m, 3), about centre_m",
            "start": {
                "rotation_deg": np.degrees(_rotation_vector(self.start_rotation)).tolist(),
                "translation_m": self.start_translation.tolist(),
            },
            "walls_matched": len(self.residuals),
            "walls_used": len(used),
            "normalized_residual_rms": float(np.sqrt(np.mean(norm**2))) if norm.size else None,
            "normalized_residual_max": float(norm.max()) if norm.size else None,
            "unconstrained": list(self.unconstrained),
            "residuals": [
                {
                    "segment": r.segment,
                    "eta": r.eta,
                    "label": r.label,
                    "offset_m": r.offset_m,
                    "tilt_along_deg": float(np.degrees(r.tilt_along_rad)),
                    "tilt_up_deg": float(np.degrees(r.tilt_up_rad)),
                    "chi2": r.chi2,
                    "used": r.used,
                }
                for r in self.residuals
            ],
        }


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _exp(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (rad)."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-15:
        return np.eye(3) + _skew(w)
    return rodrigues(w / angle, np.sin(angle), np.cos(angle))


def _rotation_vector(r: np.ndarray) -> np.ndarray:
    """The rotation vector (rad) of a rotation matrix."""
    angle = float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return axis * (0.5 if angle < 1e-9 else angle / (2 * np.sin(angle)))


def start(a: Report, b: Report) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, R, t) of the paper's harmonization: B's cardinal frame taken onto A's
    (p_A = P_A + R_A^T R_B (p_B - P_B)), written about A's P'_min."""
    ra, pa = cardinal_transform(a)
    rb, pb = cardinal_transform(b)
    rot = ra.T @ rb
    return pa, rot, rot @ (pa - pb)


def prior_sigma(a: Report, b: Report) -> np.ndarray:
    """(6,) the paper's transform's own uncertainty: both scans' segment-1 axis tilts and
    cardinal angles (rad), and both P'_min (m)."""
    sig = []
    for rep in (a, b):
        ax = rep.segments[0].axis
        d = np.asarray(ax.direction_sigma or [np.nan] * 3, dtype=float)
        bot = np.asarray(ax.bottom_sigma or [np.nan] * 3, dtype=float)
        theta = np.radians(rep.cardinal_angle_deg_sigma) if rep.cardinal_angle_deg_sigma else np.nan
        sig.append(np.r_[d[1], d[0], theta, bot])  # a tilt towards +y turns about x, towards +x about y
    out = np.sqrt(np.nansum(np.square(sig), axis=0))
    return np.where(out > 0, out, SIGMA_FLOOR)


@dataclass(frozen=True)
class _Wall:
    """One matched wall: A's plane point, normal, in-plane basis (along, up) and the covariance
    of (tilt along, tilt up, offset) there; B's plane point, normal and covariance in B's frame."""

    segment: int
    eta: int
    label: str
    qa: np.ndarray
    na: np.ndarray
    basis: np.ndarray
    cov_a: np.ndarray
    qb: np.ndarray
    nb: np.ndarray
    cov_b: np.ndarray


def _matched(a: Report, b: Report) -> list[_Wall]:
    """The walls measured from their own points in both analyses (imputed walls carry no plane
    of their own), with their plane points and covariances."""
    out = []
    for sa, sb in zip(a.segments, b.segments):
        for wa, wb in zip(sa.walls, sb.walls):
            if "imputed" in (wa.status, wb.status) or None in (
                wa.plane_point,
                wb.plane_point,
                wa.plane_cov,
                wb.plane_cov,
            ):
                continue
            na, nb = np.asarray(wa.plane[:3], dtype=float), np.asarray(wb.plane[:3], dtype=float)
            out.append(
                _Wall(
                    sa.index,
                    wa.eta,
                    wa.label,
                    np.asarray(wa.plane_point, dtype=float),
                    na,
                    plane_basis(na),
                    np.asarray(wa.plane_cov, dtype=float),
                    np.asarray(wb.plane_point, dtype=float),
                    nb,
                    np.asarray(wb.plane_cov, dtype=float),
                )
            )
    return out


def _transported(cov: np.ndarray, basis: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """A plane's (tilt along, tilt up, offset) covariance moved ``shift`` (3,) along the plane:
    the offset there is offset + tilt . shift."""
    m = np.eye(3)
    m[2, :2] = basis @ shift
    return m @ cov @ m.T


def _residuals(walls: list[_Wall], c: np.ndarray, rot: np.ndarray, t: np.ndarray):
    """Per wall the residual (3,) of B's mapped plane against A's at A's point (tilt along,
    tilt up, offset), its Jacobian (3, 6) in a small rotation about ``c`` and translation,
    and its covariance (3, 3)."""
    res, jac, cov = [], [], []
    for w in walls:
        q = c + rot @ (w.qb - c) + t
        n = rot @ w.nb
        r = np.r_[w.basis @ n, n @ (q - w.qa)]  # offset: B's plane at A's point, outward positive
        j = np.zeros((3, 6))
        j[0, :3], j[1, :3] = np.cross(n, w.basis[0]), np.cross(n, w.basis[1])
        j[2, :3], j[2, 3:] = np.cross(w.qa - c, n), n  # the plane turned about c, read at A's point
        shift_b = rot.T @ (w.qa - q)  # A's point, seen from B's point, in B's frame
        cov_b = _transported(w.cov_b, plane_basis(w.nb), shift_b)
        res.append(r), jac.append(j), cov.append(w.cov_a + cov_b)
    return np.array(res), np.array(jac), np.array(cov)


def _chi2(res: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.einsum("ki,kij,kj->k", res, np.linalg.inv(cov), res)


def _step(res, jac, cov, used, x, prior_var):
    """The Gauss-Newton step (6,) on the used walls with the prior, and the normal matrix."""
    w = np.linalg.inv(cov[used])
    data = np.einsum("kai,kab,kbj->ij", jac[used], w, jac[used])
    normal = data + np.diag(1.0 / prior_var)
    rhs = np.einsum("kai,kab,kb->i", jac[used], w, res[used]) + x / prior_var
    return -np.linalg.solve(normal, rhs), normal, data


def _unconstrained(data: np.ndarray, prior_var: np.ndarray) -> tuple[str, ...]:
    """The parameters whose variance from the planes alone exceeds the paper's transform's."""
    scale = np.sqrt(prior_var)
    alone = np.diag(np.linalg.pinv(data * np.outer(scale, scale), rcond=1e-12))
    return tuple(name for name, v in zip(PARAMETERS, alone) if not v < 1.0)


def register(a: Report, b: Report) -> Registration:
    """The registration of B onto A (see the module); PairError (``bad_pair``) when the
    walls do not agree with any rigid motion (other towers, or a failed analysis)."""
    walls = _matched(a, b)
    if len(walls) < MIN_WALLS:
        raise PairError(
            f"only {len(walls)} walls are measured in both analyses; a registration needs {MIN_WALLS}: "
            "the scans do not see the same walls."
        )
    c, r0, t0 = start(a, b)
    prior_var = prior_sigma(a, b) ** 2
    rot, t, x = r0.copy(), t0.copy(), np.zeros(6)
    used = np.ones(len(walls), dtype=bool)
    for it in range(MAX_ITERATIONS):
        res, jac, cov = _residuals(walls, c, rot, t)
        if it:  # the first step on every wall; then the walls that agree with the motion
            used = _agreeing(_chi2(res, cov))
        step, normal, data = _step(res, jac, cov, used, x, prior_var)
        turn = _exp(step[:3])
        rot, t = turn @ rot, turn @ t + step[3:]
        x += step
        if np.abs(step).max() < CONVERGED and it:
            break
    res, jac, cov = _residuals(walls, c, rot, t)
    chi2 = _chi2(res, cov)
    used = _agreeing(chi2)
    _, normal, data = _step(res, jac, cov, used, x, prior_var)
    _check(walls, chi2, used)
    dof = max(3 * int(used.sum()) - 6, 1)
    covariance = np.linalg.inv(normal) * max(1.0, float(chi2[used].sum()) / dof)
    out = tuple(
        WallResidual(w.segment, w.eta, w.label, float(r[2]), float(r[0]), float(r[1]), float(k), bool(u))
        for w, r, k, u in zip(walls, res, chi2, used)
    )
    return Registration(c, rot, t, covariance, r0, t0, out, _unconstrained(data, prior_var))


def _agreeing(chi2: np.ndarray) -> np.ndarray:
    """The walls within CHI2_CUT; when fewer than half are, the better half (a start too far
    off puts every wall beyond the cut at first)."""
    used = chi2 < CHI2_CUT
    if used.sum() < max(MIN_WALLS, len(chi2) // 2):
        used = chi2 <= np.sort(chi2)[max(MIN_WALLS, len(chi2) // 2) - 1]
    return used


def _check(walls: list[_Wall], chi2: np.ndarray, used: np.ndarray) -> None:
    """PairError when the walls that agree are too few or agree too badly (median beyond
    BAD_PAIR_SIGMAS): the two analyses are not of one tower, or one of them failed."""
    median = float(np.sqrt(np.median(chi2) / 3))
    agree = int((chi2 < CHI2_CUT).sum())
    if median > BAD_PAIR_SIGMAS or agree < max(MIN_WALLS, len(walls) // 2):
        worst = walls[int(np.argmax(chi2))]
        raise PairError(
            f"the two analyses' walls agree with no rigid motion: the median wall residual is {median:.1f} sigma "
            f"(beyond {BAD_PAIR_SIGMAS:g}), {agree} of {len(walls)} walls agree, the worst is segment "
            f"{worst.segment}, wall {worst.label} at {np.sqrt(chi2.max() / 3):.1f} sigma: compare two scans of one "
            "tower, analysed with the same N and segments."
        )
