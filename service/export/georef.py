"""Local origin and georeferencing of the exports (spec sections 16 and 17).

The model's (0, 0, 0) is the tower's base point P'_min (spec 7: the point of axis 1 at the
height of the lowest tower point) with x and y rounded to whole centimetres and z the bottom
of segment 1, so storey 1 has Elevation 0 and a re-scan of the same tower (another epoch, TLS
vs ALS) lands on the same origin to within the rounding. The model's X and Y axes stay
parallel to F0's (the CRS grid when there is one): IfcMapConversion needs no rotation, and
true north in model coordinates is the grid's +Y turned by the meridian convergence at the
origin.

The CRS is the ``crs`` option, else the one the input file names (``report.input["crs"]``,
filled by the LAS and E57 readers); pyproj (PROJ's database, offline) gives its datum, map
unit, the origin's latitude and longitude and the convergence.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass

import numpy as np

from analysis.errors import ParameterError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

# the local origin's x and y are rounded to this grid (spec 16: whole centimetres)
ORIGIN_XY_STEP_M = 0.01
_EPSG = re.compile(r"^(?:EPSG:)?(\d{1,6})$", re.IGNORECASE)


@dataclass(frozen=True)
class Georef:
    """What pyproj knows of a projected CRS at the local origin.

    name: "EPSG:NNNN" (or the CRS's name when it has no EPSG code); datum: geodetic datum
    name; vertical_datum: vertical datum name or None; map_unit: unit name of the easting
    axis ("metre"); lat_deg / lon_deg: the origin's geographic position (degrees, on the
    CRS's own geodetic datum); convergence_deg: meridian convergence at the origin (degrees,
    positive where grid north lies east of true north, PROJ's sign)."""

    name: str
    datum: str
    vertical_datum: str | None
    map_unit: str
    lat_deg: float
    lon_deg: float
    convergence_deg: float


@dataclass(frozen=True)
class LocalFrame:
    """origin: (3,) F0 (input or CRS) coordinates of the model's (0, 0, 0), metres;
    georef: the CRS facts, or None when no CRS is known."""

    origin: np.ndarray
    georef: Georef | None

    def local(self, p) -> np.ndarray:
        """F0 point(s) (..., 3) to model coordinates (metres)."""
        return np.asarray(p, dtype=float) - self.origin

    @property
    def true_north(self) -> tuple[float, float]:
        """Geographic north as a model-plane direction (x, y): the grid's +Y turned by the
        convergence (grid north east of true north means true north is west of +Y)."""
        if self.georef is None:
            return (0.0, 1.0)
        g = math.radians(self.georef.convergence_deg)
        return (-math.sin(g), math.cos(g))


def canonical_crs(text: str) -> str:
    """ "EPSG:NNNN" for "EPSG:NNNN" or "NNNN"; raises ParameterError otherwise."""
    m = _EPSG.match(text.strip())
    if not m:
        raise ParameterError(f"crs must be 'EPSG:NNNN', got {text!r}.")
    return f"EPSG:{int(m.group(1))}"


def projected_crs(text: str):
    """The pyproj CRS of ``text`` (EPSG code or WKT); ParameterError when PROJ does not know it
    or it is not a projected CRS in metres (the analysis works in metres)."""
    import pyproj  # PROJ's database: when a CRS is looked up, not when the CLI starts

    try:
        crs = pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError as exc:
        raise ParameterError(
            f"crs {text!r} is not a CRS that PROJ knows: give an EPSG code such as EPSG:3346."
        ) from exc
    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    if not horiz.is_projected:
        raise ParameterError(
            f"crs {text!r} ({crs.name}) is not a projected CRS: the exports need grid coordinates in "
            "metres (e.g. a UTM or national transverse Mercator grid)."
        )
    unit = horiz.axis_info[0].unit_name if horiz.axis_info else "metre"
    if unit != "metre":
        raise ParameterError(f"crs {text!r} ({crs.name}) has its grid in {unit}; the exports need metres.")
    return crs


def resolve_crs(option: str | None, input_meta: dict) -> str | None:
    """The CRS of F0: the ``crs`` option wins, else what the input file names (spec 16)."""
    if option:
        return option
    found = (input_meta or {}).get("crs")
    return found or None


def georef_at(crs_text: str, origin: np.ndarray) -> Georef:
    """Datum, units, geographic position and meridian convergence at ``origin`` (F0, m)."""
    import pyproj

    crs = projected_crs(crs_text)
    horiz = crs.sub_crs_list[0] if crs.is_compound else crs
    vert = crs.sub_crs_list[1].datum.name if crs.is_compound and len(crs.sub_crs_list) > 1 else None
    geo = horiz.geodetic_crs
    lon, lat = pyproj.Transformer.from_crs(horiz, geo, always_xy=True).transform(float(origin[0]), float(origin[1]))
    conv = pyproj.Proj(horiz).get_factors(lon, lat).meridian_convergence
    epsg = crs.to_epsg()
    name = canonical_crs(crs_text) if _EPSG.match(crs_text.strip()) else (f"EPSG:{epsg}" if epsg else crs.name)
    return Georef(
        name=name,
        datum=horiz.datum.name,
        vertical_datum=vert,
        map_unit=horiz.axis_info[0].unit_name,
        lat_deg=float(lat),
        lon_deg=float(lon),
        convergence_deg=float(conv),
    )


def base_origin(report) -> np.ndarray:
    """The model origin in F0 (spec 16): P'_min's x and y to whole centimetres, the bottom of
    segment 1 as z."""
    base = np.asarray(report.segments[0].axis.bottom, dtype=float)
    xy = np.round(base[:2] / ORIGIN_XY_STEP_M) * ORIGIN_XY_STEP_M
    return np.array([xy[0], xy[1], float(report.segments[0].z_bottom_m)])


def local_frame(report, crs_option: str | None = None) -> LocalFrame:
    """The export frame of ``report``: its origin and, when a CRS is known, its georeference.

    A bad ``crs`` option is the user's error (ParameterError); a CRS in the input file that
    PROJ cannot use (an unknown code, a local engineering frame) leaves the model without a
    map conversion, its origin still written as LocalOriginX/Y/Z, and says so in the log."""
    origin = base_origin(report)
    if crs_option:
        return LocalFrame(origin=origin, georef=georef_at(crs_option, origin))
    crs = resolve_crs(None, report.input)
    if not crs:
        return LocalFrame(origin=origin, georef=None)
    try:
        return LocalFrame(origin=origin, georef=georef_at(crs, origin))
    except ParameterError as exc:
        logger.warning("the input's CRS is not used for georeferencing: %s", exc.message)
        return LocalFrame(origin=origin, georef=None)


def dms(deg: float) -> tuple[int, int, int, int]:
    """IfcCompoundPlaneAngleMeasure of an angle in degrees: (deg, min, s, millionths of s),
    every part with the angle's sign."""
    sign = -1 if deg < 0 else 1
    micro = round(abs(deg) * 3600e6)
    d, rest = divmod(micro, 3600 * 10**6)
    m, rest = divmod(rest, 60 * 10**6)
    s, us = divmod(rest, 10**6)
    return (sign * d, sign * m, sign * s, sign * us)
