"""The property set of spec section 16: one table that drives the IFC templates, the IDS,
the IFC writer, the README table and the tests.

Names are fixed (they become Revit parameters ``<set>.<Name>``); only the set's name is
configurable (``pset_name``), because buildingSMART reserves the ``Pset_`` prefix for its
own sets and some validators flag custom sets that use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

DEFAULT_PSET_NAME = "Pset_HBIMSymmetry"
AXIS_OBJECT_TYPE = "HBIMSymmetryAxis"


@dataclass(frozen=True)
class Prop:
    """One property: where it goes ("building", "axis", "wall"), its fixed name, its IFC
    measure type, how to get its value from the report (in the project units: metres,
    degrees, fractions), and whether the report may leave it null (then it is left out)."""

    on: str
    name: str
    measure: str
    get: Callable[[dict], Any]
    optional: bool = False
    description: str = ""


def _t(ctx, k):
    t = ctx.get("transition")
    return None if t is None else t["t_mm"][k] / 1000.0


def _ratio(v, scale):
    return None if v is None else v / scale


PROPS: tuple[Prop, ...] = (
    # building: ctx = {"report", "sensor", "version"}
    Prop("building", "SidesCount", "IfcCountMeasure", lambda c: c["report"]["n_sides"], description="N, sides of the regular polygon"),
    Prop("building", "SegmentsCount", "IfcCountMeasure", lambda c: len(c["report"]["segments"]), description="S, vertical segments"),
    Prop("building", "ReferenceRadius", "IfcPositiveLengthMeasure", lambda c: c["report"]["reference_radius_m"], description="r, circumradius of the reference prism"),
    Prop("building", "ReferenceSideLength", "IfcPositiveLengthMeasure", lambda c: c["report"]["side_length_m"], description="a = 2 r sin(pi/N)"),
    Prop("building", "ReferenceApothem", "IfcPositiveLengthMeasure", lambda c: c["report"]["apothem_m"], description="h = r cos(pi/N)"),
    Prop("building", "CardinalOrientationAngle", "IfcPlaneAngleMeasure", lambda c: c["report"]["cardinal_angle_deg"], description="theta (Eq. 15-17)"),
    Prop("building", "CardinalShift", "IfcInteger", lambda c: c["report"]["cardinal_shift"], description="c (Eq. 17)"),
    Prop("building", "PointCount", "IfcCountMeasure", lambda c: c["report"]["point_count"], description="points analysed"),
    Prop("building", "Sensor", "IfcLabel", lambda c: c.get("sensor"), optional=True, description="sensor label (TLS, ALS, ...)"),
    Prop("building", "SoftwareVersion", "IfcLabel", lambda c: f"hbim-symmetry {c['version']}", description="product version"),
    # axis: ctx = {"segment", "transition" (to the next segment or None)}
    Prop("axis", "SegmentIndex", "IfcInteger", lambda c: c["segment"]["index"], description="i, from the bottom"),
    Prop("axis", "AxisAzimuth", "IfcPlaneAngleMeasure", lambda c: c["segment"]["axis"]["hz_deg"], optional=True, description="hz, azimuth of the lean, clockwise from north"),
    Prop("axis", "AxisDeviationFromVertical", "IfcPlaneAngleMeasure", lambda c: c["segment"]["axis"]["dv_deg"], description="dv"),
    Prop("axis", "AxisDisplacementPerMetre", "IfcRatioMeasure", lambda c: c["segment"]["axis"]["dl_mm_per_m"] / 1000.0, description="dl, horizontal displacement per metre of height (m/m)"),
    Prop("axis", "AxisFitRMS", "IfcLengthMeasure", lambda c: c["segment"]["axis"]["rms_m"], description="RMS of the section centroids (planes method)"),
    Prop("axis", "SectionsAxisFitRMS", "IfcLengthMeasure", lambda c: c["segment"]["axis"]["sections_rms_m"], optional=True, description="RMS, cross-sections method"),
    Prop("axis", "SectionsAxisAngle", "IfcPlaneAngleMeasure", lambda c: c["segment"]["axis"]["sections_angle_deg"], optional=True, description="angle between the two methods' axes"),
    Prop("axis", "TransitionDx", "IfcLengthMeasure", lambda c: _t(c, 0), optional=True, description="T to the next segment, x"),
    Prop("axis", "TransitionDy", "IfcLengthMeasure", lambda c: _t(c, 1), optional=True, description="T to the next segment, y"),
    Prop("axis", "TransitionDz", "IfcLengthMeasure", lambda c: _t(c, 2), optional=True, description="T to the next segment, z"),
    # wall: ctx = {"segment", "wall"}
    Prop("wall", "SegmentIndex", "IfcInteger", lambda c: c["segment"]["index"], description="i"),
    Prop("wall", "WallIndex", "IfcInteger", lambda c: c["wall"]["eta"], description="eta"),
    Prop("wall", "WallLabel", "IfcLabel", lambda c: c["wall"]["label"], description="compass label"),
    Prop("wall", "PlaneFitRMS", "IfcLengthMeasure", lambda c: c["wall"]["rms_m"], description="RMS of the wall plane fit"),
    Prop("wall", "InlierCount", "IfcCountMeasure", lambda c: c["wall"]["inliers"], description="inliers of the wall plane"),
    Prop("wall", "PCSEPlaneFitRMS", "IfcLengthMeasure", lambda c: c["wall"]["rms_pcse_m"], description="RMS of the PCSE plane fit"),
    Prop("wall", "NormalDeviation", "IfcPlaneAngleMeasure", lambda c: c["wall"]["dn_deg"], description="dn, inclination from plumb"),
    Prop("wall", "SlopeDirection", "IfcPlaneAngleMeasure", lambda c: c["wall"]["ds_deg"], optional=True, description="ds, 0 = leans inward"),
    Prop("wall", "EdgeLengthDeviationBottom", "IfcLengthMeasure", lambda c: c["wall"]["dl_bot_m"], description="dl at the bottom"),
    Prop("wall", "EdgeLengthDeviationTop", "IfcLengthMeasure", lambda c: c["wall"]["dl_top_m"], description="dl at the top"),
    Prop("wall", "EdgeLengthDeviationRelativeBottom", "IfcRatioMeasure", lambda c: _ratio(c["wall"]["dl_bot_pct"], 100.0), description="|dl| / 2w at the bottom (fraction)"),
    Prop("wall", "EdgeLengthDeviationRelativeTop", "IfcRatioMeasure", lambda c: _ratio(c["wall"]["dl_top_pct"], 100.0), description="|dl| / 2w at the top (fraction)"),
    Prop("wall", "WallAxisOffsetBottom", "IfcLengthMeasure", lambda c: c["wall"]["dm_bot_m"], description="dm at the bottom"),
    Prop("wall", "WallAxisOffsetTop", "IfcLengthMeasure", lambda c: c["wall"]["dm_top_m"], description="dm at the top"),
    Prop("wall", "WallAxisAngleBottom", "IfcPlaneAngleMeasure", lambda c: c["wall"]["delta_bot_deg"], description="delta at the bottom"),
    Prop("wall", "WallAxisAngleTop", "IfcPlaneAngleMeasure", lambda c: c["wall"]["delta_top_deg"], description="delta at the top"),
    Prop("wall", "EdgeDepthDeviationBottomLeft", "IfcLengthMeasure", lambda c: c["wall"]["dz_bot_left_m"], description="dz, bottom left edge"),
    Prop("wall", "EdgeDepthDeviationBottomRight", "IfcLengthMeasure", lambda c: c["wall"]["dz_bot_right_m"], description="dz, bottom right edge"),
    Prop("wall", "EdgeDepthDeviationTopLeft", "IfcLengthMeasure", lambda c: c["wall"]["dz_top_left_m"], description="dz, top left edge"),
    Prop("wall", "EdgeDepthDeviationTopRight", "IfcLengthMeasure", lambda c: c["wall"]["dz_top_right_m"], description="dz, top right edge"),
)

# the IFC class each variant goes on
ENTITY = {"building": "IfcBuilding", "axis": "IfcBuildingElementProxy", "wall": "IfcWall"}


def props(on: str) -> list[Prop]:
    return [p for p in PROPS if p.on == on]


def values(on: str, ctx: dict) -> dict[str, Any]:
    """{name: value} of one variant for one element; nulls left out (spec section 16)."""
    out = {}
    for p in props(on):
        v = p.get(ctx)
        if v is not None:
            out[p.name] = v
    return out


def check_pset_name(name: str) -> str:
    """A property set name: an IfcLabel without spaces (it becomes a Revit parameter prefix)."""
    from analysis.errors import ParameterError

    if not name or len(name) > 64 or not all(ch.isalnum() or ch in "_-" for ch in name):
        raise ParameterError(f"pset_name must be 1-64 letters, digits, '_' or '-', got {name!r}.")
    return name
