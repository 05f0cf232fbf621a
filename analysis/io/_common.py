"""The readers' shared parts: the cloud and its metadata, the sink protocol every reader
reads into, and the checks that bound a reader's work by the file's real bytes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, TooManyPointsError

# Points one read may return unless the caller sets its own limit: 10^8 points are 2.4 GB of
# float64 coordinates and ~9 GB through the analysis (85-97 B per point at 10-20M points).
DEFAULT_MAX_POINTS = 100_000_000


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


class Sink:
    """What every reader hands its points to, block by block: the one reading protocol.
    :class:`ArraySink` keeps them (:func:`analysis.io.read_cloud`),
    :class:`analysis.prepare.voxel.VoxelGrid` merges them into its cells as they come. Blocks
    are the reader's: a sink uses them at once and keeps no reference. Non-finite points
    arrive as they are: the sink drops and counts them (``finite``, ``nonfinite``), the one
    place where that happens."""

    finite = 0
    nonfinite = 0

    def begin(self, count: int | None) -> None:
        """The number of points the file announces, before the first block (when known)."""

    def add_xyz(self, block: np.ndarray) -> None:
        """(C, 3) float64 coordinates in F0."""
        raise NotImplementedError

    def add_scaled(self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, scale, offset) -> None:
        """Integer coordinates (LAS records): x = xs * scale[0] + offset[0], ..."""
        self.add_xyz(np.column_stack([xs * scale[0] + offset[0], ys * scale[1] + offset[1], zs * scale[2] + offset[2]]))

    def add_columns(self, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray) -> None:
        """float64 coordinates in F0 as three columns (an E57 scan's); a sink that can take
        them so (the voxel grid) makes no (C, 3) copy, this one does."""
        self.add_xyz(np.column_stack([xs, ys, zs]))


class ArraySink(Sink):
    """Keeps every finite point in one float64 (N, 3) array, grown by doubling (an announced
    count is not trusted for the allocation: a LAZ header may claim 1000 points per byte)."""

    def __init__(self):
        self._out = np.empty((0, 3), dtype=np.float64)
        self.finite = self.nonfinite = 0

    def add_xyz(self, block: np.ndarray) -> None:
        ok = np.isfinite(block).all(axis=1)
        rows = block if ok.all() else block[ok]
        self.nonfinite += len(block) - len(rows)
        need = self.finite + len(rows)
        if need > len(self._out):
            grown = np.empty((max(need, 2 * len(self._out)), 3), dtype=np.float64)
            grown[: self.finite] = self._out[: self.finite]
            self._out = grown
        self._out[self.finite : need] = rows
        self.finite = need

    def array(self) -> np.ndarray:
        """The points kept, (N, 3) float64 C-contiguous; the sink is spent after this."""
        out = self._out[: self.finite] if self.finite == len(self._out) else self._out[: self.finite].copy()
        self._out = np.empty((0, 3), dtype=np.float64)
        return out


def human_bytes(n: int) -> str:
    """``n`` bytes for a message: "54 MB", "4 KiB", "880 bytes"."""
    if n >= 1_000_000:
        return f"{n / 1e6:,.0f} MB" if n >= 10_000_000 else f"{n / 1e6:.1f} MB"
    if n >= 1024:
        return f"{n / 1024:.0f} KiB"
    return f"{n} bytes"


def check_count(
    name: str, field: str, count: int, max_points: int, *, room: int | None = None, per_point: float = 1.0
) -> None:
    """Refuse a declared point count before anything is allocated for it.

    ``field`` names the header field that declares ``count``. ``room`` is the number of
    bytes the file really has for the points, of which a point needs at least ``per_point``
    (its record size; less for compressed data): a count they cannot hold is a lie
    (CorruptFileError naming the field); a count above ``max_points`` is too many
    (TooManyPointsError).
    """
    if count < 0:
        raise CorruptFileError(f"{name}: the header's {field} is negative ({count}).")
    if room is not None and count * per_point > max(room, 0):
        raise CorruptFileError(
            f"{name}: the header's {field} says {count:,} points, but the file has only {human_bytes(max(room, 0))} "
            f"for them ({per_point:g} bytes or more per point): the header is wrong or the file is truncated."
        )
    if count > max_points:
        raise TooManyPointsError(
            f"{name}: the header's {field} says {count:,} points, more than the {max_points:,} one analysis takes; "
            "thin the cloud (a 1 cm voxel filter) or split it."
        )


def reraise_fatal(exc: BaseException) -> None:
    """Re-raise what no reader may turn into a file error: running out of memory (the job's
    memory cap) and interpreter exits. Native libraries' panics and the rest are file errors."""
    if isinstance(exc, (MemoryError, KeyboardInterrupt, SystemExit, GeneratorExit)):
        raise exc


def short(exc: BaseException) -> str:
    """The first line of a library's exception text (libE57 appends pages of debug info)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def check_not_empty(finite: int, meta: CloudMetadata, path: Path) -> None:
    """EmptyCloudError when none of the file's points is finite."""
    if finite == 0:
        if meta.point_count == 0:
            raise EmptyCloudError(f"{path.name} is a valid {meta.source_format.upper()} file but holds no points.")
        raise EmptyCloudError(
            f"{path.name} holds {meta.point_count} points but none has finite coordinates (all NaN or infinite)."
        )
