"""PLY (ascii, binary little and big endian), any numeric property types.

The header is parsed by hand: some writers put trailing spaces after ``ply`` or on other
header lines, which strict readers reject. The declared element sizes are checked against the
file size before anything is allocated, so a header that claims 10^12 points fails at once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, UnsupportedFormatError
from analysis.io._ascii import parse_numeric_lines, read_line, skip_lines
from analysis.io._common import DEFAULT_MAX_POINTS, CloudMetadata, check_count, human_bytes

# Scanner headers carry a few hundred comment lines at most.
MAX_HEADER_BYTES = 1 << 20
# Gaussian-splat PLY files have ~62 vertex properties; no point cloud has 1024.
MAX_ELEMENTS, MAX_PROPERTIES = 64, 1024
_MAX_COUNT_DIGITS = 19  # counts are at most 64-bit

_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def _parse_header(fh, name: str):
    first = read_line(fh, name, 1)
    if first.strip() != b"ply":
        raise UnsupportedFormatError(f"{name} does not start with a PLY header.")
    fmt = None
    elements: list[dict] = []
    line_no = 1
    while True:
        line_no += 1
        line = read_line(fh, name, line_no)
        if not line:
            raise CorruptFileError(f"{name}: the PLY header has no end_header line.")
        if fh.tell() > MAX_HEADER_BYTES:
            raise CorruptFileError(f"{name}: the PLY header is longer than {human_bytes(MAX_HEADER_BYTES)}.")
        words = line.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise CorruptFileError(f"{name}: unknown PLY format line {line.strip()!r}.")
            fmt = words[1]
        elif key == "element":
            if len(words) != 3 or not (words[2].isascii() and words[2].isdigit()) or len(words[2]) > _MAX_COUNT_DIGITS:
                raise CorruptFileError(f"{name}: malformed PLY element line {line.strip()[:80]!r}.")
            if len(elements) == MAX_ELEMENTS:
                raise CorruptFileError(f"{name}: the PLY header declares more than {MAX_ELEMENTS} elements.")
            elements.append({"name": words[1], "count": int(words[2]), "props": []})
        elif key == "property":
            if not elements:
                raise CorruptFileError(f"{name}: PLY property before any element.")
            if len(elements[-1]["props"]) == MAX_PROPERTIES:
                raise CorruptFileError(f"{name}: a PLY element has more than {MAX_PROPERTIES} properties.")
            if len(words) >= 5 and words[1] == "list":
                if words[2] not in _TYPES or words[3] not in _TYPES:
                    raise CorruptFileError(f"{name}: unknown PLY list type in {line.strip()!r}.")
                elements[-1]["props"].append((words[4], "list", words[2], words[3]))
            elif len(words) == 3 and words[1] in _TYPES:
                elements[-1]["props"].append((words[2], _TYPES[words[1]]))
            else:
                raise CorruptFileError(f"{name}: unknown PLY property line {line.strip()!r}.")
        elif key == "end_header":
            break
        else:
            raise CorruptFileError(f"{name}: unexpected PLY header line {line.strip()!r}.")
    if fmt is None:
        raise CorruptFileError(f"{name}: the PLY header has no format line.")
    return fmt, elements, fh.tell()


def read_ply(path: Path, sink, *, chunk_points: int, max_points: int = DEFAULT_MAX_POINTS) -> CloudMetadata:
    """The vertices' x, y, z handed to ``sink`` block by block."""
    name = path.name
    size = path.stat().st_size
    with open(path, "rb") as fh:
        fmt, elements, data_start = _parse_header(fh, name)
    vertex = next((e for e in elements if e["name"] == "vertex"), None)
    if vertex is None:
        raise EmptyCloudError(f"{name}: the PLY file has no vertex element, so no points.")
    count = vertex["count"]
    if count == 0:
        raise EmptyCloudError(f"{name} is a valid PLY file but holds 0 vertices.")
    prop_names = [p[0] for p in vertex["props"]]
    missing = [axis for axis in "xyz" if axis not in prop_names]
    if missing:
        raise UnsupportedFormatError(f"{name}: the PLY vertices have no {'/'.join(missing)} property.")
    for elem in elements:
        if len({p[0] for p in elem["props"]}) != len(elem["props"]):
            raise CorruptFileError(f"{name}: the PLY element {elem['name'][:40]!r} names a property twice.")
    meta = CloudMetadata(source_format="ply", point_count=count, extra={"ply_format": fmt})
    sink.begin(count)
    if fmt == "ascii":
        _read_ascii(path, elements, vertex, data_start, size, max_points, sink)
    else:
        _read_binary(path, fmt, elements, vertex, data_start, size, chunk_points, max_points, sink)
    return meta


def _read_ascii(path: Path, elements, vertex, data_start: int, size: int, max_points: int, sink) -> None:
    name = path.name
    prop_names = [p[0] for p in vertex["props"]]
    index = elements.index(vertex)
    skip = sum(e["count"] for e in elements[:index])
    cols = [prop_names.index(a) for a in "xyz"]
    if any(len(p) != 2 for p in vertex["props"][: max(cols) + 1]):
        raise UnsupportedFormatError(f"{name}: list properties before x, y, z in ascii PLY are not supported.")
    # A value is one character and a separator at least: impossible counts fail before reading.
    count = vertex["count"]
    check_count(
        name,
        "element vertex count",
        count,
        max_points,
        room=size - data_start + 1 - 2 * skip,
        per_point=2 * len(prop_names),
    )
    with open(path, "rb") as fh:
        fh.seek(data_start)
        skip_lines(fh, skip, name=name, max_cols=MAX_PROPERTIES)
        parse_numeric_lines(fh, count, cols, name=name, max_cols=len(prop_names), max_points=max_points, sink=sink)


def _read_binary(
    path: Path, fmt: str, elements, vertex, data_start: int, size: int, chunk_points: int, max_points: int, sink
) -> None:
    name = path.name
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = data_start
    for elem in elements:
        if any(len(p) != 2 for p in elem["props"]):
            if elem is vertex:
                raise UnsupportedFormatError(f"{name}: list properties in PLY vertices are not supported.")
            if elements.index(elem) < elements.index(vertex):
                raise UnsupportedFormatError(
                    f"{name}: a PLY element with list properties precedes the vertices; re-save with vertices first."
                )
            continue
        if elem is vertex:
            break
        offset += elem["count"] * np.dtype([(p[0], order + p[1]) for p in elem["props"]]).itemsize
    dtype = np.dtype([(p[0], order + p[1]) for p in vertex["props"]])
    count = vertex["count"]
    check_count(name, "element vertex count", count, max_points, room=size - offset, per_point=dtype.itemsize)
    rec = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=(count,))
    out = np.empty((min(count, chunk_points), 3), dtype=np.float64)
    for start in range(0, count, chunk_points):
        block = rec[start : start + chunk_points]
        dest = out[: len(block)]
        for k, axis in enumerate("xyz"):
            dest[:, k] = block[axis]
        sink.add_xyz(dest)
    del rec
