from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from analysis.errors import EmptyCloudError


@dataclass(frozen=True)
class CloudMetadata:
    """What a reader learnt about the file besides the points.

    ``point_count`` is the number of points the file holds (finite or not);
    ``dropped_nonfinite`` how many of them had a NaN or infinite coordinate.
    ``crs`` is ``"EPSG:NNNN"`` when the file names one, else the WKT or None;
    ``horizontal_unit`` is "metre", "foot", "US survey foot", "degree" or None (unknown).
    """

    source_format: str
    point_count: int
    dropped_nonfinite: int = 0
    dropped_invalid: int = 0
    crs: str | None = None
    crs_wkt: str | None = None
    horizontal_unit: str | None = None
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "source_format": self.source_format,
            "point_count": self.point_count,
            "dropped_nonfinite": self.dropped_nonfinite,
            "dropped_invalid": self.dropped_invalid,
            "crs": self.crs,
            "horizontal_unit": self.horizontal_unit,
            **({"extra": self.extra} if self.extra else {}),
        }


@dataclass(frozen=True)
class Cloud:
    """A point cloud: ``points`` float64 (N, 3) in the file's frame F0, all finite."""

    points: np.ndarray
    metadata: CloudMetadata

    def __len__(self) -> int:
        return len(self.points)


def short(exc: BaseException) -> str:
    """The first line of a library's exception text (libE57 appends pages of debug info)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def finish(points: np.ndarray, meta: CloudMetadata, path: Path) -> Cloud:
    """Drop non-finite rows (in place compaction, no second full copy) and check emptiness."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    finite = np.isfinite(points).all(axis=1)
    n_bad = int(len(points) - np.count_nonzero(finite))
    if n_bad:
        points = points[finite]
    meta = replace(meta, dropped_nonfinite=meta.dropped_nonfinite + n_bad)
    if len(points) == 0:
        if meta.point_count == 0:
            raise EmptyCloudError(f"{path.name} is a valid {meta.source_format.upper()} file but holds no points.")
        raise EmptyCloudError(
            f"{path.name} holds {meta.point_count} points but none has finite coordinates (all NaN or infinite)."
        )
    return Cloud(points=points, metadata=meta)
