"""The datasheet's figures (spec section 21; the paper's Fig. 8/9, 11, 12, 13/14), drawn by
matplotlib from the typed report, as SVG text.

Colour scales are the exports' one diverging map (:mod:`service.export.colours`: Moreland's
cool-warm in CIELAB, perceptually uniform, apart for the common colour-vision deficiencies),
symmetric about 0, always with a colour bar in millimetres. SVG text stays text
(``svg.fonttype = none``), so values can be read, searched and checked, and every value drawn
has an element id (matplotlib's ``gid``): ``s<i>-w<eta>-<key>`` on the edge factor,
``axis-s<i>-<key>`` and ``axis-t<i>-t_mm`` on the axial factor, ``plan-s<i>-w<eta>`` on the
layout. No pyplot: a Figure per call, nothing global, safe in threads.
"""

from __future__ import annotations

import io
import math
import re
import threading
from dataclasses import dataclass

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_svg import FigureCanvasSVG
from matplotlib.cm import ScalarMappable
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure

from analysis.core.cells import distinct
from analysis.derive.orient import cardinal_rotation
from analysis.derive.unroll import unroll
from analysis.results import Report
from service.export import colours
from service.export.pages import glyphs

# the colour map's resolution: 256 steps are finer than the eye tells apart
# empty cells of the PCSE image: transparent
CMAP = ListedColormap(colours.table(256), name="hbim-coolwarm").with_extremes(bad=(1.0, 1.0, 1.0, 0.0))
# text stays text; ids and the clip-path hashes fixed, so one report gives one file
SVG_RC = {"svg.fonttype": "none", "svg.hashsalt": "hbim-symmetry", "font.size": 8, "axes.titlesize": 9}
# the PCSE image: at most this many points (a capped random sample of what the caller gives,
# ~0.2 s to unroll; at 0.10 m cells a 40 m x 20 m unrolled tower gets ~4 points per wall cell)
PCSE_SAMPLE_CAP = 400_000
PCSE_CELL_M = 0.10
# the PCSE legend spans the largest edge depth deviation of the tower, at least this (mm):
# a perfect tower still shows its noise on a readable scale
PCSE_MIN_RANGE_MM = 5.0
# the axial factor's horizontal offsets are exaggerated so that the largest spans this share
# of the tower's height, by a factor 1, 2 or 5 times a power of ten
EXAGGERATED_SHARE = 0.15
# the edge-factor schematic: a wall is 1 unit wide at the bottom, this at the top
TOP_WIDTH = 0.8
WALL_PITCH = 2.0  # walls' centres apart, in wall widths: room for the corner labels
SEED = 0  # the PCSE sample
# rc_context changes matplotlib's global rcParams: one figure at a time is set up and written
# (the API draws history.html in its request threads)
_RC_LOCK = threading.RLock()
# matplotlib's own element ids (axes_1, text_12, ...), unique within one figure only
_AUTO_ID = re.compile(r'id="([A-Za-z][\w.]*_\d+)"')


def svg_text(fig: Figure, salt: str = "") -> str:
    """The figure as an SVG element (no XML prolog), deterministic; ``salt`` makes its
    clip-path ids differ from another figure's on the same page."""
    buf = io.StringIO()
    with _RC_LOCK, rc_context({**SVG_RC, "svg.hashsalt": SVG_RC["svg.hashsalt"] + salt}):
        FigureCanvasSVG(fig).print_svg(buf, metadata={"Date": None, "Creator": None})
    text = buf.getvalue()
    end = text.rindex("</svg>")  # the figure's own arrows and labels (glyphs), last: drawn over it
    return text[text.index("<svg") : end] + glyphs.svg(fig) + text[end:]


def inline(svg: str, fig_id: str) -> str:
    """An SVG of :func:`svg_text` made fit to sit beside others in one page: matplotlib's own
    element ids (axes_1, text_12, ...) prefixed by ``fig_id``."""
    return _AUTO_ID.sub(lambda m: f'id="{fig_id}-{m.group(1)}"', svg)


@dataclass(frozen=True)
class Margins:
    """A fixed layout, in inches: the room the labels take around the axes (``left``, ...,
    ``top``) and between them (``wgap``, ``hgap``). Matplotlib's constrained layout measures
    every text of a figure twice to find these: 0.4 s of the datasheet's 1.5 s, for figures
    whose labels are known when they are drawn."""

    left: float
    right: float
    bottom: float
    top: float
    wgap: float = 0.0
    hgap: float = 0.0


def new_figure(width_in: float, height_in: float, margins: Margins | None = None, grid=(1, 1)) -> Figure:
    """A figure of that size: laid out by ``margins`` around a ``grid`` (rows, columns) of
    axes, or by matplotlib's constrained layout without them."""
    with _RC_LOCK, rc_context(SVG_RC):
        if margins is None:
            return Figure(figsize=(width_in, height_in), layout="constrained")
        fig = Figure(figsize=(width_in, height_in))
    m, (rows, cols) = margins, grid
    wide, high = width_in - m.left - m.right, height_in - m.bottom - m.top
    fig.subplots_adjust(
        left=m.left / width_in,
        right=1 - m.right / width_in,
        bottom=m.bottom / height_in,
        top=1 - m.top / height_in,
        # matplotlib's spacing: a share of the mean axes' width (height)
        wspace=m.wgap / max((wide - (cols - 1) * m.wgap) / cols, 1e-3),
        hspace=m.hgap / max((high - (rows - 1) * m.hgap) / rows, 1e-3),
    )
    return fig


# The datasheet's figures' fixed layouts (inches; 8-point text is 0.11 in high): a tick label
# and an axis label take 0.55 in below and 0.7 in to the left of an axes, a title 0.3 in
# above; the PCSE colour bar's ticks and label 0.95 in to its right.
# A colour bar is an axes of its own in the margin, BAR_IN thick.
BAR_IN = 0.15
# the PCSE image: its colour bar BAR_GAP_IN to its right, the bar's ticks and label beyond
BAR_GAP_IN = 0.2
PCSE_WIDTH_IN = 10.0
PCSE_MARGINS = Margins(left=0.7, right=BAR_GAP_IN + BAR_IN + 0.95, bottom=0.55, top=0.3)
# (two-line titles and x labels; the values' panel's last column reaches past its axes)
AXIS_MARGINS = Margins(left=0.7, right=0.6, bottom=0.7, top=0.45, wgap=0.9)
PLAN_MARGINS = Margins(left=0.7, right=0.15, bottom=0.55, top=0.15)
# the edge schematic: axes off, a title above each row; below them the colour bar (its bottom
# EDGE_BAR_AT_IN up, its ticks and label under it)
EDGE_BAR_AT_IN = 0.5
EDGE_MARGINS = Margins(left=0.1, right=0.1, bottom=EDGE_BAR_AT_IN + BAR_IN + 0.3, top=0.3, hgap=0.35)


def inch_axes(fig: Figure, left: float, bottom: float, width: float, height: float):
    """An axes placed in inches from the figure's lower left corner."""
    w, h = fig.get_size_inches()
    return fig.add_axes((left / w, bottom / h, width / w, height / h))


def nice_factor(x: float) -> float:
    """The largest of 1, 2, 5 x 10^k at most ``x`` (at least 1)."""
    if not math.isfinite(x) or x <= 1:
        return 1.0
    k = 10 ** math.floor(math.log10(x))
    return float(max(m * k for m in (1, 2, 5) if m * k <= x))


def mm(value) -> str:
    """A length in metres as signed millimetres with one decimal (the figures' labels)."""
    return f"{value * 1000:+.1f}"


def deg(value) -> str:
    """An angle in degrees with three decimals (the figures' labels)."""
    return f"{value:+.3f}"


# --- Fig. 8/9: the prismatic PCSE image -----------------------------------------------------
@dataclass(frozen=True)
class Raster:
    """The unrolled walls: ``depth_mm`` (rows, cols), the mean depth of each ``cell_m`` cell
    relative to its segment's reference line z_ref(y) (spec 14) in mm, NaN where empty; row 0
    at y = 0. ``extent`` (x0, x1, y0, y1) m of the PCSE plane; ``range_mm`` the legend's
    half range."""

    depth_mm: np.ndarray
    extent: tuple[float, float, float, float]
    cell_m: float
    range_mm: float


def cell_means(u: np.ndarray, values: np.ndarray, report: Report, cell_m: float) -> tuple[np.ndarray, tuple]:
    """Mean of ``values`` per ``cell_m`` cell of the PCSE plane (``u`` (M, 2+) its x, y m),
    NaN where empty, row 0 at y = 0; and the grid's extent (x0, x1, y0, y1) m."""
    x1, y1 = report.n_sides * report.side_length_m, report.segments[-1].h_top_m
    cols, rows = max(1, math.ceil(x1 / cell_m)), max(1, math.ceil(y1 / cell_m))
    ix, iy = np.floor(u[:, 0] / cell_m).astype(int), np.floor(u[:, 1] / cell_m).astype(int)
    ok = (ix >= 0) & (ix < cols) & (iy >= 0) & (iy < rows)
    flat = iy[ok] * cols + ix[ok]
    total = np.bincount(flat, weights=values[ok], minlength=rows * cols)
    count = np.bincount(flat, minlength=rows * cols)
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = np.where(count > 0, total / np.maximum(count, 1), np.nan).reshape(rows, cols)
    return grid, (0.0, cols * cell_m, 0.0, rows * cell_m)


def pcse_raster(report: Report, points: np.ndarray, cap: int = PCSE_SAMPLE_CAP, cell_m: float = PCSE_CELL_M) -> Raster:
    """Unroll a capped sample of ``points`` (M, 3) F0 and average the depths per cell."""
    pts = np.asarray(points)
    if len(pts) > cap:  # O(cap), not O(M): distinct random rows (a few repeats dropped), in order
        pts = pts[distinct(np.random.default_rng(SEED).integers(0, len(pts), cap))]
    u = unroll(pts, report)
    line = {s.index: s.reference_line for s in report.segments}
    d0 = np.array([line[i][0] for i in u.segment]) if len(u.segment) else np.zeros(0)
    d1 = np.array([line[i][1] for i in u.segment]) if len(u.segment) else np.zeros(0)
    dev = (u.xyz[:, 2] - (d0 + d1 * u.xyz[:, 1])) * 1000
    depth, extent = cell_means(u.xyz, dev, report, cell_m)
    dz = [
        abs(getattr(w, k))
        for s in report.segments
        for w in s.walls
        for k in colours.DZ_KEYS
        if getattr(w, k) is not None
    ]
    rng = max(PCSE_MIN_RANGE_MM, math.ceil(max(dz, default=0.0) * 1000))
    return Raster(depth, extent, cell_m, float(rng))


def pcse_figure(report: Report, raster: Raster) -> Figure:
    """Fig. 8/9: the unrolled walls side by side, depth as colour, walls and segments marked.
    The image is embedded unresampled (``interpolation="none"``): one PNG pixel per cell."""
    x0, x1, y0, y1 = raster.extent
    m = PCSE_MARGINS
    wide = PCSE_WIDTH_IN - m.left - m.right  # the image's width; its height to scale
    fig = new_figure(PCSE_WIDTH_IN, min(12.0, m.bottom + m.top + wide * (y1 - y0) / max(x1 - x0, 1e-9)), m)
    ax = fig.add_subplot()
    im = ax.imshow(
        raster.depth_mm,
        origin="lower",
        extent=raster.extent,
        cmap=CMAP,
        interpolation="none",
        norm=Normalize(-raster.range_mm, raster.range_mm),
        aspect="equal",
    )
    im.set_gid("pcse-image")
    a = report.side_length_m
    for k in range(report.n_sides + 1):
        ax.axvline(k * a, color="#444", lw=0.5)
    for s in report.segments[1:]:
        ax.axhline(s.h_bottom_m, color="#444", lw=0.5, ls="--")
    for w in report.segments[0].walls:
        ax.text((2 * w.eta + 1) * a / 2, y1, w.label, ha="center", va="bottom", fontsize=8)
    ax.set_xlabel("x_PCSE: along the unrolled perimeter (m)")
    ax.set_ylabel("y_PCSE: height above the tower's base (m)")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    w, h = fig.get_size_inches()
    high = h - m.bottom - m.top
    cax = inch_axes(fig, w - m.right + BAR_GAP_IN, m.bottom + 0.1 * high, BAR_IN, 0.8 * high)
    bar = fig.colorbar(im, cax=cax, extend="both")
    bar.set_label("depth from the segment's reference line z_ref (mm)")
    return fig


# --- Fig. 11: the axial factor --------------------------------------------------------------
def axis_points(report: Report) -> list[tuple[np.ndarray, np.ndarray]]:
    """(bottom, top) (3,) of every segment's axis in the cardinal orientation (R_Z of spec
    10 only, no verticalization: the lean is what is drawn), relative to P'_min, metres."""
    card = cardinal_rotation(np.radians(report.cardinal_angle_deg), report.cardinal_shift, report.n_sides)
    base = np.asarray(report.segments[0].axis.bottom, dtype=float)
    return [
        (card @ (np.asarray(s.axis.bottom) - base), card @ (np.asarray(s.axis.top) - base)) for s in report.segments
    ]


def exaggeration(report: Report) -> float:
    """The factor applied to the axes' horizontal offsets in Fig. 11."""
    pts = axis_points(report)
    off = max(float(np.abs(p[:2]).max()) for pair in pts for p in pair)
    height = float(pts[-1][1][2] - pts[0][0][2])
    return nice_factor(EXAGGERATED_SHARE * height / off) if off > 0 else 1.0


def axis_figure(report: Report) -> Figure:
    """Fig. 11: segment axes and transition vectors seen from the south (x_card, z) and from
    the east (y_card, z), offsets exaggerated; the values beside them."""
    pts, k = axis_points(report), exaggeration(report)
    fig = new_figure(10.0, 6.0, AXIS_MARGINS, (1, 3))
    views = fig.subplots(1, 3, width_ratios=[1, 1, 1.5])
    for ax, comp, name in ((views[0], 0, "x (towards E of the cardinal frame)"), (views[1], 1, "y (towards N)")):
        for i, (b, t) in enumerate(pts):
            ax.plot([b[comp] * k, t[comp] * k], [b[2], t[2]], color="#222", lw=1.5, marker="o", ms=2.5)
            if i + 1 < len(pts):
                nb = pts[i + 1][0]
                ax.annotate(
                    "",
                    xy=(nb[comp] * k, nb[2]),
                    xytext=(t[comp] * k, t[2]),
                    arrowprops={"arrowstyle": "->", "color": "#b40426", "lw": 1.2},
                )
        ax.axvline(0, color="#999", lw=0.5, ls=":")
        ax.set_xlabel(f"{name},\noffset x{k:g} (m)")
        ax.set_ylabel("height above P'_min (m)")
    views[0].set_title(f"seen from the south\n(horizontal x{k:g})")
    views[1].set_title(f"seen from the east\n(horizontal x{k:g})")
    _axis_values(views[2], report, pts)
    return fig


def _axis_values(ax, report: Report, pts) -> None:
    """The text panel of Fig. 11: dv, hz, dl per segment and T per transition, with ids."""
    ax.set_axis_off()
    ax.set_ylim(*views_ylim(pts))
    for s, (b, t) in zip(report.segments, pts):
        y = (b[2] + t[2]) / 2
        a = s.axis
        items = [
            ("dv_deg", f"dv {a.dv_deg:.4f}\u00b0"),
            ("hz_deg", "hz " + ("\u2014" if a.hz_deg is None else f"{a.hz_deg:.1f}\u00b0")),
            ("dl_mm_per_m", f"dl {a.dl_mm_per_m:.3f} mm/m"),
        ]
        ax.text(0.0, y, f"segment {s.index}", fontsize=8, fontweight="bold", va="center")
        for col, (key, text) in enumerate(items):
            ax.text(0.32 + 0.23 * col, y, text, fontsize=7.5, va="center", gid=f"axis-s{s.index}-{key}")
    for tr, (_, t) in zip(report.transitions, pts):
        label = "T {}-{} ({}) mm".format(tr.lower, tr.upper, ", ".join(f"{v:.2f}" for v in tr.t_mm))
        ax.text(0.0, t[2], label, fontsize=7.5, va="center", color="#b40426", gid=f"axis-t{tr.lower}-t_mm")
    ax.set_xlim(0, 1)


def views_ylim(pts) -> tuple[float, float]:
    lo, hi = pts[0][0][2], pts[-1][1][2]
    pad = 0.04 * (hi - lo)
    return lo - pad, hi + pad


# --- Fig. 12: the wall panels' layout --------------------------------------------------------
def plan_polygons(report: Report) -> list[np.ndarray]:
    """Every segment's polygon (N, 2): its edges at the segment's bottom height, cardinal
    orientation, relative to P'_min (m), in wall order (vertex k = edge (k, k+1))."""
    card = cardinal_rotation(np.radians(report.cardinal_angle_deg), report.cardinal_shift, report.n_sides)
    base = np.asarray(report.segments[0].axis.bottom, dtype=float)
    out = []
    for s in report.segments:
        edges = sorted(s.edges, key=lambda e: e.walls[0])
        p = np.array([e.point for e in edges], dtype=float)
        v = np.array([e.direction for e in edges], dtype=float)
        at = p + v * ((s.z_bottom_m - p[:, 2]) / v[:, 2])[:, None]
        out.append(((at - base) @ card.T)[:, :2])
    return out


def plan_figure(report: Report) -> Figure:
    """Fig. 12 (lower panel): the plan layout of the walls of every segment and the reference
    prism, wall labels and each wall's dN at its middle."""
    fig = new_figure(6.5, 6.5, PLAN_MARGINS)
    ax = fig.add_subplot()
    n, r = report.n_sides, report.reference_radius_m
    ang = np.pi / n + 2 * np.pi * np.arange(n + 1) / n  # the prism's vertices: between the walls' normals
    ax.plot(r * np.cos(ang), r * np.sin(ang), color="#999", ls="--", lw=0.8, label=f"reference prism r = {r:g} m")
    polys = plan_polygons(report)
    shades = np.linspace(0.15, 0.6, len(polys))
    for s, poly, g in zip(report.segments, polys, shades):
        ring = np.vstack([poly, poly[:1]])
        ax.plot(ring[:, 0], ring[:, 1], color=str(g), lw=1.0, label=f"segment {s.index}")
        for w in s.walls:
            mid = (poly[(w.eta - 1) % n] + poly[w.eta]) / 2
            out = mid / max(np.linalg.norm(mid), 1e-9)
            ax.text(
                *(mid - out * 0.35 * (s.index - 0.5)),
                f"{w.dn_deg:.2f}\u00b0",
                fontsize=6,
                ha="center",
                va="center",
                color=str(g),
                gid=f"plan-s{s.index}-w{w.eta}",
            )
    for w in report.segments[0].walls:
        t = 2 * np.pi * w.eta / n
        ax.text(
            1.12 * r * np.cos(t),
            1.12 * r * np.sin(t),
            w.label,
            ha="center",
            va="center",
            fontsize=9,
            fontweight="bold",
            gid=f"plan-label-w{w.eta}",
        )
    ax.set_aspect("equal")
    ax.set_xlim(-1.25 * r, 1.25 * r)
    ax.set_ylim(-1.25 * r, 1.25 * r)
    ax.set_xlabel("x (m, cardinal frame, from P'_min)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="lower left", fontsize=6.5)
    return fig


# --- Fig. 13/14: the wall edges' factor ------------------------------------------------------
EDGE_LENGTH_KEYS = ("dl_bot_m", "dl_top_m", "dm_bot_m", "dm_top_m", *colours.DZ_KEYS)


def edge_range_mm(report: Report) -> float:
    """The edge figure's symmetric colour range (mm): the largest |length| drawn."""
    vals = [
        abs(getattr(w, k))
        for s in report.segments
        for w in s.walls
        for k in EDGE_LENGTH_KEYS
        if getattr(w, k) is not None
    ]
    return max(PCSE_MIN_RANGE_MM, 1000 * max(vals, default=0.0))


def edges_figure(report: Report) -> Figure:
    """Fig. 13/14: per segment (a row, top segment first) and wall, the arrows of dl (top and
    bottom edge), dm with delta (the two middle arrows) and dz (four outer arrows), coloured by
    their length on the diverging map, with their values (mm, degrees)."""
    rng = edge_range_mm(report)
    norm = Normalize(-rng, rng)
    fig = new_figure(11.0, 1.9 * len(report.segments) + 0.9, EDGE_MARGINS, (len(report.segments), 1))
    axes = np.atleast_1d(fig.subplots(len(report.segments), 1))
    for ax, s in zip(axes, reversed(report.segments)):
        for w in s.walls:
            _wall_glyph(ax, s.index, w, float(w.eta) * WALL_PITCH, norm)
        ax.set_xlim(-1.0, WALL_PITCH * (report.n_sides - 1) + 1.0)
        ax.set_ylim(-0.5, 1.5)
        ax.set_axis_off()
        ax.set_title(f"segment {s.index}", loc="left")
    w = fig.get_size_inches()[0]
    cax = inch_axes(fig, 0.25 * w, EDGE_BAR_AT_IN, 0.5 * w, BAR_IN)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=CMAP), cax=cax, orientation="horizontal")
    bar.set_label(
        "arrow colour: the deviation (mm); dl edge length, dm wall-axis offset (its angle delta printed), dz edge depth"
    )
    return fig


def _arrow(ax, x0, y0, x1, y1, value, norm, gid) -> None:
    """An arrow coloured by ``value`` (m) on the map, its element's id ``gid`` + ``-arrow``: a
    glyph of the figure's SVG (:mod:`service.export.pages.glyphs`), not an artist."""
    glyphs.of(ax.figure).arrow(
        ax,
        x0,
        y0,
        x1,
        y1,
        CMAP(norm(value * 1000)),
        both=gid.endswith(("dl_bot_m", "dl_top_m")),
        lw=1.6,
        scale=SVG_RC["font.size"],  # an annotation's mutation scale: its text's size
        gid=gid,
    )


def _wall_glyph(ax, seg: int, w, cx: float, norm) -> None:
    """One wall: its outline, label, the eight arrows and their values."""
    hb, ht = 0.5, TOP_WIDTH / 2
    ax.plot([cx - hb, cx - ht, cx + ht, cx + hb, cx - hb], [0, 1, 1, 0, 0], color="#aaa", lw=0.6)
    mark = {"partial": " \u25d0", "imputed": " \u25cb"}.get(getattr(w, "status", None) or "measured", "")
    sheet = glyphs.of(ax.figure)
    sheet.label(ax, cx, 0.5, w.label + mark, size=8, weight="bold")
    gid = f"s{seg}-w{w.eta}-"
    for key, y, half in (("dl_top_m", 1.22, ht), ("dl_bot_m", -0.22, hb)):
        if getattr(w, key) is not None:
            _arrow(ax, cx - half, y, cx + half, y, getattr(w, key), norm, gid + key)
            sheet.label(
                ax,
                cx,
                y + 0.1 if y > 0.5 else y - 0.1,
                mm(getattr(w, key)),
                va="bottom" if y > 0.5 else "top",
                size=6.5,
                gid=gid + key,
            )
    for pos, y in (("top", 0.8), ("bot", 0.2)):
        dm, delta = getattr(w, f"dm_{pos}_m"), getattr(w, f"delta_{pos}_deg")
        if dm is None or delta is None:
            continue
        _arrow(ax, cx, y, cx + 0.35 * float(np.sign(dm) or 1.0), y, dm, norm, gid + f"dm_{pos}_m")
        sheet.label(ax, cx, y + 0.08, deg(delta), va="bottom", size=6, gid=gid + f"delta_{pos}_deg")
    for side, sx in (("left", -1), ("right", 1)):
        for pos, y, half in (("top", 1.0, ht), ("bot", 0.0, hb)):
            key = f"dz_{pos}_{side}_m"
            if getattr(w, key) is None:
                continue
            x = cx + sx * half
            up = 1 if pos == "top" else -1
            _arrow(ax, x, y, x + sx * 0.18, y + up * 0.12, getattr(w, key), norm, gid + key)
            # centred beyond the arrow's tip: clear of the neighbouring wall's label (WALL_PITCH apart)
            sheet.label(
                ax,
                x + sx * 0.25,
                y + up * 0.14,
                mm(getattr(w, key)),
                size=5.5,
                va="bottom" if up > 0 else "top",
                gid=gid + key,
            )
