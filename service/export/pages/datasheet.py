"""``datasheet.html``: the page a conservator prints and files (spec section 21), its figures
as SVG files of their own, and ``datasheet.pdf`` when a headless Chromium is at hand.

Built from the typed report alone (and a capped sample of the cloud for the PCSE image):
the summary (the paper's Tab. 1), the PCSE image (Fig. 8/9), the axial factor (Fig. 11), the
wall panels' factor (Fig. 12), the wall edges' factor (Fig. 13/14), and every value of the
report with its sigma, partial and imputed walls marked (spec 20). The tables are generated
from the quantity table (:mod:`analysis.quantities`), so every scalar estimate is on the page.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.quantities import at, scalar_estimates
from analysis.results import Report
from service.export.pages import figures
from service.export.pages.page import (
    STATUS_MARK,
    STATUS_NOTE,
    PdfPrint,
    esc,
    figure,
    finish_print,
    group,
    page,
    table,
    value_sigma,
)

# display units of the report's units: lengths in millimetres on paper
DISPLAY = {"m": ("mm", 1000.0)}
# the wall tables of one segment: which quantity families go together (one A4 width each)
WALL_TABLES = (
    ("panel", ("rms_m", "rms_pcse_m", "dn_deg", "ds_deg")),
    (
        "edge lengths and wall axes",
        ("dl_bot_m", "dl_top_m", "dl_bot_pct", "dl_top_pct", "dm_bot_m", "dm_top_m", "delta_bot_deg", "delta_top_deg"),
    ),
    ("edge depths", ("dz_bot_left_m", "dz_bot_right_m", "dz_top_left_m", "dz_top_right_m")),
)
FIGURES = ("pcse", "axis", "plan", "edges")


def unit_of(q) -> tuple[str, float]:
    return DISPLAY.get(q.unit, (q.unit, 1.0))


def header(q) -> str:
    unit, _ = unit_of(q)
    return f"{esc(q.key.removesuffix('_' + q.unit) if q.unit in ('m', 'deg', 'pct') else q.key)} ({esc(unit)})"


def cell(obj, q) -> str:
    return value_sigma(getattr(obj, q.key), getattr(obj, q.sigma_key, None), unit_of(q)[1])


def _status(w) -> str:
    return getattr(w, "status", None) or "measured"


# --- the page's groups ---------------------------------------------------------------------
def summary(report: Report, survey_date: str | None = None) -> str:
    """Tab. 1: input, N, S, heights, the reference prism, orientation, counts, coverage, warnings."""
    pre, inp = report.preprocessing, report.input
    rows = [
        (
            "input",
            ", ".join(
                f"{esc(k)} {esc('not given' if v is None else v)}"
                for k, v in inp.items()
                if not isinstance(v, (dict, list))
            ),
        ),
        ("tower_id", esc(report.tower_id)),
        ("survey date", esc(survey_date or "not given")),
        ("N (sides)", str(report.n_sides)),
        ("S (segments)", str(len(report.segments))),
        (
            "segment heights z (m, input frame)",
            ", ".join(f"{s.z_bottom_m:.3f}-{s.z_top_m:.3f}" for s in report.segments),
        ),
        (
            "reference prism",
            f"r {report.reference_radius_m:g} m, side a {report.side_length_m:.4f} m, "
            f"apothem h {report.apothem_m:.4f} m",
        ),
        ("cardinal angle theta (deg)", value_sigma(report.cardinal_angle_deg, report.cardinal_angle_deg_sigma)),
        ("cardinal shift c", str(report.cardinal_shift)),
        (
            "points",
            f"{report.point_count} read, {pre.get('points_after_voxel', '?')} after voxels, "
            f"{pre.get('points_used', '?')} used",
        ),
        ("uncertainty", esc(report.uncertainty_method or "not computed")),
        ("software", esc(" ".join(str(v) for v in report.software.values()))),
    ]
    labels = [w.label for w in report.segments[0].walls]
    cov = [
        ("", [f"segment {s.index}"] + [f"{100 * (w.coverage or 0):.0f} %{STATUS_MARK[_status(w)]}" for w in s.walls])
        for s in report.segments
    ]
    warns = "".join(f'<li class="warn">{esc(w.code)}: {esc(w.message)}</li>' for w in report.warnings)
    return group(
        "summary",
        "Summary",
        [
            table(["", "value"], [("", [esc(k), v]) for k, v in rows], left=2),
            "<h3>Coverage of each wall (spec 20)</h3>",
            table(["segment", *map(esc, labels)], cov),
            f'<p class="note">{STATUS_NOTE}</p>',
            f"<h3>Warnings</h3><ul>{warns}</ul>" if warns else "<p class=note>No warnings.</p>",
        ],
    )


def axial(report: Report, svg: str) -> str:
    """Fig. 11 and the axis quantities, transitions and axis points with their sigmas."""
    qs = scalar_estimates("axis")
    rows = [("", [f"segment {s.index}"] + [cell(s.axis, q) for q in qs]) for s in report.segments]
    trs = [
        ("", [f"{t.lower}-{t.upper}"] + [value_sigma(v, sv) for v, sv in zip(t.t_mm, t.t_mm_sigma or [None] * 3)])
        for t in report.transitions
    ]
    pts = [
        (
            "",
            [f"segment {s.index}", name]
            + [
                value_sigma(v, sv)
                for v, sv in zip(getattr(s.axis, name), getattr(s.axis, name + "_sigma") or [None] * 3)
            ],
        )
        for s in report.segments
        for name in ("bottom", "top")
    ]
    k = figures.exaggeration(report)
    return group(
        "axial",
        "Axial factor (Fig. 11)",
        [
            figure(
                "fig-axis",
                svg,
                f"Segment axes (black) and transition vectors T (red) in the cardinal orientation, "
                f"horizontal offsets exaggerated x{k:g}.",
            ),
            table(["axis", *map(header, qs)], rows),
            "<h3>Transitions T (mm, cardinal frame)</h3>" + table(["segments", "dx", "dy", "dz"], trs),
            "<h3>Axis points (m, input frame)</h3>" + table(["segment", "point", "x", "y", "z"], pts, left=2),
        ],
    )


def _wall_rows(s, keys: tuple[str, ...]) -> tuple[list[str], list]:
    by = {q.key: q for q in at("wall")}
    qs = [by[k] for k in keys]
    rows = [
        (
            _status(w) if _status(w) != "measured" else "",
            [esc(w.label) + STATUS_MARK[_status(w)]] + [cell(w, q) for q in qs],
        )
        for w in s.walls
    ]
    return ["wall", *map(header, qs)], rows


def panels(report: Report, svg: str) -> str:
    """Fig. 12: tables of RMS_PCSE, dN, dS per segment by wall label, and the plan layout."""
    labels = [w.label for w in report.segments[0].walls]
    by = {q.key: q for q in at("wall")}
    parts = []
    for key, title in (
        ("rms_pcse_m", "RMS of the PCSE plane fit (mm)"),
        ("dn_deg", "dN: inclination (deg)"),
        ("ds_deg", "dS: slope direction (deg)"),
    ):
        rows = [
            ("", [f"segment {s.index}"] + [cell(w, by[key]) + STATUS_MARK[_status(w)] for w in s.walls])
            for s in report.segments
        ]
        parts += [f"<h3>{esc(title)}</h3>", table(["segment", *map(esc, labels)], rows)]
    parts.append(
        figure(
            "fig-plan",
            svg,
            "Plan layout: every segment's walls at its bottom height (the actual "
            "edges), the reference prism dashed; dN of each wall beside it.",
        )
    )
    return group("panels", "Wall panels' factor (Fig. 12)", parts)


def edges(report: Report, svg: str) -> str:
    """Fig. 13/14 and every wall quantity, per segment, with sigmas."""
    parts = [
        figure(
            "fig-edges",
            svg,
            "Per wall: dl at the top and bottom edges (double arrows), the wall axis "
            "offset dm with its angle delta (middle arrows, delta printed in degrees), the "
            "edge depths dz (corner arrows), in mm; colour: the deviation in mm.",
        )
    ]
    for s in report.segments:
        parts.append(f"<h3>Segment {s.index}: walls</h3>")
        for title, keys in WALL_TABLES:
            head, rows = _wall_rows(s, keys)
            parts.append(f'<p class="note">{esc(title)}</p>' + table(head, rows))
        extra = [
            (
                "",
                [
                    esc(w.label) + STATUS_MARK[_status(w)],
                    esc(_status(w)),
                    f"{100 * (w.coverage or 0):.1f} %",
                    str(w.inliers),
                    str(w.points),
                ],
            )
            for w in s.walls
        ]
        parts.append(table(["wall", "status", "coverage", "inliers", "points"], extra))
    parts.append(f'<p class="note">{STATUS_NOTE}</p>')
    return group("edges", "Wall edges' factor (Fig. 13, 14) and every wall value", parts)


def pcse_group(svg: str, raster: figures.Raster | None) -> str:
    if raster is None:
        return group(
            "pcse",
            "Prismatic PCSE (Fig. 8, 9)",
            ['<p class="note" id="fig-pcse">No point sample was given: the PCSE image needs the cloud.</p>'],
        )
    return group(
        "pcse",
        "Prismatic PCSE (Fig. 8, 9)",
        [
            figure(
                "fig-pcse",
                svg,
                f"The unrolled walls side by side (x along the perimeter, y the height), colour: the mean "
                f"depth of each {raster.cell_m:g} m cell from its segment's reference line, "
                f"+-{raster.range_mm:g} mm (the largest edge depth deviation), beyond it the end colours.",
            )
        ],
    )


# --- the files -----------------------------------------------------------------------------
def figure_svgs(report: Report, points: np.ndarray | None) -> tuple[dict[str, str], figures.Raster | None]:
    """Every figure of the datasheet as SVG text, and the PCSE raster (None without points)."""
    raster = figures.pcse_raster(report, points) if points is not None and len(points) else None
    made = {
        "axis": figures.axis_figure(report),
        "plan": figures.plan_figure(report),
        "edges": figures.edges_figure(report),
    }
    if raster is not None:
        made["pcse"] = figures.pcse_figure(report, raster)
    return {k: figures.svg_text(f, salt=k) for k, f in made.items()}, raster


def datasheet_html(report: Report, svgs: dict[str, str], raster, survey_date: str | None = None) -> str:
    title = f"HBIM Symmetry datasheet: {report.tower_id}"
    body = [
        f"<h1>{esc(title)}</h1>",
        '<p class="note">Every value with its standard uncertainty (one sigma, spec 19); lengths in mm unless '
        "stated; the definitions are the spec's (sections 3-14). The wall planes and the axes' unit "
        "directions, with their sigmas, are in report.json (the planes' offsets are in the input's "
        "large coordinates).</p>",
        summary(report, survey_date),
        pcse_group(figures.inline(svgs.get("pcse", ""), "fig-pcse"), raster),
        axial(report, figures.inline(svgs["axis"], "fig-axis")),
        panels(report, figures.inline(svgs["plan"], "fig-plan")),
        edges(report, figures.inline(svgs["edges"], "fig-edges")),
    ]
    return page(title, body)


def write_datasheet(report: Report, out_dir: str | Path, points: np.ndarray | None = None, **kw) -> dict[str, Path]:
    """Write ``datasheet.html``, ``datasheet-<figure>.svg`` for each figure and, with ``pdf``
    (default on) and a Chromium on the machine, ``datasheet.pdf``; returns {name: path}.
    ``points`` (M, 3) F0 is the cloud (or a sample of it) for the PCSE image, capped at
    :data:`figures.PCSE_SAMPLE_CAP`; ``kw`` are :func:`start_datasheet`'s."""
    return finish_print(*start_datasheet(report, out_dir, points, **kw))


def start_datasheet(
    report: Report,
    out_dir: str | Path,
    points: np.ndarray | None = None,
    *,
    pdf: bool = True,
    survey_date: str | None = None,
    browser=None,
) -> tuple[dict[str, Path], PdfPrint | None]:
    """:func:`write_datasheet` without waiting for the PDF: the page and figures written,
    and the print started (None without ``pdf``) in ``browser`` (a warm
    :class:`service.export.pages.devtools.Browser`) or a Chromium of its own; its ``result()`` is
    the PDF or None."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    svgs, raster = figure_svgs(report, points)
    paths = {}
    for name in FIGURES:
        if name in svgs:
            p = out / f"datasheet-{name}.svg"
            p.write_text('<?xml version="1.0" encoding="utf-8"?>\n' + svgs[name], encoding="utf-8")
            paths[p.name] = p
    html_path = out / "datasheet.html"
    html_path.write_text(datasheet_html(report, svgs, raster, survey_date), encoding="utf-8")
    paths[html_path.name] = html_path
    if not pdf:
        return paths, None
    if browser is not None:
        return paths, browser.print_pdf(html_path, out / "datasheet.pdf")
    return paths, PdfPrint(html_path, out / "datasheet.pdf")
