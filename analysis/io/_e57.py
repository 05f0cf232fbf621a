"""E57 through pye57 (libE57Format): every scan, its pose applied, spherical scans converted.

Before libE57 sees the file, its header, its XML section and each scan's binary section are
checked here (bounded work): libE57 allocates every scan's buffers from its recordCount and
parses the XML with a DTD-capable parser, so a lying count or an entity bomb would cost
gigabytes before any error.
"""

from __future__ import annotations

import io
import struct
from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, HBIMError
from analysis.io._common import DEFAULT_MAX_POINTS, CloudMetadata, check_count, human_bytes, reraise_fatal, short

# E57 pages: 1020 bytes of data and a 4-byte checksum (ASTM E2807, section 8.2).
PAGE, PAGE_DATA = 1024, 1020
_HEADER = struct.Struct("<8sIIQQQQ")  # signature, major, minor, length, xml offset, xml length, page size
_SECTION = struct.Struct("<B7xQQQ")  # section id, logical length, data offset, index offset
_COMPRESSED_VECTOR_SECTION = 1
# The XML of a file with hundreds of scans is a few MB.
MAX_XML_BYTES = 16 * 1024 * 1024
# An E57 tree is about 8 levels deep (root, data3D, scan, points, prototype, field).
MAX_XML_DEPTH = 64


def _logical(fh, physical: int, length: int) -> bytes:
    """``length`` logical bytes from ``physical`` on, the page checksums left out."""
    out, pos = bytearray(), physical
    while len(out) < length:
        take = min(length - len(out), PAGE_DATA - pos % PAGE)
        if take <= 0:  # an offset inside a checksum
            raise CorruptFileError(f"{Path(fh.name).name}: an E57 offset ({physical:,}) points into a page checksum.")
        fh.seek(pos)
        chunk = fh.read(take)
        if len(chunk) < take:
            raise CorruptFileError(f"{Path(fh.name).name} is truncated: an E57 section runs past the end of the file.")
        out += chunk
        pos += take + 4
    return bytes(out)


def _physical_end(physical: int, length: int) -> int:
    """The physical offset just past ``length`` logical bytes that start at ``physical``."""
    first = min(length, max(PAGE_DATA - physical % PAGE, 0))
    rest = length - first
    if rest == 0:
        return physical + first
    full = (rest - 1) // PAGE_DATA
    return physical - physical % PAGE + PAGE + full * PAGE + (rest - full * PAGE_DATA)


def _xml(fh, name: str, size: int) -> bytes:
    raw = fh.read(_HEADER.size)
    if len(raw) < _HEADER.size:
        raise CorruptFileError(f"{name} is truncated: its E57 header needs {_HEADER.size} bytes.")
    _, major, _, length, xml_offset, xml_length, page = _HEADER.unpack(raw)
    if length != size:
        raise CorruptFileError(
            f"{name}: the E57 header's filePhysicalLength says {length:,} bytes, the file has "
            f"{size:,}: it is truncated or was not copied in binary mode."
        )
    if page != PAGE or major != 1:
        raise CorruptFileError(
            f"{name}: the E57 header's pageSize ({page}) or majorVersion ({major}) is not E57 1.x's."
        )
    if xml_length > MAX_XML_BYTES or _physical_end(xml_offset, xml_length) > size:
        raise CorruptFileError(
            f"{name}: the E57 header's xmlLogicalLength ({xml_length:,}) or xmlPhysicalOffset "
            f"({xml_offset:,}) does not fit in the file ({human_bytes(size)})."
        )
    xml = _logical(fh, xml_offset, xml_length)
    if b"<!DOCTYPE" in xml.upper() or b"<!ENTITY" in xml.upper():
        raise CorruptFileError(
            f"{name}: the E57 XML declares a DTD or entities; E57 files have none, so it is refused."
        )
    return xml


def _tree(xml: bytes) -> ElementTree.Element | None:
    """The XML tree, or None when it does not parse (libE57 then names the damage)."""
    depth, root = 0, None
    try:
        for event, elem in ElementTree.iterparse(io.BytesIO(xml), events=("start", "end")):
            depth += 1 if event == "start" else -1
            if depth > MAX_XML_DEPTH:
                return None
            root = elem
    except (ElementTree.ParseError, LookupError, ValueError):  # malformed, or an unknown encoding
        return None
    return root


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _bits(field: ElementTree.Element) -> int:
    """The fewest bits a record spends on ``field`` (0 for a constant integer)."""
    kind = field.get("type", "")
    if kind == "Float":
        return 32 if field.get("precision") == "single" else 64
    if kind in ("Integer", "ScaledInteger"):
        try:
            lo, hi = int(field.get("minimum", -(2**63))), int(field.get("maximum", 2**63 - 1))
        except ValueError:
            return 0
        return max(hi - lo, 0).bit_length()
    return 8  # a String's length prefix


def check_scans(path: Path, max_points: int) -> None:
    """Check each scan's recordCount against its binary section and ``max_points``."""
    name, size = path.name, path.stat().st_size
    with open(path, "rb") as fh:
        root = _tree(_xml(fh, name, size))
        if root is None:
            return
        total = 0
        for index, points in enumerate(e for e in root.iter() if _local(e.tag) == "points"):
            field = f"recordCount of scan {index}"
            count_text, offset_text = points.get("recordCount", "0"), points.get("fileOffset", "0")
            if not all(t.isascii() and t.isdigit() and len(t) <= 19 for t in (count_text, offset_text)):
                raise CorruptFileError(f"{name}: scan {index}'s recordCount or fileOffset is not a whole number.")
            count, offset = int(count_text), int(offset_text)
            if count == 0:
                continue
            if not _HEADER.size <= offset <= size - _SECTION.size:
                raise CorruptFileError(f"{name}: scan {index}'s fileOffset ({offset:,}) points outside the file.")
            section, length, _, _ = _SECTION.unpack(_logical(fh, offset, _SECTION.size))
            if section != _COMPRESSED_VECTOR_SECTION or _physical_end(offset, length) > size:
                raise CorruptFileError(
                    f"{name}: scan {index}'s binary section at {offset:,} is not a compressed "
                    f"vector or runs past the end of the file."
                )
            prototype = next((c for c in points if _local(c.tag) == "prototype"), None)
            bits = sum(_bits(f) for f in prototype) if prototype is not None else 0
            check_count(name, field, count, max_points, room=length, per_point=bits / 8)
            total += count
        check_count(name, "sum of the scans' recordCounts", total, max_points)


def _scan_xyz(e57, index: int, header) -> np.ndarray:
    """A scan's valid points (3, C) float64 in the file's frame: pye57's own pose transform
    (the same product, so the same numbers) without its three (C, 3) copies beside the read
    columns (a 2.5M-point scan: 120 MB instead of 240 at once). A scan stored in spherical
    coordinates is converted by pye57. ``header``: the scan's (``e57.get_header(index)``)."""
    if "cartesianX" not in header.point_fields:
        data = e57.read_scan(index, ignore_missing_fields=True, transform=True)
        return np.vstack([np.asarray(data[f"cartesian{a}"], dtype=np.float64) for a in "XYZ"])
    data = e57.read_scan(index, ignore_missing_fields=True, transform=False)
    xyz = np.vstack([data.pop(f"cartesian{a}") for a in "XYZ"]).astype(np.float64, copy=False)
    del data
    if header.has_pose():
        from pyquaternion import Quaternion  # pye57's own dependency, for its rotation matrix

        xyz = np.dot(Quaternion(header.rotation).rotation_matrix, xyz)
        xyz += header.translation.reshape(3, 1)
    return xyz


def read_e57(path: Path, sink, *, chunk_points: int, max_points: int = DEFAULT_MAX_POINTS) -> CloudMetadata:
    """Every scan's points, transformed to the file's frame, handed to ``sink`` scan by scan
    (libE57 reads a scan at once)."""
    import pye57  # optional heavy dependency (libE57Format), loaded with the first E57 file

    check_scans(path, max_points)
    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:
        raise CorruptFileError(
            f"{path.name}: the E57 file cannot be opened ({short(exc)}); it is damaged or not E57."
        ) from exc
    total = kept = 0
    try:
        n_scans = e57.scan_count
        if n_scans == 0:
            raise EmptyCloudError(f"{path.name} is a valid E57 file but holds no scan.")
        for index in range(n_scans):
            # Colour and intensity are not needed; asking only for coordinates also means a scan
            # whose colour fields are unreadable (other writers' extensions) still reads.
            header = e57.get_header(index)
            xyz = _scan_xyz(e57, index, header)
            total += int(header.point_count)
            kept += xyz.shape[1]
            sink.add_columns(xyz[0], xyz[1], xyz[2])
            del xyz
    except HBIMError:
        raise
    except Exception as exc:
        reraise_fatal(exc)  # the grid growing under the job's memory cap: out of memory, not a damaged file
        raise CorruptFileError(
            f"{path.name}: reading the E57 scans failed ({short(exc)}); the file is damaged."
        ) from exc
    finally:
        try:
            e57.close()
        except Exception:  # closing a half-read file may fail again; the first error matters
            pass
    invalid = total - kept
    meta = CloudMetadata(
        source_format="e57",
        point_count=total,
        dropped_invalid=max(invalid, 0),  # points flagged invalid by the scanner
        extra={"scans": n_scans},
    )
    return meta
