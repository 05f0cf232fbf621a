"""The files of a comparison of two analyses (spec 15, 21), from the typed
:class:`analysis.compare.differences.Comparison` and, with the clouds, the
:class:`analysis.compare.clouds.CloudComparison`:

- ``comparison.json``: spec 15's layout, every difference with ``<key>_sigma`` and
  ``<key>_significant`` (|B - A| > 2 sigma), the flagged quantities; with the clouds also
  ``registration``, ``m3c2``, ``cloud_to_cloud`` (point-to-plane), ``c2c_nn`` and
  ``cloud_warnings``;
- ``comparison.csv``: one row per quantity, wall and segment (A, B, B - A, sigma, significant);
- ``comparison.html``: the registration and the M3C2 map (Fig. 17, :mod:`.distance_map`) with
  the patches and the walls' summaries, the paper's Fig. 15 and 16 (the differences of every
  edge parameter per wall, grouped by segment, with per-segment mean and standard deviation of
  |B - A|), then every difference in a table; each figure also as SVG;
- ``m3c2.csv``, ``c2c.csv`` (:mod:`service.export.distances`) and ``changes.bcfzip``
  (:mod:`service.export.bcf`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from analysis.compare.clouds import CloudComparison
from analysis.compare.differences import SIGNIFICANCE, Comparison, Difference
from analysis.results import Report
from service.export.bcf import write_bcf
from service.export.distances import write_c2c_csv, write_m3c2_csv
from service.export.pages import figures
from service.export.pages.distance_map import clouds_section, m3c2_figure
from service.export.pages.page import esc, figure, group, page, table, value_sigma

# Fig. 15: edge lengths; Fig. 16: wall axes and edge depths (the paper's panels)
FIG15 = ("dl_top_m", "dl_bot_m", "dl_top_pct", "dl_bot_pct")
FIG16 = (
    "dm_top_m",
    "dm_bot_m",
    "delta_top_deg",
    "delta_bot_deg",
    "dz_top_left_m",
    "dz_bot_left_m",
    "dz_top_right_m",
    "dz_bot_right_m",
)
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
        ax_left.errorbar(
            [x],
            [r.diff * k],
            yerr=[(r.sigma or 0) * k],
            fmt="o",
            ms=3,
            color=colour,
            lw=0.8,
            gid=f"cmp-{key}-s{r.segment}-w{r.wall}",
        )
    for i in range(1, cmp.segments):
        ax_left.axvline(i * (n + 1) - 1, color="#999", lw=0.5)
    ax_left.axhline(0, color="#666", lw=0.5)
    ax_left.set_xticks(
        [(i - 1) * (n + 1) + (n - 1) / 2 for i in range(1, cmp.segments + 1)],
        [f"segment {i}" for i in range(1, cmp.segments + 1)],
    )
    ax_left.set_ylabel(f"{key} B-A ({unit})", fontsize=7)
    stats = [_abs_stats([r.diff for r in rows if r.segment == i]) for i in range(1, cmp.segments + 1)]
    ax_right.bar(
        range(1, cmp.segments + 1),
        [m * k for m, _ in stats],
        yerr=[s * k for _, s in stats],
        color="#8da0cb",
        capsize=2,
        gid=f"cmp-{key}-summary",
    )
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
    fig.suptitle(
        f"{title}: B - A per wall (1 sigma bars; red: beyond {SIGNIFICANCE:g} sigma), and per segment", fontsize=8
    )
    return fig


def _diff_rows(rows: list[Difference]) -> list:
    out = []
    for r in rows:
        _, k = _scale(r.unit)
        where = (
            "tower"
            if r.level == "tower"
            else f"axis {r.segment}"
            if r.level == "axis"
            else f"T {r.segment}-{r.segment + 1}"
            if r.level == "transition"
            else f"{r.segment} {r.label}"
        )
        flag = {True: "yes", False: "", None: "\u2014"}[r.significant]
        out.append(
            (
                "significant" if r.significant else "",
                [
                    esc(where),
                    esc(r.key),
                    esc(_scale(r.unit)[0]),
                    value_sigma(r.a, None, k),
                    value_sigma(r.b, None, k),
                    value_sigma(r.diff, r.sigma, k),
                    "\u2014" if r.z is None else f"{r.z:+.1f}",
                    flag,
                ],
            )
        )
    return out


def comparison_html(
    cmp: Comparison, labels: tuple[str, str], svgs: dict[str, str], clouds: CloudComparison | None
) -> str:
    title = f"HBIM Symmetry comparison: {labels[1]} - {labels[0]}"
    body = [
        f"<h1>{esc(title)}</h1>",
        group("summary", "Summary", [table(["", "value"], _summary(cmp, labels), left=2)]),
    ]
    if clouds is not None and "fig17" in svgs:
        body += clouds_section(clouds, svgs["fig17"])
    body += [
        group(
            "fig15",
            "Edge lengths (Fig. 15)",
            [figure("fig-15", svgs["fig15"], "dl and |dl|/2w at the top and bottom edges")],
        ),
        group("fig16", "Wall axes and edge depths (Fig. 16)", [figure("fig-16", svgs["fig16"], "dm, delta and dz")]),
    ]
    columns = ["where", "quantity", "unit", "A", "B", "B - A \u00b1 sigma", "z", "significant"]
    body.append(group("differences", "Every difference", [table(columns, _diff_rows(list(cmp.rows)), left=2)]))
    return page(title, body)


def _summary(cmp: Comparison, labels: tuple[str, str]) -> list:
    flagged = cmp.flagged()
    compared = sum(r.significant is not None for r in cmp.rows)
    return [
        ("", ["A (reference)", esc(labels[0])]),
        ("", ["B", esc(labels[1])]),
        ("", ["tower ids", esc(" / ".join(str(t) for t in cmp.tower_ids))]),
        ("", ["N, S", f"{cmp.n_sides}, {cmp.segments}"]),
        (
            "",
            [
                "flagged",
                f"{len(flagged)} of {compared} differences beyond {SIGNIFICANCE:g} sigma "
                f"({100 * len(flagged) / max(compared, 1):.1f} %)",
            ],
        ),
    ]


def write_comparison(
    cmp: Comparison,
    out_dir: str | Path,
    *,
    labels: tuple[str, str] = ("A", "B"),
    clouds: CloudComparison | None = None,
    report_a: Report | None = None,
) -> dict[str, Path]:
    """Write comparison.json, comparison.csv, comparison.html with its figures as SVG and,
    with ``clouds`` (and A's report), m3c2.csv, c2c.csv and changes.bcfzip; returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    data = cmp.to_dict()
    if clouds is not None:
        data.update(clouds.to_dict())
    paths = {"comparison.json": out / "comparison.json", "comparison.csv": out / "comparison.csv"}
    paths["comparison.json"].write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    paths["comparison.csv"].write_text(cmp.to_csv())
    made = {
        "fig15": differences_figure(cmp, FIG15, "Edge lengths"),
        "fig16": differences_figure(cmp, FIG16, "Wall axes and edge depths"),
    }
    if clouds is not None and report_a is not None:
        made["fig17"] = m3c2_figure(clouds, report_a.n_sides, report_a.side_length_m)
        paths["m3c2.csv"] = write_m3c2_csv(clouds.distances, report_a.n_sides, out / "m3c2.csv")
        paths["c2c.csv"] = write_c2c_csv(clouds.c2c, report_a, out / "c2c.csv")
        paths["changes.bcfzip"] = write_bcf(clouds, report_a, out / "changes.bcfzip", labels)
    svgs = {k: figures.svg_text(f, salt=k) for k, f in made.items()}
    for k, svg in svgs.items():
        p = out / f"comparison-{k}.svg"
        p.write_text('<?xml version="1.0" encoding="utf-8"?>\n' + svg, encoding="utf-8")
        paths[p.name] = p
    html = comparison_html(cmp, labels, {k: figures.inline(v, k) for k, v in svgs.items()}, clouds)
    paths["comparison.html"] = out / "comparison.html"
    paths["comparison.html"].write_text(html, encoding="utf-8")
    return paths
