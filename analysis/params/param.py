"""One parameter of the table: :class:`Param`, everything the model, the CLI, the API schema
and the documentation say of it, with the one check of each kind of value, and the error
that names the field (:class:`InvalidParameter`)."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields, make_dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from analysis.errors import ParameterError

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
    make: type | None = None  # an object's class (its members are the class's keyword arguments)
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
            words = (
                "'auto' or at least two heights (m, the cloud's frame) that increase strictly from bottom to top "
                "(comma-separated on the command line)"
            )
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
            return (
                None
                if value is None
                else {m.name.split(".")[-1]: m.to_json(getattr(value, m.name.split(".")[-1])) for m in self.members}
            )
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
    return (
        isinstance(v, (int, float, np.integer, np.floating))
        and not isinstance(v, (bool, np.bool_))
        and math.isfinite(v)
    )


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
    if (
        not isinstance(v, str)
        or (p.max_length is not None and len(v) > p.max_length)
        or (p.pattern is not None and not re.fullmatch(p.pattern, v))
    ):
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
    if (
        not isinstance(v, (list, tuple))
        or len(v) < 2
        or not all(_is_number(z) for z in v)
        or any(b <= a for a, b in zip(v, v[1:]))
    ):
        raise p.error(v)
    return tuple(float(z) for z in v)


def _check_xy(p: Param, v):
    if not isinstance(v, (list, tuple)) or len(v) != 2 or not all(_is_number(c) for c in v):
        raise p.error(v)
    return tuple(float(c) for c in v)


def _check_object(p: Param, v):
    if isinstance(v, p.make):
        return v
    names = [m.name.split(".")[-1] for m in p.members]
    if not isinstance(v, Mapping) or set(v) - set(names):
        raise p.error(v)
    return p.make(**{k: v.get(k) for k in names})


_CHECKS = {
    "int": _check_int,
    "number": _check_number,
    "text": _check_text,
    "choice": _check_choice,
    "heights": _check_heights,
    "xy": _check_xy,
    "object": _check_object,
}


def check_all(table: Sequence[Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """Every parameter of ``table`` checked, in declaration order, defaults filled in: the
    Python form. Unknown names are refused. Raises InvalidParameter (the first bad field)."""
    known = {p.name for p in table}
    for name in values:
        if name not in known:
            raise InvalidParameter(
                str(name),
                f"{_shown(name)[1:-1] if isinstance(name, str) else _shown(name)} is not "
                f"a parameter; the parameters are {', '.join(p.name for p in table)}.",
            )
    out: dict[str, Any] = {}
    for p in table:
        out[p.name] = p.check(values.get(p.name, p.default), out)
    return out


def table_class(name: str, table: Sequence[Param], module: str, doc: str, **methods) -> type:
    """A frozen dataclass with one field per row of ``table`` (in its order, with its default);
    constructing one checks every field by its row (:func:`check_all`). ``methods`` join the
    class (``with_``, ``to_json``, ...)."""

    def post_init(self) -> None:
        for key, value in check_all(table, {f.name: getattr(self, f.name) for f in fields(self)}).items():
            object.__setattr__(self, key, value)

    cls = make_dataclass(
        name,
        [(p.name, Any, field(default=p.default)) for p in table],
        frozen=True,
        namespace={"__post_init__": post_init, "__doc__": doc, **methods},
    )
    cls.__module__ = module
    return cls
