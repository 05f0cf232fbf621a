"""Arrows and labels written into a figure's SVG beside what matplotlib draws, not an artist each.

The edge figure (:func:`service.export.pages.figures.edges_figure`) carries eight arrows and
as many values a wall: 256 of each in an octagon of four segments. As matplotlib artists (a
``FancyArrowPatch`` and a ``Text`` each) they were most of the figure's time: 0.15 of 0.19 s,
best of 7 here (the arrows 0.065 s, the labels 0.08). A matplotlib collection would draw them
at once but writes its members into the SVG without ids of their own, and each arrow and each
value keeps its id (``s{segment}-w{eta}-{key}``, the arrow's with ``-arrow``), by which a reader
of the page or a test finds it. So :class:`Glyphs` keeps them as data in the axes' coordinates
and :func:`svg` writes them, one element each, once the figure's SVG is made (at its 72 units an
inch: a point is a unit).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from html import escape

import numpy as np
from matplotlib import font_manager
from matplotlib.colors import to_hex

SVG_DPI = 72.0  # matplotlib's SVG: one user unit a point
# a "->" arrow head as matplotlib's ArrowStyle draws it: its length and half-width in units of
# the arrow's mutation scale (ArrowStyle.CurveB's head_length 0.4 and head_width 0.2)
HEAD_LENGTH, HEAD_HALF_WIDTH = 0.4, 0.2
_ANCHOR = {"center": "middle", "left": "start", "right": "end"}
_BASELINE = {"bottom": "text-after-edge", "top": "text-before-edge", "center": "central", "baseline": "auto"}


@dataclass
class Glyphs:
    """The arrows and labels of one figure, each with its axes."""

    arrows: list = field(default_factory=list)  # (ax, x0, y0, x1, y1, rgba, both ends, lw, head scale, gid)
    labels: list = field(default_factory=list)  # (ax, x, y, text, size pt, weight, ha, va, gid or None)

    def arrow(self, ax, x0, y0, x1, y1, rgba, *, both: bool, lw: float, scale: float, gid: str) -> None:
        self.arrows.append((ax, x0, y0, x1, y1, rgba, both, lw, scale, gid))

    def label(self, ax, x, y, text: str, *, size: float, ha="center", va="center", weight="normal", gid=None):
        self.labels.append((ax, x, y, text, size, weight, ha, va, gid))


def of(fig) -> Glyphs:
    """The figure's glyphs, made at the first call."""
    if not hasattr(fig, "hbim_glyphs"):
        fig.hbim_glyphs = Glyphs()
    return fig.hbim_glyphs


def svg(fig) -> str:
    """The figure's glyphs as one SVG group ('' without any), in the coordinates of the SVG that
    matplotlib writes of the figure (``print_svg``: 72 units an inch, y down)."""
    glyphs = getattr(fig, "hbim_glyphs", None)
    if glyphs is None or not (glyphs.arrows or glyphs.labels):
        return ""
    scale = SVG_DPI / fig.dpi
    height = fig.bbox.height * scale

    def at(ax, xy) -> np.ndarray:
        p = ax.transData.transform(np.asarray(xy, dtype=float)) * scale
        p[..., 1] = height - p[..., 1]
        return p

    out = ['<g class="glyphs">']  # no id: each figure on a page has its own group
    for ax, x0, y0, x1, y1, rgba, both, lw, head, gid in glyphs.arrows:
        a, b = at(ax, [(x0, y0), (x1, y1)])
        d = f"M {_xy(a)} L {_xy(b)}" + _head(a, b, head) + (_head(b, a, head) if both else "")
        style = (
            f"fill: none; stroke: {to_hex(rgba)}; stroke-width: {lw:g}; stroke-linecap: butt; stroke-linejoin: miter"
        )
        out.append(f'<path id="{escape(gid)}-arrow" d="{d}" style="{style}"/>')
    for ax, x, y, text, size, weight, ha, va, gid in glyphs.labels:
        p = at(ax, (x, y))
        ident = f' id="{escape(gid)}"' if gid else ""
        font = f"font: {weight} {size:g}px '{_family()}'"
        style = f"{font}; text-anchor: {_ANCHOR[ha]}; dominant-baseline: {_BASELINE[va]}"
        out.append(f'<text{ident} x="{p[0]:.3f}" y="{p[1]:.3f}" style="{style}">{escape(text)}</text>')
    out.append("</g>")
    return "\n".join(out) + "\n"


@cache
def _family() -> str:
    """The family of matplotlib's default font, which the figure's own texts are written in."""
    return font_manager.get_font(font_manager.findfont(font_manager.FontProperties())).family_name


def _xy(p) -> str:
    return f"{p[0]:.3f} {p[1]:.3f}"


def _head(a: np.ndarray, b: np.ndarray, scale: float) -> str:
    """The open head at ``b`` of an arrow from ``a``: two strokes back from its tip."""
    u = b - a
    n = float(np.hypot(*u))
    if n == 0:
        return ""
    u = u / n
    v = np.array([-u[1], u[0]])
    back = b - HEAD_LENGTH * scale * u
    return f" M {_xy(back + HEAD_HALF_WIDTH * scale * v)} L {_xy(b)} L {_xy(back - HEAD_HALF_WIDTH * scale * v)}"
