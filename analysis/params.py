"""Analysis parameters (spec section 1): one table, and everything else derived from it.

:data:`ANALYSIS_PARAMETERS` declares each parameter of an analysis once: its name, kind,
default, range, unit and help. From it come :class:`AnalysisParams` (generated: the fields,
their order and their defaults), the one validation (:func:`check_all`, each parameter's
message in one place), the text form the command line reads (:meth:`Param.from_text`) and,
in the service, the API's request model, the CLI's options, the stored job's parameters and
the README's table (``service.params`` adds the export parameters to the same table). No
other module declares a parameter's default or range.

Values travel in two forms: the Python form (what :class:`AnalysisParams` holds: a tuple of
heights or None for ``auto``, a :class:`Roi` or None) and the JSON form (what the API takes
and the job store keeps: ``"auto"`` or a list, an object). :meth:`Param.check` takes either
and returns the Python form; :meth:`Param.to_json` turns it back.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, make_dataclass, replace
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from analysis.errors import ParameterError

MIN_SIDES, MAX_SIDES = 3, 64
TOWER_ID_MAX = 64  # it becomes part of every GlobalId key and an IFC identifier
TOWER_ID_GRID_M = 10.0  # the default tower_id rounds the base point to this grid (spec 16)
SEED_MAX = 2**31 - 1  # numpy's legacy seeding range, and what every JSON client can send exactly
# No tower's prism is wider than this (m): a larger radius is a unit or frame mistake.
MAX_REFERENCE_RADIUS_M = 1000.0
KINDS = ("int", "number", "text", "choice", "heights", "xy", "object")


class InvalidParameter(ParameterError):
    """A parameter value outside its declaration; ``field`` names it (``roi.radius`` for a
    member), the message says what is accepted."""

    code = "invalid_parameter"

    def __init__(self, field: str, message: str):
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class Param:
    """One parameter: everything the model, the CLI, the API schema and the README say of it.

    ``kind``: "int", "number" (finite float), "text", "choice", "heights" (``auto`` or z0 < z1
    < ...), "xy" (two numbers) or "object" (its ``members``). ``low``/``high`` bound numbers
    (``low_open``: the bound itself is refused); ``nullable``: None (JSON null) is accepted
    and means ``none_means``; ``pattern`` (a full match) and ``rule`` (the same in words) for
    text; ``more(value, earlier)`` a rule beyond the type and range (it may see the
    parameters declared before this one), returning the normal value or raising ValueError
    with the words of the rule. ``group``: "analysis" or "export"."""

    name: str
    kind: str
    default: Any
    help: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    nullable: bool = False
    none_means: str = ""
    choices: tuple = ()
    pattern: str | None = None
    max_length: int | None = None
    rule: str = ""
    members: tuple["Param", ...] = ()
    more: Callable[[Any, Mapping[str, Any]], Any] | None = None
    group: str = "analysis"

    def __post_init__(self):
        assert self.kind in KINDS, self.kind

    # --- words ---------------------------------------------------------------------------
    @property
    def flag(self) -> str:
        """The command-line option (``roi.z_min`` -> ``--roi-z-min``)."""
        return "--" + self.name.replace(".", "-").replace("_", "-")

    def range_words(self) -> str:
        """What the parameter accepts, in words (the README's range column, and every message)."""
        unit = f" ({self.unit})" if self.unit else ""
        if self.kind in ("int", "number"):
            lo, hi = _num(self.low), _num(self.high)
            what = "an integer" if self.kind == "int" else "a number"
            if self.low is not None and self.high is not None:
                words = f"{what} above {lo} and at most {hi}" if self.low_open else f"{what} from {lo} to {hi}"
            elif self.low is not None:
                words = f"{what} above {lo}" if self.low_open else f"{what} of at least {lo}"
            else:
                words = what
            words += unit
        elif self.kind == "choice":
            words = "one of " + ", ".join(f"'{c}'" for c in self.choices)
        elif self.kind == "heights":
            words = ("'auto' or at least two heights (m, the cloud's frame) that increase strictly from bottom to top "
                     "(comma-separated on the command line)")
        elif self.kind == "xy":
            words = f"[x, y], two numbers{unit} (x,y on the command line)"
        elif self.kind == "object":
            words = "an object with " + ", ".join(m.name.split(".")[-1] for m in self.members) + " (each optional)"
        else:
            words = self.rule
        return words + (f", or null ({self.none_means})" if self.nullable and self.kind != "heights" else "")

    def error(self, value) -> InvalidParameter:
        """The one message of this parameter."""
        return InvalidParameter(self.name, f"{self.name} must be {self.range_words()}, got {_shown(value)}.")

    # --- values --------------------------------------------------------------------------
    def check(self, value, earlier: Mapping[str, Any] | None = None):
        """``value`` (JSON or Python form) validated, in the Python form; InvalidParameter
        otherwise. ``earlier``: the checked values of the parameters declared before."""
        if value is None:
            if self.nullable:
                return None
            raise self.error(value)
        out = _CHECKS[self.kind](self, value)
        if self.more is not None:
            try:
                out = self.more(out, earlier or {})
            except ValueError as exc:
                raise InvalidParameter(self.name, f"{self.name} {exc}, got {_shown(value)}.") from exc
        return out

    def to_json(self, value):
        """The JSON form of a checked value (``auto`` for no heights, lists for tuples)."""
        if self.kind == "heights":
            return "auto" if value is None else list(value)
        if self.kind == "xy":
            return None if value is None else list(value)
        if self.kind == "object":
            return None if value is None else {m.name.split(".")[-1]: m.to_json(getattr(value, m.name.split(".")[-1]))
                                               for m in self.members}
        return value

    def from_text(self, text: str):
        """The value of a command-line option's text (then :meth:`check`-ed like any value)."""
        t = text.strip()
        if self.nullable and self.none_means.startswith("auto") and t.lower() == "auto":
            return None
        try:
            if self.kind == "int":
                return int(t)
            if self.kind == "number":
                return float(t)
            if self.kind == "heights":
                return None if t.lower() == "auto" else [float(z) for z in t.split(",") if z.strip()]
            if self.kind == "xy":
                return [float(c) for c in t.split(",")]
        except ValueError:
            raise self.error(text) from None
        return text


def _num(v) -> str:
    if v is None:
        return ""
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def _shown(value) -> str:
    text = repr(list(value) if isinstance(value, tuple) else value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_number(v) -> bool:
    """A finite int or float (numpy's too), not a bool."""
    return (isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))
            and math.isfinite(v))


def _in_range(p: Param, v: float) -> bool:
    if p.low is not None and (v <= p.low if p.low_open else v < p.low):
        return False
    return p.high is None or v <= p.high


def _check_int(p: Param, v):
    if not (_is_number(v) and isinstance(v, (int, np.integer))) or not _in_range(p, v):
        raise p.error(v)
    return int(v)


def _check_number(p: Param, v):
    if not _is_number(v) or not _in_range(p, float(v)):
        raise p.error(v)
    return float(v)


def _check_text(p: Param, v):
    if not isinstance(v, str) or (p.max_length is not None and len(v) > p.max_length) or (
            p.pattern is not None and not re.fullmatch(p.pattern, v)):
        raise p.error(v)
    return v


def _check_choice(p: Param, v):
    if not isinstance(v, str) or v not in p.choices:
        raise p.error(v)
    return v


def _check_heights(p: Param, v):
    if isinstance(v, str) and v == "auto":
        return None
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if not isinstance(v, (list, tuple)) or len(v) < 2 or not all(_is_number(z) for z in v) or any(
            b <= a for a, b in zip(v, v[1:])):
        raise p.error(v)
    return tuple(float(z) for z in v)


def _check_xy(p: Param, v):
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_is_number(c) for c in v):
        raise p.error(v)
    return tuple(float(c) for c in v)


def _check_object(p: Param, v):
    if isinstance(v, Roi):
        return v
    names = [m.name.split(".")[-1] for m in p.members]
    if not isinstance(v, Mapping) or set(v) - set(names):
        raise p.error(v)
    return Roi(**{k: v.get(k) for k in names})


_CHECKS = {"int": _check_int, "number": _check_number, "text": _check_text, "choice": _check_choice,
           "heights": _check_heights, "xy": _check_xy, "object": _check_object}


# --- the region of interest ----------------------------------------------------------------
def _roi_members() -> tuple[Param, ...]:
    return (
        Param("roi.center", "xy", None, "centre (x, y) of the region's vertical cylinder, in F0", unit="m",
              nullable=True, none_means="no cylinder"),
        Param("roi.radius", "number", None, "radius of the cylinder (needs center)", unit="m", low=0, low_open=True,
              nullable=True, none_means="no cylinder"),
        Param("roi.z_min", "number", None, "lowest height kept, in F0", unit="m", nullable=True, none_means="no floor"),
        Param("roi.z_max", "number", None, "highest height kept, in F0", unit="m", nullable=True, none_means="no ceiling"),
    )


ROI_MEMBERS = _roi_members()


@dataclass(frozen=True)
class Roi:
    """Region of interest in F0 (spec section 1): a vertical cylinder of ``radius`` (m) about
    ``center`` (x, y) and the heights [z_min, z_max]; every part optional. Points outside are
    dropped before anything else. The members are declared in :data:`ROI_MEMBERS`."""

    center: tuple[float, float] | None = None
    radius: float | None = None
    z_min: float | None = None
    z_max: float | None = None

    def __post_init__(self):
        for m in ROI_MEMBERS:
            key = m.name.split(".")[-1]
            object.__setattr__(self, key, m.check(getattr(self, key)))
        if (self.radius is None) != (self.center is None):
            raise InvalidParameter("roi.radius", "roi needs both center and radius, or neither (heights alone are fine).")
        if self.z_min is not None and self.z_max is not None and not self.z_min < self.z_max:
            raise InvalidParameter("roi.z_max", f"roi.z_min must be below roi.z_max, got {self.z_min} and {self.z_max}.")

    @classmethod
    def of(cls, value) -> "Roi | None":
        """A Roi from its JSON form ({"center": [x, y], "radius": r, "z_min": z, "z_max": z}) or None."""
        return _BY_NAME["roi"].check(value)

    def mask(self, points: np.ndarray) -> np.ndarray:
        """(M,) bool: the points (M, 3) F0 inside the region."""
        keep = np.ones(len(points), dtype=bool)
        if self.center is not None:
            keep &= np.hypot(points[:, 0] - self.center[0], points[:, 1] - self.center[1]) <= self.radius
        if self.z_min is not None:
            keep &= points[:, 2] >= self.z_min
        if self.z_max is not None:
            keep &= points[:, 2] <= self.z_max
        return keep


# --- the table -----------------------------------------------------------------------------
def _below_n_sides(shift: int, earlier: Mapping[str, Any]) -> int:
    n = earlier.get("n_sides", _BY_NAME["n_sides"].default)
    if shift >= n:
        raise ValueError(f"must be below n_sides ({n})")
    return shift


def _tower_id_rule(text: str, _earlier) -> str:
    if not text.isprintable() or text.strip() != text:
        raise ValueError("must be printable, without leading or trailing spaces")
    return text


ANALYSIS_PARAMETERS: tuple[Param, ...] = (
    Param("n_sides", "int", 8, "sides N of the regular polygon", low=MIN_SIDES, high=MAX_SIDES),
    Param("segment_bounds", "heights", None, "heights z0 < z1 < ... < zS splitting the cloud into S segments, or "
          "'auto' (found from the walls' steps and changes of inclination)", unit="m", nullable=True, none_means="auto"),
    Param("reference_radius", "number", None, "circumradius r of the reference prism (Eq. 4); auto: from the "
          "segment-1 polygon at P'_min, rounded up to 0.5 m", unit="m", low=0, low_open=True,
          high=MAX_REFERENCE_RADIUS_M, nullable=True, none_means="auto"),
    Param("cardinal_shift", "int", 0, "cardinal shift c (Eq. 17): the wall whose normal points east; below n_sides",
          low=0, high=MAX_SIDES - 1, more=_below_n_sides),
    Param("voxel_size", "number", 0.01, "voxel subsampling cell, 0 = off", unit="m", low=0, high=1),
    Param("ransac_threshold", "number", None, "wall inlier distance; auto: 3x the robust noise, within "
          "[0.005, 0.10] m", unit="m", low=0.001, high=0.5, nullable=True, none_means="auto"),
    Param("section_spacing", "number", 0.25, "vertical spacing of the axis sections (at least 10 per segment)", unit="m",
          low=0.01, high=10),
    Param("section_thickness", "number", 0.05, "slab thickness of the cross-section axis method", unit="m",
          low=0.005, high=1),
    Param("seed", "int", 0, "seed of every random step (RANSAC)", low=0, high=SEED_MAX),
    Param("tower_id", "text", None, "identity of the tower across analyses (stable IFC GlobalIds, spec 16); "
          "default '<N>-gon-E<x>-N<y>', the base point rounded to 10 m",
          max_length=TOWER_ID_MAX, pattern=r"\S(.{0,%d}\S)?" % (TOWER_ID_MAX - 2), nullable=True,
          rule=f"1-{TOWER_ID_MAX} printable characters without leading or trailing spaces",
          none_means="derived from N and position", more=_tower_id_rule),
    Param("roi", "object", None, "region of interest in F0; points outside are dropped first", members=ROI_MEMBERS,
          nullable=True, none_means="the whole cloud"),
    Param("uncertainty", "choice", "on", "compute the standard uncertainties (spec 19)", choices=("on", "off")),
)
_BY_NAME: dict[str, Param] = {p.name: p for p in ANALYSIS_PARAMETERS}


def check_all(table: Sequence[Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter of ``table`` checked, in declaration order, defaults filled in: the
    Python form. Unknown names are refused. Raises InvalidParameter (the first bad field)."""
    known = {p.name for p in table}
    for name in values:
        if name not in known:
            raise InvalidParameter(str(name), f"{_shown(name)[1:-1] if isinstance(name, str) else _shown(name)} is not "
                                              f"a parameter; the parameters are {', '.join(p.name for p in table)}.")
    out: dict[str, Any] = {}
    for p in table:
        out[p.name] = p.check(values.get(p.name, p.default), out)
    return out


def _post_init(self) -> None:
    for name, value in check_all(ANALYSIS_PARAMETERS, {f.name: getattr(self, f.name) for f in fields(self)}).items():
        object.__setattr__(self, name, value)


def _with(self, **kw) -> "AnalysisParams":
    return replace(self, **kw)


def _to_json(self) -> dict[str, Any]:
    """The JSON form of every parameter (what the API takes and the job store keeps)."""
    return {p.name: p.to_json(getattr(self, p.name)) for p in ANALYSIS_PARAMETERS}


# Inputs of an analysis, one field per row of ANALYSIS_PARAMETERS (in its order, with its
# default); constructing one validates every field.
AnalysisParams = make_dataclass(
    "AnalysisParams", [(p.name, Any, field(default=p.default)) for p in ANALYSIS_PARAMETERS], frozen=True,
    namespace={"__post_init__": _post_init, "with_": _with, "to_json": _to_json,
               "__doc__": "Inputs of an analysis (spec section 1); fields, defaults and ranges: ANALYSIS_PARAMETERS. "
                          "segment_bounds None means auto; reference_radius and ransac_threshold None mean auto."})
AnalysisParams.__module__ = __name__


def default_tower_id(n_sides: int, base_xy) -> str:
    """"<N>-gon-E<x>-N<y>": the base point (x, y, CRS or input frame) rounded to 10 m (spec 16),
    so that two scans of one tower (TLS and ALS, two epochs) share it."""
    x, y = (int(round(float(c) / TOWER_ID_GRID_M) * TOWER_ID_GRID_M) for c in base_xy)
    return f"{n_sides}-gon-E{x}-N{y}"


def parse_bounds(text: str | Sequence[float] | None) -> tuple[float, ...] | None:
    """``"auto"``/None -> None; ``"z0,z1,..."`` or a sequence -> the checked heights."""
    p = _BY_NAME["segment_bounds"]
    return p.check(p.from_text(text) if isinstance(text, str) else text)


__all__ = ["ANALYSIS_PARAMETERS", "AnalysisParams", "InvalidParameter", "Param", "Roi", "check_all",
           "default_tower_id", "parse_bounds"]
