"""The regular polygon of one height band (spec 1, 20): the orientation peaks of the
wall-like patches' normals, then a RANSAC over triples of patches of the model "each wall
patch lies on the line at the apothem a from the centre c along its own polygon direction",
with the sign of every patch normal free (a patch sees one side of its wall). The band's
polygon is the (c, a) that most patches of distinct directions, each in its own sector,
agree with; a facade beside the tower, a fence or a buttress agree with no such polygon."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core import jit as _jit
from analysis.core.geometry import wrap_rad

SNAP = 0.25  # a patch belongs to a polygon direction when its normal is within SNAP * 2 pi / N of it
# a polygon hypothesis counts the patches within this of its apothem: the walls' scatter about a
# regular polygon (2 cm), a band's taper (1-2 cm) and patch noise (1-2 cm, ALS), not a facade 0.3 m off
SCORE_TOL_M, SCORE_TOL_REL = 0.08, 0.01
TIGHT_TOL_M = 0.04  # the refined polygon's tolerance: 3 MAD of its walls' residuals plus this
SECTOR_SLACK = 1.15  # a patch lies in its wall's sector, widened by 15 % (damaged corners, lean)
HYPOTHESES = 120  # triples of patches per band; x 8 signs. Enough: a third of the patches are the tower's
SCORE_MAX = 2500  # patches a band's hypotheses are scored on


def orientations(normals: np.ndarray, n_sides: int, peaks: int = 2) -> list[float]:
    """Candidate polygon orientations theta0 (rad, in [0, 2 pi / N)) from the azimuths of
    sign-free normals (K, 3): the strongest peaks of their 2N-fold histogram, each with the
    alternative half a step away (the 2N-fold angle cannot tell them apart)."""
    step = 2 * np.pi / n_sides
    phi = np.arctan2(normals[:, 1], normals[:, 0])
    folded = np.mod(2 * n_sides * phi, 2 * np.pi)
    bins = 180
    hist = np.bincount((folded / (2 * np.pi) * bins).astype(int) % bins, minlength=bins).astype(float)
    kernel = np.exp(-0.5 * (np.arange(-6, 7) / 2.0) ** 2)
    smooth = np.convolve(np.r_[hist[-6:], hist, hist[:6]], kernel, mode="same")[6:-6]
    out = []
    for _ in range(peaks):
        b = int(np.argmax(smooth))
        if smooth[b] <= 0:
            break
        # the peak's circular mean, from the cells within two bins of it
        centre = (b + 0.5) / bins * 2 * np.pi
        near = np.abs(np.angle(np.exp(1j * (folded - centre)))) < 2 * 2 * np.pi / bins
        ang = np.angle(np.mean(np.exp(1j * folded[near]))) if near.any() else centre
        theta = np.mod(ang, 2 * np.pi) / (2 * n_sides)
        out += [theta, np.mod(theta + step / 2, step)]
        smooth[np.abs(np.angle(np.exp(1j * ((np.arange(bins) + 0.5) / bins * 2 * np.pi - centre)))) < 0.6] = 0
    return out


@dataclass(frozen=True)
class BandPatches:
    """The wall-like patches of one height band: positions (C, 2), unit horizontal normals
    (C, 2) (sign free), heights (C,), and their indices among all cells."""

    xy: np.ndarray
    n2: np.ndarray
    z: np.ndarray
    index: np.ndarray


def facing(n2: np.ndarray, theta0: float, n_sides: int):
    """For each patch and each sign of its normal (+, -): the polygon direction k (C,) it
    snaps to, whether it is within SNAP of it, and that direction's unit vector (C, 2)."""
    step = 2 * np.pi / n_sides
    out = []
    for sgn in (1.0, -1.0):
        phi = np.arctan2(sgn * n2[:, 1], sgn * n2[:, 0])
        k = np.rint((phi - theta0) / step)
        ok = np.abs(wrap_rad(phi - theta0 - k * step)) < SNAP * step
        a = theta0 + k * step
        out.append((np.mod(k, n_sides).astype(np.int64), ok, np.column_stack([np.cos(a), np.sin(a)])))
    return out


def on_polygon(xy, n2, cand: np.ndarray, theta0: float, n_sides: int, tol=None):
    """For polygon hypotheses ``cand`` (H, 3) = (c_x, c_y, a) and patches: (H, C) support mask
    and the (H, C) direction index k of each patch (its normal turned outward from c).
    ``tol``: the apothem tolerance (m): a number, a pair (below, above) a, or by default
    SCORE_TOL_M + SCORE_TOL_REL * a.

    A patch supports a polygon when, its normal turned away from the centre, it faces one of
    the polygon's directions (within SNAP), lies within the tolerance of that wall's line and
    within the wall's sector (widened by SECTOR_SLACK). The angles are taken per patch once;
    per hypothesis the tests are products and comparisons (cos of the sector's half angle)."""
    step = 2 * np.pi / n_sides
    (kp, okp, up), (km, okm, um) = facing(n2, theta0, n_sides)
    rx = xy[None, :, 0] - cand[:, 0:1]
    ry = xy[None, :, 1] - cand[:, 1:2]
    proj = rx * n2[None, :, 0] + ry * n2[None, :, 1]
    plus = proj >= 0
    tol = SCORE_TOL_M + SCORE_TOL_REL * cand[:, 2:3] if tol is None else tol
    below, above = (tol, tol) if np.ndim(tol) == 0 or np.shape(tol) != (2,) else tol
    off = np.abs(proj) - cand[:, 2:3]
    along = np.where(plus, rx * up[None, :, 0] + ry * up[None, :, 1], rx * um[None, :, 0] + ry * um[None, :, 1])
    in_sector = along > np.hypot(rx, ry) * np.cos(min(SECTOR_SLACK * step / 2, np.pi))
    ok = (off > -below) & (off < above) & np.where(plus, okp[None], okm[None]) & in_sector
    return ok, np.where(plus, kp[None], km[None])


@_jit.jit
def _support_kernel(xy, n2, cand, kp, okp, up, km, okm, um, cos_sector, tol_m, tol_rel, n_sides, count, dirs):
    seen = np.zeros(n_sides, dtype=np.bool_)
    for h in range(cand.shape[0]):
        cx, cy, a = cand[h, 0], cand[h, 1], cand[h, 2]
        tol = tol_m + tol_rel * a
        seen[:] = False
        for c in range(xy.shape[0]):
            rx, ry = xy[c, 0] - cx, xy[c, 1] - cy
            proj = rx * n2[c, 0] + ry * n2[c, 1]
            off = abs(proj) - a
            if off <= -tol or off >= tol:
                continue
            if proj >= 0:
                if not okp[c] or rx * up[c, 0] + ry * up[c, 1] <= np.sqrt(rx * rx + ry * ry) * cos_sector:
                    continue
                k = kp[c]
            else:
                if not okm[c] or rx * um[c, 0] + ry * um[c, 1] <= np.sqrt(rx * rx + ry * ry) * cos_sector:
                    continue
                k = km[c]
            count[h] += 1
            if not seen[k]:
                seen[k] = True
                dirs[h] += 1


def support(xy, n2, cand: np.ndarray, theta0: float, n_sides: int) -> tuple[np.ndarray, np.ndarray]:
    """``on_polygon`` with the default tolerance, reduced: per hypothesis (H,) the number of
    supporting patches and of distinct directions among them (one compiled loop, no (H, C)
    arrays)."""
    step = 2 * np.pi / n_sides
    (kp, okp, up), (km, okm, um) = facing(n2, theta0, n_sides)
    count = np.zeros(len(cand), dtype=np.int64)
    dirs = np.zeros(len(cand), dtype=np.int64)
    _support_kernel(
        np.ascontiguousarray(xy, dtype=float),
        np.ascontiguousarray(n2, dtype=float),
        np.ascontiguousarray(cand, dtype=float),
        kp,
        okp,
        up,
        km,
        okm,
        um,
        float(np.cos(min(SECTOR_SLACK * step / 2, np.pi))),
        SCORE_TOL_M,
        SCORE_TOL_REL,
        n_sides,
        count,
        dirs,
    )
    return count, dirs


def hypotheses(p: BandPatches, theta0: float, n_sides: int, rng) -> np.ndarray:
    """Polygons (H, 3) through triples of patches, for every choice of their normals' signs,
    kept when the three patches lie on it in three distinct directions."""
    c = len(p.xy)
    tri = rng.integers(0, c, (HYPOTHESES, 3))
    signs = np.array([[a, b, d] for a in (1, -1) for b in (1, -1) for d in (1, -1)], dtype=float)
    n = p.n2[tri][:, None] * signs[None, :, :, None]  # (H, 8, 3, 2)
    s = np.einsum("htj,htj->ht", p.n2[tri], p.xy[tri])[:, None] * signs[None]
    a = np.concatenate([n, np.ones((*n.shape[:3], 1))], axis=3).reshape(-1, 3, 3)
    b = s.reshape(-1, 3)
    good = np.abs(np.linalg.det(a)) > 1e-3
    sol = np.linalg.solve(a[good], b[good][..., None])[..., 0]
    sol = sol[(sol[:, 2] > 0.5) & (sol[:, 2] < 60.0)]
    if not len(sol):
        return sol
    count, _ = support(p.xy, p.n2, sol, theta0, n_sides)
    return sol[count >= 3]


def fit_band(p: BandPatches, theta0: float, n_sides: int, rng) -> tuple[np.ndarray, np.ndarray, int] | None:
    """The band's polygon (c_x, c_y, a), its supporting patches (mask over the band's) and how
    many directions they cover; None when no polygon is supported."""
    if len(p.xy) < 3:
        return None
    cand = hypotheses(p, theta0, n_sides, rng)
    if not len(cand):
        return None
    ev = np.arange(len(p.xy)) if len(p.xy) <= SCORE_MAX else rng.choice(len(p.xy), SCORE_MAX, replace=False)
    count, dirs = support(p.xy[ev], p.n2[ev], cand, theta0, n_sides)
    score = count * np.minimum(dirs, n_sides)
    best = cand[int(np.argmax(score))]
    step = 2 * np.pi / n_sides
    tol = None
    for _ in range(3):  # least squares on the supporting patches, along their exact directions,
        # the tolerance shrinking to the walls' own scatter (a facade 0.5 m away drops out)
        ok1, k1 = on_polygon(p.xy, p.n2, best[None], theta0, n_sides, tol)
        ok1, k1 = ok1[0], k1[0]
        if ok1.sum() < 3 or len(np.unique(k1[ok1])) < 3:
            return None
        u = np.column_stack([np.cos(theta0 + k1[ok1] * step), np.sin(theta0 + k1[ok1] * step)])
        rows = np.column_stack([u, np.ones(len(u))])
        rhs = np.einsum("ij,ij->i", u, p.xy[ok1])
        best = np.linalg.lstsq(rows, rhs, rcond=None)[0]
        res = rhs - rows @ best
        tol = float(
            np.clip(
                3 * 1.4826 * np.median(np.abs(res - np.median(res))) + TIGHT_TOL_M,
                TIGHT_TOL_M,
                SCORE_TOL_M + SCORE_TOL_REL * best[2],
            )
        )
    ok1, k1 = on_polygon(p.xy, p.n2, best[None], theta0, n_sides)
    return best, ok1[0], len(np.unique(k1[0][ok1[0]]))
