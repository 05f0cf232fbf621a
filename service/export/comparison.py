"""The files of a comparison of two analyses (spec 15, 21; issue 11), from the typed
:class:`analysis.compare.Comparison`:

- ``comparison.json``: spec 15's layout, every difference with ``<key>_sigma`` and
  ``<key>_significant`` (|B - A| > 2 sigma), the flagged quantities, the cloud-to-cloud
  statistics;
- ``comparison.csv``: one row per quantity, wall and segment (A, B, B - A, sigma, significant);
- ``comparison.html``: the paper's Fig. 15 and 16 (the differences of every edge parameter per
  wall, grouped by segment, with per-segment mean and standard deviation of |B - A|) and
  Fig. 17 (the cloud-to-cloud distances on the unrolled PCSE image of the sparser cloud, their
  histogram and statistics), then every difference in a table; each figure also as SVG;
- ``c2c.csv``: the distances themselves, per point of the (capped) sparser cloud.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import Normalize

from analysis.compare import SIGNIFICANCE, CloudDistances, Comparison, Difference
from analysis.results import Report
from analysis.unroll import unroll
from service.export import figures
from service.export.page import esc, figure, group, page, table, value_sigma

# Fig. 15: edge lengths; Fig. 16: wall axes and edge depths (the paper's panels)
FIG15 = ("dl_top_m", "dl_bot_m", "dl_top_pct", "dl_bot_pct")
FIG16 = ("dm_top_m", "dm_bot_m", "delta_top_deg", "delta_bot_deg", "dz_top_left_m", "dz_bot_left_m",
         "dz_top_right_m", "dz_bot_right_m")
# distances (>= 0) on a sequential map: cividis is perceptually uniform and made for
# colour-vision deficiencies
DISTANCE_CMAP = colormaps["cividis"]
HIST_BINS = 50
C2C_CELL_M = 0.10
SIGNIFICANT_COLOUR, PLAIN_COLOUR = "#b40426", "#3b4cc0"


def _scale(unit: str) -> tuple[str, float]:
    return ("mm", 1000.0) if unit == "m" else (unit, 1.0)


def _family_axes(ax_left, ax_right, cmp: Comparison, key: str) -> None:
    """One row of Fig. 15/16: B - A of ``key`` per wall grouped by segment (1 sigma bars,
    flagged red), and per segment the mean of |B - A| with its standard deviation."""
    rows = [r for r in cmp.rows if r.level == "wall" and r.key == key]
    unit, k = _scale(rows[0].unit if rows else "")
    n = max((r.wall for r in rows), default=0) + 1
    for r in rows:
        if r.diff is None:
            continue
        x = (r.segment - 1) * (n + 1) + r.wall
        colour = SIGNIFICANT_COLOUR if r.significant else PLAIN_COLOUR
        ax_left.errorbar([x], [r.diff * k], yerr=[(r.sigma or 0) * k], fmt="o", ms=3, color=colour, lw=0.8,
                         gid=f"cmp-{key}-s{r.segment}-w{r.wall}")
    for i in range(1, cmp.segments):
        ax_left.axvline(i * (n + 1) - 1, color="#999", lw=0.5)
    ax_left.axhline(0, color="#666", lw=0.5)
    ax_left.set_xticks([(i - 1) * (n + 1) + (n - 1) / 2 for i in range(1, cmp.segments + 1)],
                       [f"segment {i}" for i in range(1, cmp.segments + 1)])
    ax_left.set_ylabel(f"{key} B-A ({unit})", fontsize=7)
    stats = [_abs_stats([r.diff for r in rows if r.segment == i]) for i in range(1, cmp.segments + 1)]
    ax_right.bar(range(1, cmp.segments + 1), [m * k for m, _ in stats], yerr=[s * k for _, s in stats],
                 color="#8da0cb", capsize=2, gid=f"cmp-{key}-summary")
    ax_right.set_xticks(range(1, cmp.segments + 1))
    ax_right.set_ylabel(f"mean |B-A| ({unit})", fontsize=7)


def _abs_stats(values) -> tuple[float, float]:
    v = np.abs(np.array([x for x in values if x is not None], dtype=float))
    return (float(v.mean()), float(v.std())) if v.size else (0.0, 0.0)


def differences_figure(cmp: Comparison, keys: tuple[str, ...], title: str):
    """Fig. 15 or 16: a row per edge parameter."""
    fig = figures.new_figure(10.0, 1.45 * len(keys) + 0.6)
    axes = fig.subplots(len(keys), 2, width_ratios=[3, 1], squeeze=False)
    for (left, right), key in zip(axes, keys):
        _family_axes(left, right, cmp, key)
    fig.suptitle(f"{title}: B - A per wall (1 sigma bars; red: beyond {SIGNIFICANCE:g} sigma), and per segment",
                 fontsize=8)
    return fig


def c2c_raster(c2c: CloudDistances, report: Report, threshold_m: float) -> tuple[np.ndarray, tuple]:
    """Mean distance (m) per PCSE cell of the sparser cloud (its own report's unrolling),
    distances truncated at the threshold; NaN where empty."""
    u = unroll(c2c.points, report)
    d = np.minimum(c2c.distances[u.source], threshold_m)
    return figures.cell_means(u.xyz, d, report, C2C_CELL_M)


def c2c_figure(c2c: CloudDistances, report: Report):
    """Fig. 17: the distances as colour on the unrolled walls, and their histogram."""
    thr = c2c.stats["threshold_m"]
    grid, extent = c2c_raster(c2c, report, thr)
    fig = figures.new_figure(10.0, 6.5)
    top, bottom = fig.subplots(2, 1, height_ratios=[2.2, 1])
    im = top.imshow(grid * 1000, origin="lower", extent=extent, interpolation="none", aspect="equal",
                    cmap=DISTANCE_CMAP.with_extremes(bad=(1, 1, 1, 0)), norm=Normalize(0, thr * 1000))
    im.set_gid("c2c-image")
    for k in range(report.n_sides + 1):
        top.axvline(k * report.side_length_m, color="#444", lw=0.4)
    top.set_xlabel("x_PCSE (m)")
    top.set_ylabel("y_PCSE (m)")
    bar = fig.colorbar(im, ax=top, extend="max", shrink=0.8)
    bar.set_label(f"distance to the other cloud (mm), truncated at {thr * 1000:g}")
    d = c2c.distances
    bottom.hist(np.minimum(d, thr) * 1000, bins=HIST_BINS, range=(0, thr * 1000), color="#7570b3")
    bottom.set_xlabel("distance (mm)")
    bottom.set_ylabel("points")
    bottom.set_title(f"{100 * c2c.stats['fraction_within']:.1f} % of {c2c.stats['points']} points within "
                     f"{thr * 1000:g} mm", fontsize=8)
    return fig


def _diff_rows(rows: list[Difference]) -> list:
    out = []
    for r in rows:
        _, k = _scale(r.unit)
        where = ("tower" if r.level == "tower" else f"axis {r.segment}" if r.level == "axis" else
                 f"T {r.segment}-{r.segment + 1}" if r.level == "transition" else f"{r.segment} {r.label}")
        flag = {True: "yes", False: "", None: "\u2014"}[r.significant]
        out.append(("significant" if r.significant else "", [
            esc(where), esc(r.key), esc(_scale(r.unit)[0]), value_sigma(r.a, None, k), value_sigma(r.b, None, k),
            value_sigma(r.diff, r.sigma, k), "\u2014" if r.z is None else f"{r.z:+.1f}", flag]))
    return out


def comparison_html(cmp: Comparison, labels: tuple[str, str], svgs: dict[str, str], c2c: CloudDistances | None) -> str:
    title = f"HBIM Symmetry comparison: {labels[1]} - {labels[0]}"
    flagged = cmp.flagged()
    compared = sum(r.significant is not None for r in cmp.rows)
    summary = [("", ["A (reference)", esc(labels[0])]), ("", ["B", esc(labels[1])]),
               ("", ["tower ids", esc(" / ".join(str(t) for t in cmp.tower_ids))]),
               ("", ["N, S", f"{cmp.n_sides}, {cmp.segments}"]),
               ("", ["flagged", f"{len(flagged)} of {compared} differences beyond {SIGNIFICANCE:g} sigma "
                                f"({100 * len(flagged) / max(compared, 1):.1f} %)"])]
    if c2c is not None:
        st = c2c.stats
        summary.append(("", ["cloud to cloud", f"{st['points']} points of {st['from'].upper()}, "
                             f"{100 * st['fraction_within']:.1f} % within {st['threshold_m'] * 1000:g} mm; "
                             + ", ".join(f"{k.removesuffix('_m')} {st[k] * 1000:.2f} mm" for k in
                                         ("mean_m", "median_m", "rms_m", "std_m") if st[k] is not None)]))
    body = [f"<h1>{esc(title)}</h1>", group("summary", "Summary", [table(["", "value"], summary, left=2)]),
            group("fig15", "Edge lengths (Fig. 15)", [figure("fig-15", svgs["fig15"], "dl and |dl|/2w at the top "
                                                             "and bottom edges")]),
            group("fig16", "Wall axes and edge depths (Fig. 16)", [figure("fig-16", svgs["fig16"], "dm, delta and dz")])]
    if "fig17" in svgs:
        body.append(group("fig17", "Cloud to cloud (Fig. 17)", [figure(
            "fig-17", svgs["fig17"], "Distances from the sparser cloud to the denser one, both in their cardinal "
                                     "frames, on the sparser cloud's unrolled walls; and their histogram.")]))
    body.append(group("differences", "Every difference", [table(
        ["where", "quantity", "unit", "A", "B", "B - A \u00b1 sigma", "z", "significant"], _diff_rows(list(cmp.rows)),
        left=2)]))
    return page(title, body)


def write_c2c_csv(c2c: CloudDistances, report: Report, path: Path) -> Path:
    """c2c.csv: per point of the sparser cloud, x, y, z (its F0), x_pcse, y_pcse and the
    distance (m, not truncated); points outside every segment have empty PCSE columns."""
    u = unroll(c2c.points, report)
    xp = np.full(len(c2c.points), np.nan)
    yp = np.full(len(c2c.points), np.nan)
    xp[u.source], yp[u.source] = u.xyz[:, 0], u.xyz[:, 1]
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack([c2c.points, xp, yp, c2c.distances]), delimiter=",", fmt="%.6f")
    # numpy writes NaN as "nan"; CSV readers take an empty field for a missing value
    path.write_text("x,y,z,x_pcse,y_pcse,distance_m\n" + buf.getvalue().replace("nan", ""), encoding="utf-8")
    return path


def write_comparison(cmp: Comparison, out_dir: str | Path, *, labels: tuple[str, str] = ("A", "B"),
                     c2c: CloudDistances | None = None, sparse_report: Report | None = None) -> dict[str, Path]:
    """Write comparison.json, comparison.csv, comparison.html with its figures as SVG and,
    with ``c2c`` (and the sparser cloud's report), c2c.csv; returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"comparison.json": out / "comparison.json", "comparison.csv": out / "comparison.csv"}
    paths["comparison.json"].write_text(json.dumps(cmp.to_dict(), indent=2, allow_nan=False) + "\n")
    paths["comparison.csv"].write_text(cmp.to_csv())
    made = {"fig15": differences_figure(cmp, FIG15, "Edge lengths"),
            "fig16": differences_figure(cmp, FIG16, "Wall axes and edge depths")}
    if c2c is not None and sparse_report is not None:
        made["fig17"] = c2c_figure(c2c, sparse_report)
        paths["c2c.csv"] = write_c2c_csv(c2c, sparse_report, out / "c2c.csv")
    svgs = {k: figures.svg_text(f, salt=k) for k, f in made.items()}
    for k, svg in svgs.items():
        p = out / f"comparison-{k}.svg"
        p.write_text('<?xml version="1.0" encoding="utf-8"?>\n' + svg, encoding="utf-8")
        paths[p.name] = p
    html = comparison_html(cmp, labels, {k: figures.inline(v, k) for k, v in svgs.items()}, c2c)
    paths["comparison.html"] = out / "comparison.html"
    paths["comparison.html"].write_text(html, encoding="utf-8")
    return paths
