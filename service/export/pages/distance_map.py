"""The clouds' part of comparison.html (spec 15, 21): the registration, Fig. 17 (the M3C2
distances on the unrolled walls and their histogram), the patches and the walls' summaries.

Every core cell (CORE_CELL_M on the sparser analysis's PCSE grid) is one pixel: significant
cells (|d| > LoD95) in the exports' diverging map (:mod:`service.export.colours`, symmetric
about 0, mm; warm where B lies outside A), cells within their level of detection grey, cells
without a core point transparent. The patches that become BCF topics are outlined and
numbered as in the page's table. The histogram marks the median +-LoD95.
"""

from __future__ import annotations

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize

from analysis.compare.clouds import CloudComparison
from analysis.compare.m3c2 import CORE_CELL_M
from service.export.pages import figures
from service.export.pages.page import esc, figure, group, table, value_sigma

GREY = (0.78, 0.78, 0.78, 1.0)  # within the level of detection
HIST_BINS = 60
# the colour scale spans the 99th percentile of the significant |d|, at least this many LoD95s
MIN_RANGE_LODS = 2.0
OUTLINE = "#111111"


def distance_raster(clouds: CloudComparison) -> tuple[np.ndarray, np.ndarray, tuple, float]:
    """(distance mm (H, W) with NaN where no core point, significant (H, W), extent, scale
    mm): one pixel per core cell, row 0 at the bottom."""
    d = clouds.distances
    core = d.core
    col0, row0 = core.col.min(), core.row.min()
    shape = (int(core.row.max() - row0) + 1, int(core.col.max() - col0) + 1)
    dist = np.full(shape, np.nan)
    sig = np.zeros(shape, dtype=bool)
    r, c = core.row - row0, core.col - col0
    dist[r, c] = d.distance * 1000
    sig[r, c] = d.significant
    extent = (col0 * CORE_CELL_M, (col0 + shape[1]) * CORE_CELL_M, row0 * CORE_CELL_M, (row0 + shape[0]) * CORE_CELL_M)
    lod = np.nanmedian(d.lod95) * 1000 if np.isfinite(d.lod95).any() else 1.0
    big = np.abs(dist[sig & np.isfinite(dist)])
    scale = max(MIN_RANGE_LODS * lod, float(np.percentile(big, 99)) if big.size else 0.0)
    return dist, sig, extent, nice_up(scale)


def nice_up(x: float) -> float:
    """The smallest of 1, 2, 5 x 10^k at least ``x`` (> 0; 1 for anything else)."""
    if not np.isfinite(x) or x <= 0:
        return 1.0
    k = 10.0 ** np.floor(np.log10(x))
    return float(min(m * k for m in (1, 2, 5, 10) if m * k >= x * (1 - 1e-12)))


def _rgba(dist: np.ndarray, sig: np.ndarray, norm) -> np.ndarray:
    img = np.zeros((*dist.shape, 4))
    ok = np.isfinite(dist)
    img[ok & ~sig] = GREY
    img[ok & sig] = figures.CMAP(norm(dist[ok & sig]))
    return img


def _outline(ax, clouds: CloudComparison, extent) -> None:
    """Each reported patch's cells outlined, and its number (its row in the page's table)."""
    core = clouds.distances.core
    col0, row0 = core.col.min(), core.row.min()
    for k, patch in enumerate(clouds.reported_patches(), start=1):
        mask = np.zeros((int(core.row.max() - row0) + 3, int(core.col.max() - col0) + 3))
        mask[core.row[patch.index] - row0 + 1, core.col[patch.index] - col0 + 1] = 1.0
        xs = extent[0] + (np.arange(mask.shape[1]) - 0.5) * CORE_CELL_M
        ys = extent[2] + (np.arange(mask.shape[0]) - 0.5) * CORE_CELL_M
        cs = ax.contour(xs, ys, mask, levels=[0.5], colors=OUTLINE, linewidths=0.6)
        cs.set_gid(f"m3c2-patch-{k}")
        ax.annotate(str(k), patch.centre_pcse, fontsize=6, ha="center", va="center", color=OUTLINE)


def m3c2_figure(clouds: CloudComparison, n_sides: int, side_length_m: float):
    """Fig. 17: the map (with its colour bar in mm) over the histogram."""
    dist, sig, extent, scale = distance_raster(clouds)
    norm = Normalize(-scale, scale)
    fig = figures.new_figure(10.0, 7.0)
    top, bottom = fig.subplots(2, 1, height_ratios=[2.4, 1])
    im = top.imshow(_rgba(dist, sig, norm), origin="lower", extent=extent, interpolation="none", aspect="equal")
    im.set_gid("m3c2-image")
    for k in range(n_sides + 1):
        top.axvline(k * side_length_m, color="#444", lw=0.4)
    _outline(top, clouds, extent)
    top.set_xlabel("x_PCSE (m)")
    top.set_ylabel("y_PCSE (m)")
    bar = fig.colorbar(ScalarMappable(norm, figures.CMAP), ax=top, extend="both", shrink=0.8)
    bar.set_label("M3C2 B - A (mm), outward +; grey: within LoD95")
    _histogram(bottom, clouds, scale)
    return fig


def _histogram(ax, clouds: CloudComparison, scale: float) -> None:
    d = clouds.distances
    ok = np.isfinite(d.distance)
    mm = d.distance[ok] * 1000
    span = max(scale, float(np.percentile(np.abs(mm), 99.5)) if mm.size else scale)
    ax.hist(np.clip(mm, -span, span), bins=HIST_BINS, range=(-span, span), color="#7570b3", gid="m3c2-histogram")
    med = float(np.median(mm)) if mm.size else 0.0
    lod = float(np.median(d.lod95[ok])) * 1000 if ok.any() else 0.0
    for x, style in ((med, "-"), (med - lod, "--"), (med + lod, "--")):
        ax.axvline(x, color="#b40426", lw=0.8, ls=style)
    ax.set_xlabel("M3C2 distance B - A (mm); red: the median and +-LoD95 (median over the core points)")
    ax.set_ylabel("core points")
    ax.set_title(
        f"{ok.sum()} core points, median {med:+.2f} mm, LoD95 {lod:.2f} mm, "
        f"{100 * d.significant[ok].mean() if ok.any() else 0:.1f} % significant",
        fontsize=8,
    )


def _mm(v, sigma=None) -> str:
    return "\u2014" if v is None else value_sigma(v, sigma, 1000.0) + " mm"


def _registration_rows(clouds: CloudComparison) -> list:
    reg = clouds.registration.to_dict()
    rot = ", ".join(f"{r:+.4f} \u00b1 {s:.4f}" for r, s in zip(reg["rotation_deg"], reg["rotation_sigma_deg"]))
    tr = ", ".join(
        f"{1000 * t:+.2f} \u00b1 {1000 * s:.2f}" for t, s in zip(reg["translation_m"], reg["translation_sigma_m"])
    )
    rms = reg["normalized_residual_rms"]
    return [
        ("", ["rotation (deg, about x, y, z)", rot]),
        ("", ["translation (mm)", tr]),
        (
            "",
            [
                "walls",
                f"{reg['walls_used']} of {reg['walls_matched']} matched walls agree"
                + ("" if rms is None else f"; residual RMS {rms:.2f} sigma"),
            ],
        ),
        ("", ["not constrained", esc(", ".join(reg["unconstrained"]) or "none")]),
    ]


def _distance_rows(clouds: CloudComparison) -> list:
    m, c2c, nn = clouds.m3c2_dict(), clouds.c2c.stats, clouds.c2c_nn
    return [
        (
            "",
            [
                "M3C2",
                f"{m['measured']} core points on {m['core_points_on'].upper()}'s walls "
                f"({m['core_cell_m']:g} m cells, cylinders of {m['cylinder_radius_m']:.2f} m): median "
                f"{_mm(m['median_m'])}, mean |d| {_mm(m['mean_abs_m'])}, LoD95 {_mm(m['lod95_median_m'])}; "
                f"{100 * m['significant_fraction']:.1f} % significant ({m['significant_area_m2']:.1f} m\u00b2)",
            ],
        ),
        (
            "",
            [
                "cloud to cloud (point to plane)",
                f"{c2c['points']} points of {c2c['from'].upper()}, {100 * c2c['fraction_within']:.1f} % within "
                f"{1000 * c2c['threshold_m']:g} mm: mean {_mm(c2c['mean_m'])}, median {_mm(c2c['median_m'])}, "
                f"RMS {_mm(c2c['rms_m'])}, signed median {_mm(c2c['signed_median_m'])}",
            ],
        ),
        (
            "",
            [
                "c2c_nn (the paper's statistic)",
                f"mean {_mm(nn['mean_m'])}, median {_mm(nn['median_m'])}, "
                f"{100 * nn['fraction_within']:.1f} % within: mostly the sparser cloud's point spacing",
            ],
        ),
    ] + [("warning", ["warning", esc(w["message"])]) for w in clouds.warnings]


def _patch_rows(clouds: CloudComparison) -> list:
    return [
        (
            "significant",
            [
                str(k),
                f"{p.segment} {esc(p.label)}",
                _mm(p.median_m, p.sigma_m),
                f"{p.area_m2:.2f}",
                f"{p.centre_pcse[0]:.2f}, {p.centre_pcse[1]:.2f}",
                ", ".join(f"{v:.3f}" for v in p.centre),
            ],
        )
        for k, p in enumerate(clouds.reported_patches(), start=1)
    ]


def _wall_rows(clouds: CloudComparison) -> list:
    out = []
    for w in clouds.walls:
        big = w.largest_patch
        out.append(
            (
                "significant" if w.significant_fraction > 0.05 else "",
                [
                    f"{w.segment} {esc(w.label)}",
                    str(w.core_points),
                    _mm(w.median_m),
                    _mm(w.iqr_m),
                    f"{100 * w.significant_fraction:.1f}",
                    f"{w.significant_area_m2:.2f}",
                    "\u2014" if big is None else f"{big.area_m2:.2f} m\u00b2, {_mm(big.median_m, big.sigma_m)}",
                ],
            )
        )
    return out


def clouds_section(clouds: CloudComparison, svg: str) -> list[str]:
    """The page's groups of the clouds: registration and distances, Fig. 17, patches, walls."""
    caption = (
        "M3C2 distances B - A on the sparser cloud's unrolled walls (grey: within the level of detection "
        "at 95 %, which includes the registration's uncertainty); outlined: the patches of the table below; "
        "and their histogram."
    )
    return [
        group(
            "registration",
            "Registration and distances",
            [table(["", "value"], _registration_rows(clouds) + _distance_rows(clouds), left=2)],
        ),
        group("fig17", "M3C2 distances (Fig. 17)", [figure("fig-17", svg, caption)]),
        group(
            "patches",
            f"Patches of at least {clouds.min_patch_m2:g} m\u00b2 (the BCF topics)",
            [
                table(
                    ["#", "wall", "median \u00b1 sigma", "area (m\u00b2)", "centre PCSE (m)", "centre, A's frame"],
                    _patch_rows(clouds),
                    left=2,
                )
            ],
        ),
        group(
            "walls",
            "Per wall",
            [
                table(
                    ["wall", "core points", "median", "IQR", "significant %", "significant m\u00b2", "largest patch"],
                    _wall_rows(clouds),
                    left=1,
                )
            ],
        ),
    ]
