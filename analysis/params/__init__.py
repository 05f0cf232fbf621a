"""Analysis parameters (spec section 1): one table, and everything else derived from it.

:data:`ANALYSIS_PARAMETERS` declares each parameter of an analysis once: its name, kind,
default, range, unit and help. From it come :class:`AnalysisParams` (generated: the fields,
their order and their defaults), the one validation (:func:`check_all`, each parameter's
message in one place), the text form the command line reads (:meth:`Param.from_text`) and,
in the service, the API's request model, the CLI's options, the stored job's parameters and
the documentation's table (``service.params`` adds the export parameters to the same table). No
other module declares a parameter's default or range.

Values travel in two forms: the Python form (what :class:`AnalysisParams` holds: a tuple of
heights or None for ``auto``, a :class:`Roi` or None) and the JSON form (what the API takes
and the job store keeps: ``"auto"`` or a list, an object). :meth:`Param.check` takes either
and returns the Python form; :meth:`Param.to_json` turns it back.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Mapping, Sequence

from analysis.params.param import InvalidParameter, Param, check_all, table_class
from analysis.params.roi import ROI, ROI_MEMBERS, Roi

MIN_SIDES, MAX_SIDES = 3, 64
TOWER_ID_MAX = 64  # it becomes part of every GlobalId key and an IFC identifier
TOWER_ID_GRID_M = 10.0  # the default tower_id rounds the base point to this grid (spec 16)
SEED_MAX = 2**31 - 1  # numpy's legacy seeding range, and what every JSON client can send exactly
# No tower's prism is wider than this (m): a larger radius is a unit or frame mistake.
MAX_REFERENCE_RADIUS_M = 1000.0


# --- the table -----------------------------------------------------------------------------
def _below_n_sides(shift: int, earlier: Mapping[str, Any]) -> int:
    n = earlier.get("n_sides", _BY_NAME["n_sides"].default)
    if shift >= n:
        raise ValueError(f"must be below n_sides ({n})")
    return shift


# characters a tower_id may not hold: path separators (the id is a URL path segment,
# /v1/towers/{tower_id}/history, and a slash there never reaches the route) and the invisible
# ones that make two ids look the same (zero-width spaces and joiners, the BOM, bidi controls)
TOWER_ID_FORBIDDEN = (
    frozenset("/\\")
    | frozenset("\u200b\u200c\u200d\u2060\ufeff\u00ad\u200e\u200f")
    | frozenset(chr(c) for c in range(0x202A, 0x202F))
    | frozenset(chr(c) for c in range(0x2066, 0x206A))
)


def _tower_id_rule(text: str, _earlier) -> str:
    if not text.isprintable() or text.strip() != text:
        raise ValueError("must be printable, without leading or trailing spaces")
    bad = sorted({c for c in text if c in TOWER_ID_FORBIDDEN})
    if bad:
        names = ", ".join(f"U+{ord(c):04X}" + (f" {c!r}" if c in "/\\" else "") for c in bad)
        raise ValueError(f"must not hold {names}: a tower_id is a URL path segment and must read as it looks")
    return text


ANALYSIS_PARAMETERS: tuple[Param, ...] = (
    Param("n_sides", "int", 8, "sides N of the regular polygon", low=MIN_SIDES, high=MAX_SIDES),
    Param(
        "segment_bounds",
        "heights",
        None,
        "heights z0 < z1 < ... < zS splitting the cloud into S segments, or "
        "'auto' (found from the walls' steps and changes of inclination)",
        unit="m",
        nullable=True,
        none_means="auto",
    ),
    Param(
        "reference_radius",
        "number",
        None,
        "circumradius r of the reference prism (Eq. 4); auto: from the "
        "segment-1 polygon at P'_min, rounded up to 0.5 m",
        unit="m",
        low=0,
        low_open=True,
        high=MAX_REFERENCE_RADIUS_M,
        nullable=True,
        none_means="auto",
    ),
    Param(
        "cardinal_shift",
        "int",
        0,
        "cardinal shift c (Eq. 17): the wall whose normal points east; below n_sides",
        low=0,
        high=MAX_SIDES - 1,
        more=_below_n_sides,
    ),
    Param("voxel_size", "number", 0.01, "voxel subsampling cell, 0 = off", unit="m", low=0, high=1),
    Param(
        "ransac_threshold",
        "number",
        None,
        "wall inlier distance; auto: 3x the robust noise, within [0.005, 0.10] m",
        unit="m",
        low=0.001,
        high=0.5,
        nullable=True,
        none_means="auto",
    ),
    Param(
        "section_spacing",
        "number",
        0.25,
        "vertical spacing of the axis sections (at least 10 per segment)",
        unit="m",
        low=0.01,
        high=10,
    ),
    Param(
        "section_thickness",
        "number",
        0.05,
        "slab thickness of the cross-section axis method",
        unit="m",
        low=0.005,
        high=1,
    ),
    Param("seed", "int", 0, "seed of every random step (RANSAC)", low=0, high=SEED_MAX),
    Param(
        "tower_id",
        "text",
        None,
        "identity of the tower across analyses (stable IFC GlobalIds, spec 16); "
        "default '<N>-gon-E<x>-N<y>', the base point rounded to 10 m",
        max_length=TOWER_ID_MAX,
        pattern=r"\S(.{0,%d}\S)?" % (TOWER_ID_MAX - 2),
        nullable=True,
        rule=f"1-{TOWER_ID_MAX} printable characters without leading or trailing spaces, slashes or invisible ones",
        none_means="derived from N and position",
        more=_tower_id_rule,
    ),
    ROI,
    Param("uncertainty", "choice", "on", "compute the standard uncertainties (spec 19)", choices=("on", "off")),
)
_BY_NAME: dict[str, Param] = {p.name: p for p in ANALYSIS_PARAMETERS}


def _with(self, **kw) -> "AnalysisParams":
    return replace(self, **kw)


def _to_json(self) -> dict[str, Any]:
    """The JSON form of every parameter (what the API takes and the job store keeps)."""
    return {p.name: p.to_json(getattr(self, p.name)) for p in ANALYSIS_PARAMETERS}


# Inputs of an analysis, one field per row of ANALYSIS_PARAMETERS (in its order, with its
# default); constructing one validates every field.
AnalysisParams = table_class(
    "AnalysisParams",
    ANALYSIS_PARAMETERS,
    __name__,
    "Inputs of an analysis (spec section 1); fields, defaults and ranges: ANALYSIS_PARAMETERS. segment_bounds None "
    "means auto; reference_radius and ransac_threshold None mean auto.",
    with_=_with,
    to_json=_to_json,
)


def default_tower_id(n_sides: int, base_xy) -> str:
    """ "<N>-gon-E<x>-N<y>": the base point (x, y, CRS or input frame) rounded to 10 m (spec 16),
    so that two scans of one tower (TLS and ALS, two epochs) share it."""
    x, y = (int(round(float(c) / TOWER_ID_GRID_M) * TOWER_ID_GRID_M) for c in base_xy)
    return f"{n_sides}-gon-E{x}-N{y}"


def parse_bounds(text: str | Sequence[float] | None) -> tuple[float, ...] | None:
    """``"auto"``/None -> None; ``"z0,z1,..."`` or a sequence -> the checked heights."""
    p = _BY_NAME["segment_bounds"]
    return p.check(p.from_text(text) if isinstance(text, str) else text)


__all__ = [
    "ANALYSIS_PARAMETERS",
    "AnalysisParams",
    "InvalidParameter",
    "Param",
    "ROI_MEMBERS",
    "Roi",
    "check_all",
    "default_tower_id",
    "parse_bounds",
]
