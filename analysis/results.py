"""Typed results of an analysis; ``report.json`` (spec section 18) is their serialisation.

The quantity fields of every result class are generated from the one table
:data:`analysis.quantities.QUANTITIES` (each estimate followed by its ``<key>_sigma``), so the
report, the truth, the comparison and the exporters cannot drift apart. Field names are the
spec's, units are in the names; extra fields are documented here and welcome by the spec.
Coordinates (points, planes) are in F0, the input's own frame.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, make_dataclass
from typing import Any

import numpy as np

from analysis.quantities import at

_TYPES = {"float": float, "int": int, "str": str}


def _quantity_fields(level: str) -> list[tuple]:
    """(name, type, field) of every quantity of ``level`` and of its sigma, in table order."""
    out = []
    for q in at(level):
        base = _TYPES[q.kind]
        typ = list[base] if q.size > 1 else (base | None if q.nullable else base)
        out.append((q.key, typ, field()))
        if q.sigma:
            out.append((q.sigma_key, (list[float] if q.size > 1 else float) | None, field(default=None)))
    return out


def _result_class(name: str, level: str, doc: str, before=(), after=()):
    """A frozen, keyword-only dataclass: ``before`` fields, the level's quantities, ``after``."""
    cls = make_dataclass(
        name, [*before, *_quantity_fields(level), *after], frozen=True, kw_only=True, namespace={"__module__": __name__}
    )
    cls.__doc__ = doc
    return cls


AxisResult = _result_class(
    "AxisResult",
    "axis",
    "Axial factor of one segment (spec sections 5, 7, 12): the table's axis quantities and sigmas.",
)

WallResult = _result_class(
    "WallResult",
    "wall",
    "One wall panel (spec sections 3, 13, 14, 20): the table's wall quantities and sigmas. Extras: "
    "``plane_point`` its inliers' centroid (F0) and ``plane_cov`` the covariance (3, 3) of its plane's "
    "(tilt along, tilt up (rad), offset (m)) there, the axes of analysis.core.geometry.plane_basis; "
    "null for a wall without inliers of its own.",
    after=[("plane_point", list[float] | None, field(default=None)), ("plane_cov", list | None, field(default=None))],
)


@dataclass(frozen=True)
class EdgeResult:
    """Edge (left, right) = walls (eta, eta+1): its point at the segment bottom and direction (F0)."""

    walls: list[int]
    point: list[float]
    direction: list[float]


@dataclass(frozen=True)
class SegmentResult:
    """One segment. Extras: ``edges``; ``h_bottom_m``/``h_top_m`` its heights H_i, H_{i+1} in the
    verticalized frame; ``reference_line`` (d0, d1) of spec section 14; ``points`` it holds."""

    index: int
    z_bottom_m: float
    z_top_m: float
    axis: Any
    walls: list
    edges: list[EdgeResult] = field(default_factory=list)
    h_bottom_m: float = 0.0
    h_top_m: float = 0.0
    reference_line: list[float] = field(default_factory=list)
    points: int = 0


TransitionResult = _result_class(
    "TransitionResult",
    "transition",
    "Transition between segments ``lower`` and ``lower + 1`` (spec 6, 7, 12).",
    before=[("lower", int, field()), ("upper", int, field())],
    after=[("plane", list[float], field(default_factory=list))],
)


@dataclass(frozen=True)
class AnalysisWarning:
    """Something the user should know about a result (spec section 20): a dropped
    stray plane, an imputed wall, a partial wall, a transition read from one side only.
    ``segment`` (1-based) and ``wall`` (eta) say where, or are None."""

    code: str
    message: str
    segment: int | None = None
    wall: int | None = None


Report = _result_class(
    "Report",
    "tower",
    "The whole analysis (spec section 18): the table's tower quantities, then segments, transitions, "
    "warnings and the documented extras (segmentation, preprocessing, input, parameters, software).",
    after=[
        ("segments", list, field()),
        ("transitions", list, field()),
        ("warnings", list, field(default_factory=list)),
        ("uncertainty_method", str | None, field(default=None)),
        ("segmentation", dict, field(default_factory=dict)),
        ("preprocessing", dict, field(default_factory=dict)),
        ("input", dict, field(default_factory=dict)),
        ("parameters", dict, field(default_factory=dict)),
        ("software", dict, field(default_factory=dict)),
    ],
)


def _to_dict(self) -> dict:
    return _clean(asdict(self))


def _to_json(self) -> str:
    """Deterministic JSON text (key order fixed, floats as repr, no timestamps)."""
    return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"


def _known(cls, data: dict) -> dict:
    names = {f.name for f in fields(cls)}
    return {k: v for k, v in data.items() if k in names}


def _from_dict(cls, data: dict):
    """The typed report of a report dict (report.json)."""
    segs = [
        SegmentResult(
            **{
                **_known(SegmentResult, s),
                "axis": AxisResult(**_known(AxisResult, s["axis"])),
                "walls": [WallResult(**_known(WallResult, w)) for w in s["walls"]],
                "edges": [EdgeResult(**e) for e in s.get("edges", [])],
            }
        )
        for s in data["segments"]
    ]
    return cls(
        **{
            **_known(cls, data),
            "segments": segs,
            "transitions": [TransitionResult(**_known(TransitionResult, t)) for t in data["transitions"]],
            "warnings": [AnalysisWarning(**w) for w in data.get("warnings", [])],
        }
    )


Report.to_dict = _to_dict
Report.to_json = _to_json
Report.from_dict = classmethod(_from_dict)


def _clean(obj):
    """numpy scalars/arrays to plain Python; non-finite floats to None (JSON null)."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
