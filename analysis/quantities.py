"""Every number of the report, declared once (spec sections 3, 5, 7, 10, 12-14, 16, 19, 20).

One row per report quantity: its key (the report.json field name), where it lives (tower,
axis, wall or transition), its unit, the IFC property it becomes (name, measure type and the
factor from the report's unit to the project unit), whether it is an azimuth-like angle whose
differences wrap, whether it is an estimate with an uncertainty (``<key>_sigma`` next to it,
spec section 19), whether the synthetic truth knows it, and a description.

The result dataclasses (:mod:`analysis.results`), the synthetic truth, the comparison of two
analyses, the IFC and USD writers, the property-set templates and the IDS, and the tests all
derive from :data:`QUANTITIES`: adding a quantity, its sigma or its IFC property is one edit
here. This module is plain data (no numpy, no service imports), so both layers can read it.
"""

from __future__ import annotations

from dataclasses import dataclass

LEVELS = ("tower", "axis", "wall", "transition")
SIGMA_SUFFIX = "_sigma"


@dataclass(frozen=True)
class Quantity:
    """One report quantity.

    key: report.json field; level: "tower", "axis", "wall" or "transition"; unit: unit of the
    report value ("m", "deg", "mm", "mm/m", "%", "fraction", "count", "index", "label", "1");
    ifc: IFC property name(s) (a tuple for a vector written as scalars) or None when it is not
    a property; measure: IFC measure type; ifc_scale: IFC value = report value * ifc_scale
    (project units are metre and degree; ratios are fractions); wraps: an azimuth whose
    differences are wrapped to (-180, 180]; sigma: an estimate reported with ``<key>_sigma``;
    truth: the synthetic truth computes it from the exact planes; size: components (1 for a
    scalar); nullable: may be null in the report (then left out of the IFC); kind: "float",
    "int" or "str" (the Python type of one component).
    """

    key: str
    level: str
    unit: str
    description: str
    ifc: str | tuple[str, ...] | None = None
    measure: str | None = None
    ifc_scale: float = 1.0
    wraps: bool = False
    sigma: bool = False
    truth: bool = False
    size: int = 1
    nullable: bool = False
    kind: str = "float"

    @property
    def sigma_key(self) -> str:
        return self.key + SIGMA_SUFFIX

    @property
    def ifc_names(self) -> tuple[str, ...]:
        if self.ifc is None:
            return ()
        return self.ifc if isinstance(self.ifc, tuple) else (self.ifc,)


_L, _A, _R, _C, _I, _T = (
    "IfcLengthMeasure",
    "IfcPlaneAngleMeasure",
    "IfcRatioMeasure",
    "IfcCountMeasure",
    "IfcInteger",
    "IfcLabel",
)


def _edge(name: str, unit: str, ifc: str, measure: str, scale: float, description: str) -> list[Quantity]:
    """The bottom/top (and left/right for the depths) variants of one wall-edge quantity
    (spec section 14): ``name`` holds ``{pos}`` and optionally ``{side}``."""
    out = []
    for pos, pos_ifc in (("bot", "Bottom"), ("top", "Top")):
        sides = (("left", "Left"), ("right", "Right")) if "{side}" in name else ((None, ""),)
        for side, side_ifc in sides:
            key = name.format(pos=pos, side=side)
            out.append(
                Quantity(
                    key,
                    "wall",
                    unit,
                    f"{description} at the {'bottom' if pos == 'bot' else 'top'}" + (f", {side} edge" if side else ""),
                    ifc=ifc.format(pos=pos_ifc, side=side_ifc),
                    measure=measure,
                    ifc_scale=scale,
                    sigma=True,
                    truth=True,
                )
            )
    return out


QUANTITIES: tuple[Quantity, ...] = (
    # --- tower (spec 1, 10, 11) ---------------------------------------------------------------
    Quantity("n_sides", "tower", "count", "N, sides of the regular polygon", "SidesCount", _C, kind="int", truth=True),
    Quantity(
        "reference_radius_m",
        "tower",
        "m",
        "r, circumradius of the reference prism",
        "ReferenceRadius",
        "IfcPositiveLengthMeasure",
        truth=True,
    ),
    Quantity(
        "side_length_m",
        "tower",
        "m",
        "a = 2 r sin(pi/N)",
        "ReferenceSideLength",
        "IfcPositiveLengthMeasure",
        truth=True,
    ),
    Quantity("apothem_m", "tower", "m", "h = r cos(pi/N)", "ReferenceApothem", "IfcPositiveLengthMeasure", truth=True),
    Quantity(
        "cardinal_angle_deg",
        "tower",
        "deg",
        "theta, cardinal orientation angle (Eq. 15-17)",
        "CardinalOrientationAngle",
        _A,
        sigma=True,
        truth=True,
    ),
    Quantity(
        "cardinal_shift", "tower", "index", "c, cardinal shift (Eq. 17)", "CardinalShift", _I, kind="int", truth=True
    ),
    Quantity("point_count", "tower", "count", "points analysed", "PointCount", _C, kind="int"),
    Quantity(
        "tower_id",
        "tower",
        "label",
        "identity of the tower across analyses (spec 1, 16)",
        "TowerId",
        "IfcIdentifier",
        kind="str",
    ),
    # --- segment axis (spec 5, 7, 12) --------------------------------------------------------------
    Quantity("bottom", "axis", "m", "axis point at the segment's bottom (F0)", size=3, sigma=True, truth=True),
    Quantity("top", "axis", "m", "axis point at the segment's top (F0)", size=3, sigma=True, truth=True),
    Quantity("direction", "axis", "1", "unit direction of the axis (F0), V_z > 0", size=3, sigma=True, truth=True),
    Quantity(
        "hz_deg",
        "axis",
        "deg",
        "hz, azimuth of the lean, clockwise from north",
        "AxisAzimuth",
        _A,
        wraps=True,
        sigma=True,
        truth=True,
        nullable=True,
    ),
    Quantity(
        "dv_deg",
        "axis",
        "deg",
        "dv, deviation of the axis from the vertical",
        "AxisDeviationFromVertical",
        _A,
        sigma=True,
        truth=True,
    ),
    Quantity(
        "dl_mm_per_m",
        "axis",
        "mm/m",
        "dl, horizontal displacement per metre of height (m/m in IFC)",
        "AxisDisplacementPerMetre",
        _R,
        ifc_scale=1e-3,
        sigma=True,
        truth=True,
    ),
    Quantity(
        "rms_m",
        "axis",
        "m",
        "RMS of the section centroids about the axis (planes method)",
        "AxisFitRMS",
        _L,
        sigma=True,
    ),
    Quantity(
        "sections_rms_m",
        "axis",
        "m",
        "RMS of the axis, cross-sections method",
        "SectionsAxisFitRMS",
        _L,
        sigma=True,
        nullable=True,
    ),
    Quantity(
        "sections_angle_deg",
        "axis",
        "deg",
        "angle between the two methods' axes",
        "SectionsAxisAngle",
        _A,
        sigma=True,
        nullable=True,
    ),
    Quantity("sections_used", "axis", "count", "cross-sections used by the sections method", kind="int"),
    Quantity("sections_skipped", "axis", "count", "cross-sections skipped (a wall with too few points)", kind="int"),
    # --- wall panel (spec 3, 13, 14, 20) -----------------------------------------------------------
    Quantity(
        "eta", "wall", "index", "eta, wall index (normal at azimuth eta 360/N)", "WallIndex", _I, kind="int", truth=True
    ),
    Quantity("label", "wall", "label", "compass label of the wall", "WallLabel", _T, kind="str", truth=True),
    Quantity("status", "wall", "label", "measured, partial or imputed (spec 20)", "MeasurementStatus", _T, kind="str"),
    Quantity(
        "coverage",
        "wall",
        "fraction",
        "share of the panel's 0.25 m cells holding an inlier (spec 20)",
        "Coverage",
        "IfcNormalisedRatioMeasure",
    ),
    Quantity(
        "plane", "wall", "1", "wall plane (a, b, c, d) in F0, outward unit normal", size=4, sigma=True, truth=True
    ),
    Quantity("rms_m", "wall", "m", "RMS of the wall plane fit", "PlaneFitRMS", _L, sigma=True, nullable=True),
    Quantity("inliers", "wall", "count", "inliers of the wall plane", "InlierCount", _C, kind="int"),
    Quantity("rms_pcse_m", "wall", "m", "RMS of the PCSE plane fit", "PCSEPlaneFitRMS", _L, sigma=True, nullable=True),
    Quantity(
        "dn_deg", "wall", "deg", "dn, inclination of the wall from plumb", "NormalDeviation", _A, sigma=True, truth=True
    ),
    Quantity(
        "ds_deg",
        "wall",
        "deg",
        "ds, slope direction within the wall (0 = leans inward)",
        "SlopeDirection",
        _A,
        wraps=True,
        sigma=True,
        truth=True,
        nullable=True,
    ),
    *_edge("dl_{pos}_m", "m", "EdgeLengthDeviation{pos}", _L, 1.0, "dl, edge length deviation"),
    *_edge(
        "dl_{pos}_pct",
        "%",
        "EdgeLengthDeviationRelative{pos}",
        _R,
        1e-2,
        "|dl| / 2w, relative edge length deviation (fraction in IFC)",
    ),
    *_edge("dm_{pos}_m", "m", "WallAxisOffset{pos}", _L, 1.0, "dm, offset of the wall's vertical axis"),
    *_edge("delta_{pos}_deg", "deg", "WallAxisAngle{pos}", _A, 1.0, "delta, angle of the wall's vertical axis"),
    *_edge("dz_{pos}_{side}_m", "m", "EdgeDepthDeviation{pos}{side}", _L, 1.0, "dz, edge depth deviation"),
    Quantity("pcse_inliers", "wall", "count", "inliers of the PCSE plane fit", kind="int"),
    Quantity("points", "wall", "count", "points the partition gives to the wall", kind="int"),
    # --- transition (spec 7, 12) ----------------------------------------------------------------
    Quantity(
        "t_mm",
        "transition",
        "mm",
        "T, axis offset to the next segment (cardinal frame)",
        ("TransitionDx", "TransitionDy", "TransitionDz"),
        _L,
        ifc_scale=1e-3,
        size=3,
        sigma=True,
        truth=True,
    ),
)


def at(level: str) -> tuple[Quantity, ...]:
    """The quantities of one level, in table order."""
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}")
    return tuple(q for q in QUANTITIES if q.level == level)


def by_key(level: str) -> dict[str, Quantity]:
    return {q.key: q for q in at(level)}


def estimates(level: str) -> tuple[Quantity, ...]:
    """The quantities of ``level`` that carry a sigma (spec section 19)."""
    return tuple(q for q in at(level) if q.sigma)


def scalar_estimates(level: str) -> tuple[Quantity, ...]:
    """Scalar estimates: what a comparison of two analyses differences (spec section 15)."""
    return tuple(q for q in estimates(level) if q.size == 1)
