"""``history.html``: a tower's epochs and the trend plots of its monitoring, from
the typed :class:`analysis.compare.history.Trend`: per segment the axis lean dv and its azimuth hz, the
walls' edge depth deviations dz, and per transition the offset T, each value with its 1-sigma
bar; a change from the epoch before beyond 2 sigma in red, and listed.
"""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from analysis.compare.history import SIGNIFICANCE, Series, Trend
from service.export.pages import figures
from service.export.pages.page import esc, figure, group, page, table, value_sigma

FLAG_COLOUR, LINE_COLOUR = "#b40426", "#3b4cc0"


def date_text(epoch_s: float) -> str:
    return datetime.fromtimestamp(epoch_s, tz=timezone.utc).strftime("%Y-%m-%d %H:%M")


def _plot(ax, series: list[Series], index: dict[str, int], scale: float, ylabel: str) -> None:
    for s in series:
        xs = [index[p.epoch] for p in s.points if p.value is not None]
        ys = [p.value * scale for p in s.points if p.value is not None]
        es = [(p.sigma or 0) * scale for p in s.points if p.value is not None]
        ax.errorbar(
            xs,
            ys,
            yerr=es,
            color=LINE_COLOUR,
            lw=0.7,
            ms=2.5,
            marker="o",
            alpha=0.8,
            gid=f"trend-{s.level}-{s.key}-s{s.segment}" + ("" if s.wall is None else f"-w{s.wall}"),
        )
        flagged = [(index[p.epoch], p.value * scale) for p in s.points if p.significant]
        if flagged:
            ax.plot(*zip(*flagged), "o", color=FLAG_COLOUR, ms=5, mfc="none", mew=1.2)
    ax.set_ylabel(ylabel, fontsize=7)


def trend_figure(trend: Trend):
    """Rows: each segment's dv, hz and dz, then each transition's T."""
    kept = [e for e in trend.epochs if e.comparable]
    index = {e.name: i for i, e in enumerate(kept)}
    segs = sorted({s.segment for s in trend.series if s.level == "axis"})
    trans = sorted({s.segment for s in trend.series if s.level == "transition"})
    n_rows = len(segs) + len(trans)
    fig = figures.new_figure(10.0, 2.0 * n_rows + 0.8)
    axes = np.atleast_2d(fig.subplots(n_rows, 3, squeeze=False))
    for row, i in enumerate(segs):
        pick = [s for s in trend.series if s.segment == i]
        _plot(axes[row][0], [s for s in pick if s.key == "dv_deg"], index, 1.0, f"segment {i}: dv (deg)")
        _plot(axes[row][1], [s for s in pick if s.key == "hz_deg"], index, 1.0, "hz (deg)")
        _plot(axes[row][2], [s for s in pick if s.level == "wall"], index, 1000.0, "dz, every wall edge (mm)")
    for row, i in enumerate(trans, start=len(segs)):
        for c in range(3):
            pick = [s for s in trend.series if s.level == "transition" and s.segment == i and s.key == f"t_mm[{c}]"]
            _plot(axes[row][c], pick, index, 1.0, f"T {i}-{i + 1} {'xyz'[c]} (mm)")
    labels = [date_text(e.date_s) for e in kept]
    for ax in axes.flat:
        ax.set_xticks(range(len(kept)), labels, rotation=30, fontsize=6, ha="right")
        ax.set_xlim(-0.5, len(kept) - 0.5)
    return fig


def _maps_group(trend: Trend, maps: dict[str, tuple[str, str | None]]) -> str:
    """Each comparable epoch's M3C2 map against the epoch before (its comparison's Fig. 17),
    or what to run to have it."""
    kept = [e for e in trend.epochs if e.comparable]
    parts = []
    for before, epoch in zip(kept, kept[1:]):
        job, svg = maps.get(epoch.name, ("", None))
        title = f"{date_text(epoch.date_s)} ({epoch.name}) against {date_text(before.date_s)} ({before.name})"
        if svg:
            caption = f"{title}: M3C2 distances B - A of comparison {job}, grey within LoD95."
            fig_id = f"fig-map-{epoch.name}"  # the epoch's job id: stable whatever epochs come before
            parts.append(figure(fig_id, figures.inline(svg[svg.index("<svg") :], fig_id), caption))
        else:
            parts.append(
                f"<p>{esc(title)}: no comparison with the clouds; POST /v1/comparisons with "
                f"a = {esc(before.name)}, b = {esc(epoch.name)} draws its map here.</p>"
            )
    return group("maps", "Each epoch against the one before (M3C2)", parts or ["<p>One epoch only.</p>"])


def _flagged_rows(trend: Trend) -> list:
    return [
        (
            "significant",
            [
                esc(p.epoch),
                esc(s.level),
                str(s.segment),
                esc(s.label or ""),
                esc(s.key),
                value_sigma(p.change, p.change_sigma, 1000.0 if s.unit == "m" else 1.0),
                esc("mm" if s.unit == "m" else s.unit),
            ],
        )
        for s, p in trend.flagged()
    ]


def history_html(tower_id: str, trend: Trend, maps: dict[str, tuple[str, str | None]] | None = None) -> str:
    """The page: the epochs, the trend plots, each epoch's M3C2 map against the one before
    (``maps``: per epoch name, the comparison's id and its Fig. 17 SVG, or None), the flagged
    changes."""
    title = f"HBIM Symmetry history: {tower_id}"
    epochs = [
        (
            "" if e.comparable else "excluded",
            [esc(date_text(e.date_s)), esc(e.name), "yes" if e.comparable else esc(e.reason or "no")],
        )
        for e in trend.epochs
    ]
    parts = [
        f"<h1>{esc(title)}</h1>",
        group("epochs", "Epochs", [table(["date (UTC)", "analysis", "compared"], epochs, left=3)]),
    ]
    if trend.series:
        svg = figures.inline(figures.svg_text(trend_figure(trend), salt="trend"), "fig-trend")
        parts.append(
            group(
                "trend",
                "Trend",
                [
                    figure(
                        "fig-trend",
                        svg,
                        f"Each value with its 1-sigma bar; circled "
                        f"red: a change from the epoch before beyond "
                        f"{SIGNIFICANCE:g} sigma.",
                    )
                ],
            )
        )
    parts.append(_maps_group(trend, maps or {}))
    parts.append(
        group(
            "changes",
            f"Changes beyond {SIGNIFICANCE:g} sigma",
            [
                table(["epoch", "level", "segment", "wall", "quantity", "change \u00b1 sigma", "unit"], flagged, left=5)
                if (flagged := _flagged_rows(trend))
                else "<p>None.</p>"
            ],
        )
    )
    return page(title, parts)
