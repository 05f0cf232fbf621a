"""Where the tower changed: M3C2's significant core points grouped into patches, and the
distances summed up per wall and per segment (spec 15).

A patch is a set of connected cells (8-neighbours on one wall's PCSE grid) whose core points
are significant with one sign. Its median has the sigma of a median of its core points'
distances, each with its M3C2 spread sigma, the points counted once per cylinder (neighbouring
cylinders overlap when the radius exceeds half a cell), plus the registration's sigma there,
which every core point of the patch shares:

    sigma^2 = MEDIAN_EFFICIENCY^2 mean(s_i^2) / k_eff + mean(sigma_reg,i)^2
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import ndimage

from analysis.compare.differences import MEDIAN_EFFICIENCY
from analysis.compare.m3c2 import CORE_CELL_M, Distances

EIGHT = np.ones((3, 3), dtype=bool)  # cells touching at a corner are one patch


@dataclass(frozen=True)
class Patch:
    """Connected significant cells of one sign on one wall: ``segment`` (1-based), ``eta``,
    ``label``; ``sign`` +1 (B outside A) or -1; ``cells``, ``area_m2``; ``centre_pcse`` (x, y
    m); ``centre`` (x, y, z) in A's frame F0; ``median_m`` and ``sigma_m``; ``peak_m`` the
    distance of largest magnitude; ``index`` the core points (into the Distances arrays)."""

    segment: int
    eta: int
    label: str
    sign: int
    cells: int
    area_m2: float
    centre_pcse: tuple[float, float]
    centre: tuple[float, float, float]
    median_m: float
    sigma_m: float
    peak_m: float
    index: np.ndarray

    def to_dict(self) -> dict:
        out = asdict(self)
        out.pop("index")
        out["wall"] = self.eta + 1  # 1-based, as the CSV's and the report's wall labels
        out["centre_pcse"], out["centre"] = list(self.centre_pcse), list(self.centre)
        return out


@dataclass(frozen=True)
class Summary:
    """The distances of one wall (``eta`` set) or one segment (``eta`` None): core points,
    median and IQR (m), the share and area (m^2) that is significant, and its largest patch."""

    segment: int
    eta: int | None
    label: str | None
    core_points: int
    median_m: float | None
    iqr_m: float | None
    significant_fraction: float
    significant_area_m2: float
    largest_patch: Patch | None

    def to_dict(self) -> dict:
        out = {k: v for k, v in asdict(self).items() if k != "largest_patch"}
        if self.eta is not None:
            out["wall"] = self.eta + 1
        else:
            out.pop("eta"), out.pop("label")
        big = self.largest_patch
        out["largest_patch"] = (
            None
            if big is None
            else {
                k: v
                for k, v in big.to_dict().items()
                if k in ("sign", "area_m2", "median_m", "sigma_m", "centre_pcse", "centre", "wall", "segment")
            }
        )
        return out


def patch_sigma(dist: Distances, idx: np.ndarray) -> float:
    """The sigma (m) of a patch's median (module docstring)."""
    overlap = min(1.0, CORE_CELL_M**2 / (np.pi * dist.radius_m**2))  # core points per independent cylinder
    k_eff = max(1.0, len(idx) * overlap)
    rand2 = MEDIAN_EFFICIENCY**2 * float(np.mean(dist.random[idx] ** 2)) / k_eff
    return float(np.sqrt(rand2 + float(np.mean(dist.registration[idx])) ** 2))


def _wall_patches(dist: Distances, members: np.ndarray, labels: list[str]) -> list[Patch]:
    """The patches of one wall's core points ``members`` (indices)."""
    core = dist.core
    col, row = core.col[members], core.row[members]
    c0, r0 = col.min(), row.min()
    shape = (int(row.max() - r0) + 1, int(col.max() - c0) + 1)
    out = []
    for sign in (1, -1):
        grid = np.full(shape, -1, dtype=np.int64)
        sel = dist.significant[members] & (np.sign(dist.distance[members]) == sign)
        grid[row[sel] - r0, col[sel] - c0] = members[sel]
        lab, count = ndimage.label(grid >= 0, structure=EIGHT)
        for k in range(1, count + 1):
            idx = np.sort(grid[lab == k])
            seg, eta = int(core.segment[idx[0]]), int(core.eta[idx[0]])
            d = dist.distance[idx]
            out.append(
                Patch(
                    segment=seg,
                    eta=eta,
                    label=labels[eta],
                    sign=sign,
                    cells=len(idx),
                    area_m2=len(idx) * CORE_CELL_M**2,
                    centre_pcse=(float(core.x_pcse[idx].mean()), float(core.y_pcse[idx].mean())),
                    centre=tuple(float(v) for v in core.xyz[idx].mean(axis=0)),
                    median_m=float(np.median(d)),
                    sigma_m=patch_sigma(dist, idx),
                    peak_m=float(d[np.argmax(np.abs(d))]),
                    index=idx,
                )
            )
    return out


def _summary(dist: Distances, members: np.ndarray, seg: int, eta, label, patches: list[Patch]) -> Summary:
    d = dist.distance[members]
    d = d[np.isfinite(d)]
    sig = dist.significant[members]
    q25, q50, q75 = np.percentile(d, [25, 50, 75]) if d.size else (np.nan,) * 3
    return Summary(
        segment=seg,
        eta=eta,
        label=label,
        core_points=int(len(members)),
        median_m=float(q50) if d.size else None,
        iqr_m=float(q75 - q25) if d.size else None,
        significant_fraction=float(sig.mean()) if len(members) else 0.0,
        significant_area_m2=float(sig.sum()) * CORE_CELL_M**2,
        largest_patch=max(patches, key=lambda p: p.area_m2, default=None),
    )


def patches_and_summaries(dist: Distances, labels: list[str]) -> tuple[list[Patch], list[Summary], list[Summary]]:
    """Every patch (largest first), the per-wall summaries and the per-segment summaries, of
    the M3C2 distances; ``labels`` the walls' cardinal labels by eta."""
    core = dist.core
    patches, walls, segments = [], [], []
    for seg in np.unique(core.segment):
        in_seg = np.flatnonzero(core.segment == seg)
        seg_patches = []
        for eta in np.unique(core.eta[in_seg]):
            members = in_seg[core.eta[in_seg] == eta]
            wall = _wall_patches(dist, members, labels)
            walls.append(_summary(dist, members, int(seg), int(eta), labels[int(eta)], wall))
            seg_patches += wall
        segments.append(_summary(dist, in_seg, int(seg), None, None, seg_patches))
        patches += seg_patches
    patches.sort(key=lambda p: (-p.area_m2, p.segment, p.eta))
    return patches, walls, segments
