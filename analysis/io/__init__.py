"""Point-cloud readers: LAS/LAZ (and COPC), E57, PLY, PCD and XYZ-like text files.

``read_cloud(path)`` sniffs the format from the file's content (the extension only breaks
ties between text dialects) and returns a :class:`Cloud`: float64 (N, 3) coordinates in the
file's own frame F0 (spec section 0) with the non-finite points already dropped and counted.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

from analysis.errors import EmptyCloudError, UnsupportedFormatError
from analysis.io._ascii import looks_like_xyz, read_xyz
from analysis.io._common import DEFAULT_MAX_POINTS, ArraySink, Cloud, CloudMetadata, Sink, check_not_empty
from analysis.io._e57 import read_e57
from analysis.io._las import read_las
from analysis.io._pcd import looks_like_pcd, read_pcd
from analysis.io._ply import read_ply

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FORMATS = ("las", "e57", "ply", "pcd", "xyz")
# Sniffing reads this prefix and no more: enough for 20 text lines or any binary magic, and
# constant work whatever the file.
SNIFF_BYTES = 4096
_READERS = {"las": read_las, "e57": read_e57, "ply": read_ply, "pcd": read_pcd, "xyz": read_xyz}

__all__ = [
    "ArraySink",
    "Cloud",
    "CloudMetadata",
    "read_cloud",
    "stream_cloud",
    "Sink",
    "sniff_format",
    "sniff_head",
    "FORMATS",
    "DEFAULT_MAX_POINTS",
    "SNIFF_BYTES",
]


def sniff_format(path: str | Path) -> str:
    """Name the reader for ``path`` from its first ``SNIFF_BYTES`` bytes (linear in them).

    Returns one of ``FORMATS``. Raises :class:`EmptyCloudError` for an empty file and
    :class:`UnsupportedFormatError` when no reader recognises the content.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(SNIFF_BYTES)
    return sniff_head(head, path.name, whole=len(head) < SNIFF_BYTES)


def sniff_head(head: bytes, name: str, *, whole: bool) -> str:
    """``sniff_format`` on the file's first bytes ``head`` (``whole``: the entire file), for
    a caller that has them before the file is complete (the API, mid-upload)."""
    head = head[:SNIFF_BYTES]
    if not head:
        raise EmptyCloudError(f"{name} is empty (0 bytes): upload the point cloud file itself.")
    if head[:4] == b"LASF":
        return "las"
    if head[:8] == b"ASTM-E57":
        return "e57"
    if head[:3] == b"ply" and head[3:4] in (b"\n", b"\r", b" ", b"\t"):
        return "ply"
    if looks_like_pcd(head):
        return "pcd"
    if looks_like_xyz(head, whole=whole):
        return "xyz"
    raise UnsupportedFormatError(
        f"{name} is not a point cloud format this product reads "
        "(LAS/LAZ/COPC, E57, PLY, PCD, or XYZ/TXT/CSV/PTS text with x y z columns)."
    )


def stream_cloud(
    path: str | Path, sink: Sink, *, chunk_points: int = 1_000_000, max_points: int = DEFAULT_MAX_POINTS
) -> CloudMetadata:
    """Read a point cloud file and hand its points to ``sink`` block by block: the memory is
    one block's (E57: one scan's; a compressed PCD: the file's) plus the sink's. Every
    reader checks the file's declared counts against its bytes first. The sink drops and
    counts the non-finite points; the metadata returned says how many were dropped."""
    path = Path(path)
    fmt = sniff_format(path)
    meta = _READERS[fmt](path, sink, chunk_points=chunk_points, max_points=max_points)
    meta = replace(meta, dropped_nonfinite=meta.dropped_nonfinite + sink.nonfinite)
    check_not_empty(sink.finite, meta, path)
    logger.info("streamed %s: %d finite points (%s)", path.name, sink.finite, fmt)
    return meta


def read_cloud(path: str | Path, *, chunk_points: int = 1_000_000, max_points: int = DEFAULT_MAX_POINTS) -> Cloud:
    """Read a point cloud file, in time and memory bounded by its real content.

    Parameters
    ----------
    path : path of the file.
    chunk_points : points handed to the sink per block (its first block sets a voxel grid's
        origin) for the formats read incrementally; LAS decodes in smaller requests.
    max_points : the most points accepted; a header that announces more, or a file that
        holds more, raises TooManyPointsError before the points are allocated.

    Returns
    -------
    Cloud with ``points`` float64 (N, 3), metres (or the file's units, see metadata),
    finite only; ``metadata.dropped_nonfinite`` counts the removed ones.
    """
    sink = ArraySink()
    meta = stream_cloud(path, sink, chunk_points=chunk_points, max_points=max_points)
    return Cloud(points=sink.array(), metadata=meta)
