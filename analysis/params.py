"""Analysis parameters (spec section 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Sequence

from analysis.errors import ParameterError

MIN_SIDES, MAX_SIDES = 3, 64
TOWER_ID_MAX = 64  # it becomes part of every GlobalId key and an IFC identifier
TOWER_ID_GRID_M = 10.0  # the default tower_id rounds the base point to this grid (spec 16)


def default_tower_id(n_sides: int, base_xy) -> str:
    """"<N>-gon-E<x>-N<y>": the base point (x, y, CRS or input frame) rounded to 10 m (spec 16),
    so that two scans of one tower (TLS and ALS, two epochs) share it."""
    x, y = (int(round(float(c) / TOWER_ID_GRID_M) * TOWER_ID_GRID_M) for c in base_xy)
    return f"{n_sides}-gon-E{x}-N{y}"


@dataclass(frozen=True)
class Roi:
    """Region of interest in F0 (spec section 1): a vertical cylinder of ``radius`` (m) about
    ``center`` (x, y) and the heights [z_min, z_max]; every part optional. Points outside are
    dropped before anything else."""

    center: tuple[float, float] | None = None
    radius: float | None = None
    z_min: float | None = None
    z_max: float | None = None

    def __post_init__(self):
        vals = [*(self.center or ()), self.radius, self.z_min, self.z_max]
        if any(v is not None and not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))
               for v in vals):
            raise ParameterError(f"roi values must be finite numbers, got {self!r}.")
        if self.center is not None:
            if len(self.center) != 2:
                raise ParameterError(f"roi.center must be [x, y], got {list(self.center)!r}.")
            object.__setattr__(self, "center", tuple(float(c) for c in self.center))
        if (self.radius is None) != (self.center is None):
            raise ParameterError("roi needs both center and radius, or neither (heights alone are fine).")
        if self.radius is not None and not self.radius > 0:
            raise ParameterError(f"roi.radius must be positive (metres), got {self.radius!r}.")
        if self.z_min is not None and self.z_max is not None and not self.z_min < self.z_max:
            raise ParameterError(f"roi.z_min must be below roi.z_max, got {self.z_min} and {self.z_max}.")

    @classmethod
    def of(cls, value) -> "Roi | None":
        """A Roi from a dict ({"center": [x, y], "radius": r, "z_min": z, "z_max": z}) or None."""
        if value is None or isinstance(value, Roi):
            return value
        if not isinstance(value, dict) or set(value) - {"center", "radius", "z_min", "z_max"}:
            raise ParameterError(f"roi must be an object with center, radius, z_min, z_max (each optional), got {value!r}.")
        return cls(center=None if value.get("center") is None else tuple(value["center"]), radius=value.get("radius"),
                   z_min=value.get("z_min"), z_max=value.get("z_max"))

    def mask(self, points) -> "np.ndarray":
        import numpy as np

        keep = np.ones(len(points), dtype=bool)
        if self.center is not None:
            keep &= np.hypot(points[:, 0] - self.center[0], points[:, 1] - self.center[1]) <= self.radius
        if self.z_min is not None:
            keep &= points[:, 2] >= self.z_min
        if self.z_max is not None:
            keep &= points[:, 2] <= self.z_max
        return keep


@dataclass(frozen=True)
class AnalysisParams:
    """Inputs of an analysis; defaults are the spec's (section 1).

    ``segment_bounds`` None means ``auto``; otherwise the heights z_0 < ... < z_S (m, F0).
    ``reference_radius`` None means auto (Eq. 4, rounded up to 0.5 m);
    ``ransac_threshold`` None means auto (3x the robust noise, within [0.005, 0.10] m).
    """

    n_sides: int = 8
    segment_bounds: tuple[float, ...] | None = None
    reference_radius: float | None = None
    cardinal_shift: int = 0
    voxel_size: float = 0.01
    ransac_threshold: float | None = None
    section_spacing: float = 0.25
    section_thickness: float = 0.05
    seed: int = 0
    tower_id: str | None = None
    roi: Roi | None = None
    uncertainty: str = "on"

    def __post_init__(self):
        if not isinstance(self.n_sides, int) or isinstance(self.n_sides, bool) or not MIN_SIDES <= self.n_sides <= MAX_SIDES:
            raise ParameterError(f"n_sides must be an integer from {MIN_SIDES} to {MAX_SIDES}, got {self.n_sides!r}.")
        if self.segment_bounds is not None:
            b = tuple(float(z) for z in self.segment_bounds)
            if len(b) < 2:
                raise ParameterError("segment_bounds needs at least two heights (bottom and top of one segment), or 'auto'.")
            if any(b2 <= b1 for b1, b2 in zip(b, b[1:])):
                raise ParameterError(f"segment_bounds must increase strictly from bottom to top, got {list(b)}.")
            object.__setattr__(self, "segment_bounds", b)
        if self.reference_radius is not None and not self.reference_radius > 0:
            raise ParameterError(f"reference_radius must be positive (metres), got {self.reference_radius!r}.")
        if not isinstance(self.cardinal_shift, int) or not 0 <= self.cardinal_shift < self.n_sides:
            raise ParameterError(
                f"cardinal_shift must be an integer from 0 to n_sides-1 = {self.n_sides - 1}, got {self.cardinal_shift!r}."
            )
        if not 0 <= self.voxel_size <= 1.0:
            raise ParameterError(f"voxel_size must be between 0 (off) and 1 m, got {self.voxel_size!r}.")
        if self.ransac_threshold is not None and not 0.001 <= self.ransac_threshold <= 0.5:
            raise ParameterError(f"ransac_threshold must be between 0.001 and 0.5 m, got {self.ransac_threshold!r}.")
        if not 0.01 <= self.section_spacing <= 10:
            raise ParameterError(f"section_spacing must be between 0.01 and 10 m, got {self.section_spacing!r}.")
        if not 0.005 <= self.section_thickness <= 1:
            raise ParameterError(f"section_thickness must be between 0.005 and 1 m, got {self.section_thickness!r}.")

        object.__setattr__(self, "roi", Roi.of(self.roi))
        if self.uncertainty not in ("on", "off"):
            raise ParameterError(f"uncertainty must be 'on' or 'off', got {self.uncertainty!r}.")
        if self.tower_id is not None and not (
                isinstance(self.tower_id, str) and 1 <= len(self.tower_id) <= TOWER_ID_MAX
                and self.tower_id.isprintable() and self.tower_id.strip() == self.tower_id):
            raise ParameterError(f"tower_id must be 1-{TOWER_ID_MAX} printable characters without leading or trailing "
                                 f"spaces, got {self.tower_id!r}.")

    def with_(self, **kw) -> "AnalysisParams":
        return replace(self, **kw)


def parse_bounds(text: str | Sequence[float] | None) -> tuple[float, ...] | None:
    """``"auto"``/None -> None; ``"z0,z1,..."`` or a sequence -> tuple of floats."""
    if text is None:
        return None
    if isinstance(text, str):
        if text.strip().lower() == "auto":
            return None
        try:
            return tuple(float(t) for t in text.split(",") if t.strip())
        except ValueError as exc:
            raise ParameterError(f"segment_bounds must be 'auto' or comma-separated heights in metres, got {text!r}.") from exc
    return tuple(float(z) for z in text)
