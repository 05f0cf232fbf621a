"""The region of interest (spec 1): a vertical cylinder and a height range in F0, each part
optional; its members are parameters of their own (``roi.center``, ...)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.params.param import InvalidParameter, Param


# --- the region of interest ----------------------------------------------------------------
def _roi_members() -> tuple[Param, ...]:
    return (
        Param(
            "roi.center",
            "xy",
            None,
            "centre (x, y) of the region's vertical cylinder, in F0",
            unit="m",
            nullable=True,
            none_means="no cylinder",
        ),
        Param(
            "roi.radius",
            "number",
            None,
            "radius of the cylinder (needs center)",
            unit="m",
            low=0,
            low_open=True,
            nullable=True,
            none_means="no cylinder",
        ),
        Param("roi.z_min", "number", None, "lowest height kept, in F0", unit="m", nullable=True, none_means="no floor"),
        Param(
            "roi.z_max", "number", None, "highest height kept, in F0", unit="m", nullable=True, none_means="no ceiling"
        ),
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
            raise InvalidParameter(
                "roi.radius", "roi needs both center and radius, or neither (heights alone are fine)."
            )
        if self.z_min is not None and self.z_max is not None and not self.z_min < self.z_max:
            raise InvalidParameter(
                "roi.z_max", f"roi.z_min must be below roi.z_max, got {self.z_min} and {self.z_max}."
            )

    @classmethod
    def of(cls, value) -> "Roi | None":
        """A Roi from its JSON form ({"center": [x, y], "radius": r, "z_min": z, "z_max": z}) or None."""
        return ROI.check(value)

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


ROI = Param(
    "roi",
    "object",
    None,
    "region of interest in F0; points outside are dropped first",
    members=ROI_MEMBERS,
    make=Roi,
    nullable=True,
    none_means="the whole cloud",
)
