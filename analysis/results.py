"""Typed results of an analysis; ``report.json`` (spec section 18) is their serialisation.

Field names are the spec's; units are in the names. Extra fields are documented here and
welcome by the spec. Coordinates (points, planes) are in F0, the input's own frame.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass(frozen=True)
class AxisResult:
    bottom: list[float]
    top: list[float]
    direction: list[float]
    hz_deg: float | None
    dv_deg: float
    dl_mm_per_m: float
    rms_m: float
    sections_rms_m: float | None
    sections_angle_deg: float | None
    sections_used: int = 0
    sections_skipped: int = 0


@dataclass(frozen=True)
class WallResult:
    eta: int
    label: str
    plane: list[float]
    rms_m: float
    inliers: int
    rms_pcse_m: float
    dn_deg: float
    ds_deg: float | None
    dl_bot_m: float
    dl_top_m: float
    dl_bot_pct: float
    dl_top_pct: float
    dm_bot_m: float
    dm_top_m: float
    delta_bot_deg: float
    delta_top_deg: float
    dz_bot_left_m: float
    dz_bot_right_m: float
    dz_top_left_m: float
    dz_top_right_m: float
    pcse_inliers: int = 0
    points: int = 0


@dataclass(frozen=True)
class EdgeResult:
    """Edge (left, right) = walls (eta, eta+1): its point at the segment bottom and direction."""

    walls: list[int]
    point: list[float]
    direction: list[float]


@dataclass(frozen=True)
class SegmentResult:
    index: int
    z_bottom_m: float
    z_top_m: float
    axis: AxisResult
    walls: list[WallResult]
    edges: list[EdgeResult] = field(default_factory=list)
    h_bottom_m: float = 0.0
    h_top_m: float = 0.0
    reference_line: list[float] = field(default_factory=list)
    points: int = 0


@dataclass(frozen=True)
class TransitionResult:
    lower: int
    upper: int
    t_mm: list[float]
    plane: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class Report:
    n_sides: int
    reference_radius_m: float
    side_length_m: float
    apothem_m: float
    cardinal_angle_deg: float
    cardinal_shift: int
    point_count: int
    segments: list[SegmentResult]
    transitions: list[TransitionResult]
    segmentation: dict[str, Any] = field(default_factory=dict)
    preprocessing: dict[str, Any] = field(default_factory=dict)
    input: dict[str, Any] = field(default_factory=dict)
    parameters: dict[str, Any] = field(default_factory=dict)
    software: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return _clean(asdict(self))

    def to_json(self) -> str:
        """Deterministic JSON text (key order fixed, floats as repr, no timestamps)."""
        return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"

    @classmethod
    def from_dict(cls, data: dict) -> "Report":
        segs = []
        for s in data["segments"]:
            segs.append(SegmentResult(
                **{k: v for k, v in s.items() if k not in ("axis", "walls", "edges")},
                axis=AxisResult(**s["axis"]),
                walls=[WallResult(**w) for w in s["walls"]],
                edges=[EdgeResult(**e) for e in s.get("edges", [])],
            ))
        return cls(**{**{k: v for k, v in data.items() if k not in ("segments", "transitions")},
                      "segments": segs, "transitions": [TransitionResult(**t) for t in data["transitions"]]})


def _clean(obj):
    """numpy scalars/arrays to plain Python; non-finite floats to None (JSON null)."""
    import numpy as np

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
