"""The one table of quantities against the contract (spec sections 16, 18, 19): every field
name and IFC property the spec fixes is declared, at its level, and everything derived from
the table (results, truth, property sets) agrees with it."""

from __future__ import annotations

from dataclasses import fields

import pytest
from contract import SPEC_FIELDS

from analysis.quantities import LEVELS, QUANTITIES, at
from analysis.results import AxisResult, Report, TransitionResult, WallResult
from service.export.ifc.pset import props, sigma_props

# spec section 16: the fixed IFC property names of each element
SPEC_PROPS = {
    "building": {
        "SidesCount",
        "SegmentsCount",
        "ReferenceRadius",
        "ReferenceSideLength",
        "ReferenceApothem",
        "CardinalOrientationAngle",
        "CardinalShift",
        "PointCount",
        "Sensor",
        "SoftwareVersion",
    },
    "axis": {
        "SegmentIndex",
        "AxisAzimuth",
        "AxisDeviationFromVertical",
        "AxisDisplacementPerMetre",
        "AxisFitRMS",
        "SectionsAxisFitRMS",
        "SectionsAxisAngle",
        "TransitionDx",
        "TransitionDy",
        "TransitionDz",
    },
    "wall": {
        "SegmentIndex",
        "WallIndex",
        "WallLabel",
        "PlaneFitRMS",
        "InlierCount",
        "PCSEPlaneFitRMS",
        "NormalDeviation",
        "SlopeDirection",
        "EdgeLengthDeviationBottom",
        "EdgeLengthDeviationTop",
        "EdgeLengthDeviationRelativeBottom",
        "EdgeLengthDeviationRelativeTop",
        "WallAxisOffsetBottom",
        "WallAxisOffsetTop",
        "WallAxisAngleBottom",
        "WallAxisAngleTop",
        "EdgeDepthDeviationBottomLeft",
        "EdgeDepthDeviationBottomRight",
        "EdgeDepthDeviationTopLeft",
        "EdgeDepthDeviationTopRight",
    },
}
CLASSES = {"tower": Report, "axis": AxisResult, "wall": WallResult, "transition": TransitionResult}


@pytest.mark.parametrize("level", LEVELS)
def test_the_spec_fields_are_declared(level):
    assert SPEC_FIELDS[level] <= {q.key for q in at(level)}


@pytest.mark.parametrize("level", LEVELS)
def test_result_fields_follow_the_table(level):
    names = [f.name for f in fields(CLASSES[level])]
    for q in at(level):
        assert q.key in names
        # every estimate has its sigma right after it (spec 19: "next to the key")
        if q.sigma:
            assert names[names.index(q.key) + 1] == q.sigma_key


@pytest.mark.parametrize("on", ["building", "axis", "wall"])
def test_the_spec_properties_are_written(on):
    names = [p.name for p in props(on)]
    assert SPEC_PROPS[on] <= set(names)
    assert len(names) == len(set(names))
    # the Uncertainty set has the same names and measures, for the quantities with a sigma
    main = {p.name: p.measure for p in props(on)}
    for p in sigma_props(on):
        assert main[p.name] == p.measure


def test_keys_are_unique_per_level_and_units_named():
    for level in LEVELS:
        keys = [q.key for q in at(level)]
        assert len(keys) == len(set(keys)), level
    for q in QUANTITIES:
        if q.kind == "float" and q.size == 1 and q.unit not in ("1", "fraction"):
            # units are in the field names (house style)
            assert q.key.endswith({"m": "_m", "deg": "_deg", "mm": "_mm", "mm/m": "_mm_per_m", "%": "_pct"}[q.unit]), (
                q.key
            )


def test_truth_has_exactly_the_table_truth_quantities(tower):
    _, tr = tower("hexagon")
    want = {lv: {q.key for q in at(lv) if q.truth} for lv in LEVELS}
    assert want["tower"] <= set(tr)
    for seg in tr["segments"]:
        assert set(seg["axis"]) == want["axis"]
        for w in seg["walls"]:
            assert set(w) == want["wall"]
    for t in tr["transitions"]:
        assert want["transition"] <= set(t)
