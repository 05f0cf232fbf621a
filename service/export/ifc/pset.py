"""The property sets of spec sections 16 and 19, derived from the quantity table
(:data:`analysis.quantities.QUANTITIES`): they drive the IFC templates, the IDS, the IFC writer,
the README table and the tests.

Names are fixed (they become Revit parameters ``<set>.<Name>``); only the set's name is
configurable (``pset_name``), because buildingSMART reserves the ``Pset_`` prefix for its
own sets and some validators flag custom sets that use it. The uncertainties go into a second
set ``<pset_name>Uncertainty`` with the same property names and measure types (spec 19).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from analysis.quantities import QUANTITIES, Quantity
from service.export.options import DEFAULT_PSET_NAME, check_pset_name  # noqa: F401 - the set's name is a parameter


# the committed templates and IDS of the default set (`hbim-symmetry templates`; test_export checks they are current)
def _template_dir() -> Path:
    """The committed templates: the checkout's ifc_templates/, else the installed package data."""
    checkout = Path(__file__).resolve().parents[3] / "ifc_templates"
    if checkout.is_dir():
        return checkout
    spec = importlib.util.find_spec("ifc_templates")
    locations = list(spec.submodule_search_locations or ()) if spec else []
    return Path(locations[0]) if locations else checkout


TEMPLATE_DIR = _template_dir()

UNCERTAINTY_SUFFIX = "Uncertainty"
AXIS_OBJECT_TYPE = "HBIMSymmetryAxis"
# where each report level's properties go: the tower on the building, transitions on the axis
# element of their lower segment (spec section 16)
VARIANT_OF_LEVEL = {"tower": "building", "axis": "axis", "wall": "wall", "transition": "axis"}
# the IFC class each variant goes on
ENTITY = {"building": "IfcBuilding", "axis": "IfcBuildingElementProxy", "wall": "IfcWall"}
VARIANTS = tuple(ENTITY)


@dataclass(frozen=True)
class Prop:
    """One property: where it goes ("building", "axis", "wall"), its fixed name, its IFC
    measure type, how to get its value (in the project units: metres, degrees, fractions) from
    the element's context, whether it may be absent (a null in the report is left out), and
    whether it has an uncertainty (then ``get_sigma`` gives it, for the Uncertainty set).

    Contexts: building {"report", "sensor", "version", "origin" ((3,) F0 coordinates of the model's
    origin), "colour" ((parameter key, legend min, legend max) of the wall colours)}; axis
    {"segment", "transition" (to the next segment, or None)}; wall {"segment", "wall"}. The values are typed results
    (:mod:`analysis.results`)."""

    on: str
    name: str
    measure: str
    get: Callable[[dict], Any]
    optional: bool = False
    description: str = ""
    get_sigma: Callable[[dict], Any] | None = None


_SOURCE = {"tower": "report", "axis": "segment", "wall": "wall", "transition": "transition"}


def _getter(q: Quantity, attr: str, component: int | None) -> Callable[[dict], Any]:
    """Value of ``attr`` of the element the quantity's level lives on, scaled to IFC units."""

    def get(ctx: dict):
        obj = ctx.get(_SOURCE[q.level])
        if obj is None:
            return None
        if q.level == "axis":
            obj = obj.axis
        v = getattr(obj, attr)
        if v is not None and component is not None:
            v = v[component]  # a vector's component may be absent on its own (a sigma without the bootstrap)
        if v is None:
            return None
        return v * q.ifc_scale if q.kind == "float" else v

    return get


def _from_table() -> list[Prop]:
    out = []
    for q in QUANTITIES:
        for k, name in enumerate(q.ifc_names):
            comp = k if q.size > 1 else None
            out.append(
                Prop(
                    VARIANT_OF_LEVEL[q.level],
                    name,
                    q.measure,
                    _getter(q, q.key, comp),
                    optional=q.nullable or q.level == "transition",
                    description=q.description,
                    get_sigma=_getter(q, q.sigma_key, comp) if q.sigma else None,
                )
            )
    return out


def _warnings(report) -> str | None:
    """The report's warnings as text, one a line (None when there is none)."""
    lines = [f"{w.code}: {w.message}" for w in getattr(report, "warnings", [])]
    return "\n".join(lines) if lines else None


def _segment_index(ctx: dict):
    return ctx["segment"].index


# properties that are not report quantities: identities and the export's own labels
_BEFORE = (
    Prop("axis", "SegmentIndex", "IfcInteger", _segment_index, description="i, segment from the bottom"),
    Prop("wall", "SegmentIndex", "IfcInteger", _segment_index, description="i, segment from the bottom"),
)
_AFTER = (
    Prop(
        "building",
        "SegmentsCount",
        "IfcCountMeasure",
        lambda c: len(c["report"].segments),
        description="S, vertical segments",
    ),
    Prop(
        "building",
        "Sensor",
        "IfcLabel",
        lambda c: c.get("sensor"),
        optional=True,
        description="sensor label (TLS, ALS, ...)",
    ),
    Prop(
        "building",
        "SoftwareVersion",
        "IfcLabel",
        lambda c: f"hbim-symmetry {c['version']}",
        description="product version",
    ),
    Prop(
        "building",
        "Warnings",
        "IfcText",
        lambda c: _warnings(c["report"]),
        optional=True,
        description="what the analysis left out or imputed: one 'code: message' a line",
    ),
    # the model's origin in the input's (or the CRS's) coordinates, written with or without a
    # CRS so that the offset is never lost (spec 16)
    *(
        Prop(
            "building",
            f"LocalOrigin{axis}",
            "IfcLengthMeasure",
            (lambda c, k=k: float(c["origin"][k])),
            description=f"{axis} of the model's origin (0, 0, 0) in the input's coordinates (m)",
        )
        for k, axis in enumerate("XYZ")
    ),
    # the legend of the wall colours (spec 16): which parameter, and the range the map spans
    Prop(
        "building",
        "ColourParameter",
        "IfcLabel",
        lambda c: c["colour"][0],
        description="report key of the wall parameter the surface colours show",
    ),
    Prop(
        "building",
        "ColourMin",
        "IfcLengthMeasure",
        lambda c: c["colour"][1],
        description="parameter value (m) at the cool end of the colour map",
    ),
    Prop(
        "building",
        "ColourMax",
        "IfcLengthMeasure",
        lambda c: c["colour"][2],
        description="parameter value (m) at the warm end of the colour map",
    ),
)

PROPS: tuple[Prop, ...] = tuple(p for on in VARIANTS for p in (*_BEFORE, *_from_table(), *_AFTER) if p.on == on)


def props(on: str) -> list[Prop]:
    return [p for p in PROPS if p.on == on]


def sigma_props(on: str) -> list[Prop]:
    """The properties of the Uncertainty set (spec section 19): those with a sigma."""
    return [p for p in PROPS if p.on == on and p.get_sigma is not None]


def values(on: str, ctx: dict) -> dict[str, Any]:
    """{name: value} of one variant for one element; nulls left out (spec section 16)."""
    return {p.name: v for p in props(on) if (v := p.get(ctx)) is not None}


def sigma_values(on: str, ctx: dict) -> dict[str, Any]:
    """{name: sigma} of one variant for one element, in IFC units; absent sigmas left out."""
    return {p.name: v for p in sigma_props(on) if (v := p.get_sigma(ctx)) is not None}


def uncertainty_name(pset_name: str) -> str:
    return pset_name + UNCERTAINTY_SUFFIX
