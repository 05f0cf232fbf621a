"""The one colour map of the exports (spec sections 16, 17): IFC surface styles, USD
materials and the viewer page colour the walls from here.

A diverging blue - grey - red map (Moreland's cool-warm end points, which stay apart for the
common colour-vision deficiencies) interpolated linearly in CIELAB, so equal steps of the
parameter are equal steps of perceived colour; the range is symmetric about 0, [-s, s] with
s the largest |value| of the chosen parameter over the tower's walls, and the exports write
it down as the legend (ColourParameter / ColourMin / ColourMax, hbim:color_range).
"""

from __future__ import annotations

import numpy as np

from analysis.quantities import at

# sRGB (0-255) end points and centre of the map: Moreland (2009) "cool to warm"
_COOL, _CENTRE, _WARM = (59, 76, 192), (221, 221, 221), (180, 4, 38)
DEFAULT_PARAMETER = "dz_mean_m"
# the IFC property name of the default parameter (the viewer computes it from the four edge depths)
DEFAULT_PROPERTY = "EdgeDepthDeviationMean"
# walls imputed without data (spec 20) are drawn translucent, with this opacity, in the IFC (its
# surface style's Transparency is 1 - this), the USD (the material's opacity) and the viewer page
IMPUTED_OPACITY = 0.4
DZ_KEYS = ("dz_bot_left_m", "dz_bot_right_m", "dz_top_left_m", "dz_top_right_m")
# parameters a wall can be coloured by: the mean edge depth deviation and every scalar float
# wall quantity; the IFC legend (ColourMin/Max) is a length, so the IFC takes the lengths only
PARAMETERS = (DEFAULT_PARAMETER,) + tuple(q.key for q in at("wall") if q.kind == "float" and q.size == 1)
LENGTH_PARAMETERS = (DEFAULT_PARAMETER,) + tuple(
    q.key for q in at("wall") if q.kind == "float" and q.size == 1 and q.measure == "IfcLengthMeasure"
)
# a colour-legend range is never narrower than this (a perfect tower would divide by zero)
MIN_RANGE = 1e-9
# CIE D65 white
_WHITE = np.array([0.95047, 1.0, 1.08883])
_M = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])


def _lin(c):
    c = np.asarray(c, dtype=float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _gamma(c):
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _lab(rgb255):
    xyz = _M @ _lin(np.asarray(rgb255, dtype=float) / 255) / _WHITE
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def _srgb(lab):
    fy = (lab[0] + 16) / 116
    f = np.array([fy + lab[1] / 500, fy, fy - lab[2] / 200])
    xyz = np.where(f > 6 / 29, f**3, 3 * (6 / 29) ** 2 * (f - 4 / 29)) * _WHITE
    return _gamma(np.linalg.solve(_M, xyz))


_LAB = [_lab(c) for c in (_COOL, _CENTRE, _WARM)]


def srgb(t: float) -> tuple[float, float, float]:
    """sRGB colour (0-1 each) of t in [-1, 1] (clipped): -1 cool, 0 centre, +1 warm."""
    t = max(-1.0, min(1.0, float(t)))
    end = _LAB[0] if t < 0 else _LAB[2]
    return tuple(float(x) for x in _srgb(_LAB[1] + abs(t) * (end - _LAB[1])))


def to_linear(rgb) -> list[float]:
    """sRGB (0-1 each) to linear RGB."""
    return [float(x) for x in _lin(rgb)]


def linear_rgb(t: float) -> tuple[float, float, float]:
    """The same colour in linear RGB (what USD's displayColor and UsdPreviewSurface take)."""
    return tuple(float(x) for x in _lin(srgb(t)))


def table(n: int = 65) -> list[list[float]]:
    """``n`` sRGB samples from -1 to +1, for the viewer page's legend and lookup."""
    return [[round(c, 5) for c in srgb(t)] for t in np.linspace(-1.0, 1.0, n)]


def wall_value(w, key: str):
    """The parameter value of a wall (report units), or None."""
    if key == DEFAULT_PARAMETER:
        vals = [getattr(w, k) for k in DZ_KEYS]
        return None if any(v is None for v in vals) else float(np.mean(vals))
    return getattr(w, key)


def legend(report, key: str = DEFAULT_PARAMETER) -> tuple[float, float]:
    """Symmetric range (-s, s) of the parameter over every wall of the tower (report units)."""
    vals = [wall_value(w, key) for s in report.segments for w in s.walls]
    s = max((abs(v) for v in vals if v is not None), default=0.0)
    s = max(s, MIN_RANGE)
    return (-s, s)


def wall_t(w, key: str, rng: tuple[float, float]) -> float:
    """The wall's position in the legend, -1..1 (0 when the value is null)."""
    v = wall_value(w, key)
    return 0.0 if v is None else v / rng[1]


def property_name(key: str) -> str:
    """The IFC property (of the HBIM set) that shows the wall quantity ``key``."""
    return DEFAULT_PROPERTY if key == DEFAULT_PARAMETER else next(q.ifc for q in at("wall") if q.key == key)
