"""Plane surfaces near the tower that are not its walls (a neighbouring facade, a fence, a
buttress): found so that the report can say what it left out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.detect.tower import BELOW_M, Tower

STRAY_REACH_M = 3.0  # plane surfaces this close to the polygon (or inside its margin) are reported
STRAY_MIN_AREA_M2 = 2.0  # ... when at least this large
STRAY_TOL_M = 0.1  # a stray plane's patches lie within this of it
STRAY_MIN_OUT_M = 0.15  # a stray plane stands at least this far outside the tower's polygon
STRAY_MAX = 6  # at most this many are reported (the largest)
STRAY_HYPOTHESES = 400  # patches tried as a stray plane's hypothesis per round
STRAY_ALIGN_DEG = 10.0  # ... and the patches of that plane face within this of it


@dataclass(frozen=True)
class StrayPlane:
    """A plane surface near the tower that is not one of its walls (a facade, a fence, a
    buttress): the math azimuth (deg) of its normal turned away from the tower, its distance
    (m) outside the tower's polygon, its area (m^2, patches x cell area), its height range."""

    azimuth_deg: float
    distance_m: float
    area_m2: float
    z_lo: float
    z_hi: float


def stray_planes(tower: Tower) -> list[StrayPlane]:
    """The largest plane surfaces near the tower whose patches are wall-like but on none of its
    walls: found by a sequential RANSAC on the patches (each patch a hypothesis of its own
    plane), so that the report can say what it left out."""
    cells = tower.cells
    wl = cells.wall_like() & (tower.cell_dir < 0)
    if not wl.any():
        return []
    z = cells.mean[:, 2]
    rel = cells.mean[:, :2] - tower.centre_at(z)
    outside = (rel @ tower.directions().T - tower.apothem_at(z)[:, None]).max(axis=1)
    idx = np.flatnonzero(wl & (outside < STRAY_REACH_M) & (z > tower.z_lo - BELOW_M) & (z < tower.z_hi + 1.0))
    n2 = cells.normal[idx, :2] / np.linalg.norm(cells.normal[idx, :2], axis=1, keepdims=True)
    xy, left, out = cells.mean[idx, :2], np.ones(len(idx), dtype=bool), []
    area_per = cells.size**2
    while left.sum() * area_per >= STRAY_MIN_AREA_M2 and len(out) < STRAY_MAX:
        cand = np.flatnonzero(left)
        sub = cand if len(cand) <= STRAY_HYPOTHESES else cand[:: len(cand) // STRAY_HYPOTHESES + 1]
        dist = np.abs(np.einsum("hcj,hj->hc", xy[None, cand] - xy[sub][:, None], n2[sub]))
        aligned = np.abs(n2[sub] @ n2[cand].T) > np.cos(np.radians(STRAY_ALIGN_DEG))
        support = ((dist < STRAY_TOL_M) & aligned).sum(axis=1)
        best = int(np.argmax(support))
        members = cand[(dist[best] < STRAY_TOL_M) & aligned[best]]
        if len(members) * area_per < STRAY_MIN_AREA_M2:
            break
        left[members] = False
        m = idx[members]
        n = n2[sub[best]]
        c = xy[members].mean(axis=0) - tower.centre_at(z[m].mean())
        n = n if n @ c >= 0 else -n
        plane = StrayPlane(
            azimuth_deg=float(np.degrees(np.arctan2(n[1], n[0])) % 360),
            distance_m=float(np.median(outside[m])),
            area_m2=float(len(members) * area_per),
            z_lo=float(z[m].min()),
            z_hi=float(z[m].max()),
        )
        if plane.distance_m > STRAY_MIN_OUT_M:  # nearer: the tower's own corners and odd patches
            out.append(plane)
    return out
