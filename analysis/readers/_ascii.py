"""XYZ, TXT, CSV and PTS text: space, tab, comma or semicolon separated, optional header
or count lines; the first three numeric columns are x, y, z."""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError
from analysis.readers._common import CloudMetadata

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?:nan|inf)"
_ROW = re.compile(rf"^\s*(?:{_NUM})(?:\s*[,;\s]\s*(?:{_NUM})){{2,}}\s*[,;]?\s*$", re.IGNORECASE)


def _is_row(line: str) -> bool:
    return bool(_ROW.match(line))


def looks_like_xyz(head: bytes) -> bool:
    """True when the first lines are text and at least one holds three or more numbers."""
    if b"\x00" in head:
        return False
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        try:
            text = head[:-4].decode("utf-8")
        except UnicodeDecodeError:
            return False
    lines = text.splitlines()[:20]
    if len(lines) > 1 and not text.endswith(("\n", "\r")):
        lines = lines[:-1]  # a cut-off last line
    rows = sum(_is_row(l) for l in lines)
    return rows >= 1 and rows >= (len([l for l in lines if l.strip()]) - 3)


def _delimiter(line: str) -> str | None:
    if "," in line:
        return ","
    if ";" in line:
        return ";"
    return None


def parse_numeric_lines(fh, count: int | None, cols, *, name: str, chunk_lines: int, delimiter=None) -> np.ndarray:
    """Parse ``count`` (or all remaining) text rows of ``fh`` (binary file object), keeping
    columns ``cols`` as float64 (M, 3). Reads ``chunk_lines`` rows at a time."""
    parts = []
    read = 0
    cols = list(cols)
    while count is None or read < count:
        want = chunk_lines if count is None else min(chunk_lines, count - read)
        lines = []
        for _ in range(want):
            line = fh.readline()
            if not line:
                break
            if line.strip():
                lines.append(line)
        if not lines:
            break
        text = b"".join(lines).decode("utf-8", errors="replace")
        try:
            block = np.loadtxt(
                io.StringIO(text), delimiter=delimiter, usecols=cols, dtype=np.float64, ndmin=2, comments="#"
            )
        except ValueError as exc:
            raise CorruptFileError(f"{name}: a row is not numeric or has fewer than {max(cols) + 1} columns ({exc}).") from exc
        parts.append(block)
        read += len(block)
        if len(lines) < want:
            break
    if count is not None and read < count:
        raise CorruptFileError(f"{name} is truncated: {read} of the {count} announced points are present.")
    if not parts:
        return np.empty((0, 3))
    return np.concatenate(parts) if len(parts) > 1 else parts[0]


def read_xyz(path: Path, *, chunk_points: int) -> tuple[np.ndarray, CloudMetadata]:
    name = path.name
    count = None
    with open(path, "rb") as fh:
        # Skip header and count lines: everything before the first numeric row.
        header_lines = 0
        while True:
            pos = fh.tell()
            raw = fh.readline()
            if not raw:
                raise EmptyCloudError(f"{name} holds no numeric x y z rows.")
            line = raw.decode("utf-8", errors="replace")
            if _is_row(line):
                fh.seek(pos)
                break
            stripped = line.strip()
            if stripped.isdigit() and count is None:
                count = int(stripped)  # PTS / some XYZ writers put the point count first
            header_lines += 1
            if header_lines > 100:
                raise CorruptFileError(f"{name}: no numeric x y z rows in the first 100 lines.")
        delim = _delimiter(line)
        pts = parse_numeric_lines(fh, None, (0, 1, 2), name=name, chunk_lines=chunk_points, delimiter=delim)
    fmt = {".pts": "pts", ".csv": "csv", ".txt": "txt"}.get(path.suffix.lower(), "xyz")
    if len(pts) == 0:
        raise EmptyCloudError(f"{name} holds no numeric x y z rows.")
    extra = {"header_lines": header_lines}
    if count is not None and count != len(pts):
        extra["declared_count"] = count
    return pts, CloudMetadata(source_format=fmt, point_count=len(pts), extra=extra)
