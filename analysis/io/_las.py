"""LAS and LAZ (COPC included: a COPC file is a valid LAZ 1.4 file) through laspy + lazrs."""

from __future__ import annotations

import re
import struct
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, HBIMError
from analysis.io._common import DEFAULT_MAX_POINTS, CloudMetadata, check_count, human_bytes, reraise_fatal, short

# GeoTIFF keys (GeoKeyDirectoryTag) used to name the CRS and its linear unit.
_GT_MODEL_TYPE = 1024
_GEOGRAPHIC_TYPE = 2048
_PROJECTED_CS_TYPE = 3072
_PROJ_LINEAR_UNITS = 3076
_LINEAR_UNITS = {9001: "metre", 9002: "foot", 9003: "US survey foot"}

# Public header block (LAS 1.0-1.4): the fields that size what the libraries read next.
_HEADER_MIN = 227  # a LAS 1.0-1.2 header; 1.3 has 235 bytes, 1.4 375
_VLR_HEADER, _EVLR_HEADER = 54, 60
# LASzip compresses constant points to 0.007 bytes each (140 points per byte, measured with
# lazrs on 10^6 identical points); a file cannot hold more than 1000 points per byte.
MAX_LAZ_POINTS_PER_BYTE = 1000
# Every LAZ chunk starts with one raw point record (20 bytes or more).
_MIN_LAZ_CHUNK_BYTES = 20
# LASzip writes 50,000 points per chunk; lazrs allocates a whole chunk of records from this
# field (36 MB at 10^6 points of format 7) even for a 200-point file, so larger chunks are
# refused (variable-size chunks, as COPC writes them, say 2^32 - 1).
MAX_LAZ_CHUNK_POINTS = 1_000_000
_VARIABLE_CHUNKS = 0xFFFFFFFF
# A LAZ point is made of a few items (point, GPS time, RGB, NIR, wave packet, extra bytes).
MAX_LAZ_ITEMS = 16
# LASzip item types (laszip.h): fixed record sizes, and the layers a LAZ 1.4 (layered)
# chunk stores for each (lazrs allocates each layer at its announced size).
_ITEM_SIZES = {6: 20, 7: 8, 8: 6, 9: 29, 10: 30, 11: 6, 12: 8, 13: 29}
_ITEM_LAYERS = {10: 9, 11: 1, 12: 2, 13: 1}
_BYTE_ITEMS, _BYTE14 = (0, 14), 14
# A real WKT CRS is a few KB; a longer one is ignored rather than scanned.
MAX_WKT_CHARS = 65536
# Points decoded at a time: 8 of LASzip's 50,000-point chunks, decoded in parallel, a record buffer of 14 MB at
# point format 7's 36 B. lazrs keeps its buffers at the largest request's size through the read: decoding only
# (sparse-shuffled 10M) held +62 MB at 2^20 points a request, +26 at 400,000, +21 at 2^18, +11 at 100,000. Below
# 400,000 the CLI's read grew slower by the requests (2^18: 2.75-2.85 s against 2.57-2.67 at 2^20); 400,000:
# 2.60-2.75 against 2.77-2.91 in the same interleaved runs, and the CLI's peak 527-536 MB against 580-584
DECODE_POINTS = 400_000


def _block(wkt: str, keyword: str) -> str | None:
    """The bracketed block ``keyword[...]`` of a WKT string, brackets balanced."""
    start = wkt.find(keyword + "[")
    if start < 0:
        return None
    depth = 0
    for pos in range(start + len(keyword), len(wkt)):
        ch = wkt[pos]
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
            if depth == 0:
                return wkt[start : pos + 1]
    return wkt[start:]


def parse_wkt(wkt: str) -> tuple[str | None, str | None]:
    """(EPSG code as "EPSG:N" or None, horizontal unit name or None) of a WKT1/WKT2 CRS."""
    proj = _block(wkt, "PROJCS") or _block(wkt, "PROJCRS")
    if proj is None:
        geog = _block(wkt, "GEOGCS") or _block(wkt, "GEOGCRS")
        if geog is None:
            return None, None
        codes = re.findall(r'(?:AUTHORITY\["EPSG",\s*"?|ID\["EPSG",\s*)(\d+)', geog)
        return (f"EPSG:{codes[-1]}" if codes else None), "degree"
    inner = proj
    for sub in ("GEOGCS", "BASEGEOGCRS", "BASEGEODCRS", "VERT_CS", "VERTCS", "VERTCRS"):
        blk = _block(inner, sub)
        if blk:
            inner = inner.replace(blk, "")
    units = re.findall(r'(?:UNIT|LENGTHUNIT)\["([^"]+)"', inner)
    unit = None
    if units:
        name = units[-1].lower()
        if "us survey" in name or "us_survey" in name or "ftus" in name:
            unit = "US survey foot"
        elif "foot" in name or "feet" in name:
            unit = "foot"
        elif "metre" in name or "meter" in name:
            unit = "metre"
        else:
            unit = units[-1]
    codes = re.findall(r'(?:AUTHORITY\["EPSG",\s*"?|ID\["EPSG",\s*)(\d+)', inner)
    return (f"EPSG:{codes[-1]}" if codes else None), unit


def _u(data: bytes, offset: int, fmt: str) -> int:
    return struct.unpack_from("<" + fmt, data, offset)[0]


def check_header(path: Path, size: int, max_points: int) -> None:
    """Check every count and offset of the LAS header against the file before laspy and
    lazrs read anything: they trust them (4e9 VLRs loop for ever; 4e9 LAZ chunks abort the
    process on a 64 GB allocation). Raises CorruptFileError naming the lying field."""
    name = path.name
    with open(path, "rb") as fh:
        head = fh.read(375)
        if len(head) < _HEADER_MIN:
            raise CorruptFileError(
                f"{name} is truncated: its LAS header needs {_HEADER_MIN} bytes, the file has {len(head)}."
            )
        minor, header_size, offset, n_vlrs = head[25], _u(head, 94, "H"), _u(head, 96, "I"), _u(head, 100, "I")
        fmt_id, record, count = head[104], _u(head, 105, "H"), _u(head, 107, "I")
        if not _HEADER_MIN <= header_size <= offset <= size:
            raise CorruptFileError(
                f"{name}: the LAS header's header_size ({header_size}) or offset_to_point_data "
                f"({offset}) is impossible for a {human_bytes(size)} file."
            )
        if n_vlrs * _VLR_HEADER > offset - header_size:
            raise CorruptFileError(
                f"{name}: the LAS header's number_of_vlrs ({n_vlrs:,}) does not fit in the "
                f"{offset - header_size} bytes before the points."
            )
        end = size
        if minor >= 4 and len(head) >= 255:
            first_evlr, n_evlrs, count = _u(head, 235, "Q"), _u(head, 243, "I"), _u(head, 247, "Q")
            if n_evlrs and not offset <= first_evlr <= size - n_evlrs * _EVLR_HEADER:
                raise CorruptFileError(
                    f"{name}: the LAS header's number_of_evlrs ({n_evlrs:,}) or start_of_first_evlr "
                    f"({first_evlr:,}) does not fit in the file ({human_bytes(size)})."
                )
            _check_evlrs(fh, name, first_evlr, n_evlrs, size)
            end = first_evlr if n_evlrs else size
        field = "number_of_point_records" + (" (64-bit, LAS 1.4)" if minor >= 4 else "")
        if fmt_id & 0xC0:  # compressed (LAZ)
            check_count(name, field, count, max_points, room=end - offset, per_point=1 / MAX_LAZ_POINTS_PER_BYTE)
            _check_chunk_table(fh, name, offset, size)
        else:
            check_count(name, field, count, max_points, room=end - offset, per_point=max(record, 1))


def _check_evlrs(fh, name: str, pos: int, count: int, size: int) -> None:
    """Each EVLR's 64-bit record length within the file (laspy reads that many bytes at once)."""
    for index in range(count):
        fh.seek(pos + 20)
        raw = fh.read(8)
        length = _u(raw, 0, "Q") if len(raw) == 8 else size
        if pos + _EVLR_HEADER + length > size:
            raise CorruptFileError(
                f"{name}: EVLR {index}'s record_length_after_header ({length:,}) runs past the end "
                f"of the file ({human_bytes(size)})."
            )
        pos += _EVLR_HEADER + length


def _check_chunk_table(fh, name: str, offset: int, size: int) -> None:
    """The LAZ chunk table: its offset inside the file, its chunk count no more than the
    compressed bytes can hold (lazrs allocates 16 bytes per announced chunk)."""
    fh.seek(offset)
    raw = fh.read(8)
    if len(raw) < 8:
        raise CorruptFileError(f"{name} is truncated: the LAZ data ends before its chunk table offset.")
    table = _u(raw, 0, "q")
    if table == -1:  # written by a streaming compressor: lazrs rebuilds the table
        return
    if not offset + 8 <= table <= size - 8:
        raise CorruptFileError(
            f"{name}: the LAZ chunk table offset ({table:,}) points outside the file "
            f"({human_bytes(size)}); the file is truncated or damaged."
        )
    fh.seek(table)
    version, n_chunks = struct.unpack("<II", fh.read(8))
    if n_chunks > (table - offset - 8) // _MIN_LAZ_CHUNK_BYTES:
        raise CorruptFileError(
            f"{name}: the LAZ chunk table announces {n_chunks:,} chunks, more than its "
            f"{human_bytes(table - offset - 8)} of compressed points can hold."
        )


def check_laz(path: Path, header, size: int) -> None:
    """The LASzip VLR (chunk size, items) and the chunk table's entries (their byte counts
    within the compressed data, their point counts covering the header's count), checked
    before lazrs decodes: it sizes its buffers from them."""
    import lazrs  # optional heavy dependency, present whenever laspy reads LAZ

    name, count = path.name, int(header.point_count)
    try:
        vlr = header.vlrs.get("LasZipVlr")[0]
    except (IndexError, AttributeError) as exc:
        raise CorruptFileError(f"{name}: a compressed LAS file without its LASzip VLR cannot be decoded.") from exc
    data = bytes(vlr.record_data)
    if len(data) < 34:
        raise CorruptFileError(f"{name}: the LASzip VLR is {len(data)} bytes long, too short.")
    chunk, n_items = _u(data, 12, "I"), _u(data, 32, "H")
    if chunk != _VARIABLE_CHUNKS and not 1 <= chunk <= MAX_LAZ_CHUNK_POINTS:
        raise CorruptFileError(
            f"{name}: the LASzip VLR's chunk_size ({chunk:,} points) is outside 1..{MAX_LAZ_CHUNK_POINTS:,}."
        )
    if not 1 <= n_items <= MAX_LAZ_ITEMS or len(data) < 34 + 6 * n_items:
        raise CorruptFileError(f"{name}: the LASzip VLR's num_items ({n_items}) is impossible.")
    items = [struct.unpack_from("<HHH", data, 34 + 6 * i) for i in range(n_items)]
    if (
        any(
            t not in _ITEM_SIZES and t not in _BYTE_ITEMS or t in _ITEM_SIZES and n != _ITEM_SIZES[t]
            for t, n, _ in items
        )
        or sum(n for _, n, _ in items) != header.point_format.size
    ):
        raise CorruptFileError(
            f"{name}: the LASzip VLR's items {[(t, n) for t, n, _ in items]} do not make the "
            f"{header.point_format.size}-byte records of point format {header.point_format.id}."
        )
    offset = header.offset_to_point_data
    try:
        with open(path, "rb") as fh:
            fh.seek(offset)
            table = lazrs.read_chunk_table(fh, lazrs.LazVlr(data))
    except BaseException as exc:  # lazrs raises LazrsError or panics (pyo3 PanicException)
        reraise_fatal(exc)
        raise CorruptFileError(f"{name}: the LAZ chunk table cannot be read ({short(exc)}).") from exc
    if table is None:
        return
    points = sum(int(t[0]) for t in table) if chunk == _VARIABLE_CHUNKS else len(table) * chunk
    if sum(int(t[1]) for t in table) > size - offset or points < count:
        raise CorruptFileError(
            f"{name}: the LAZ chunk table's {len(table)} chunks hold {points:,} points in "
            f"{sum(int(t[1]) for t in table):,} bytes, which disagrees with the header's "
            f"{count:,} points and the file's {human_bytes(size - offset)} of point data."
        )
    if any(t in _ITEM_LAYERS or t == _BYTE14 for t, _, _ in items):
        _check_layers(path, offset + 8, table, items, header.point_format.size)


def _check_layers(path: Path, start: int, table, items, record: int) -> None:
    """LAZ 1.4 (layered) chunks: a raw first point, its point count, then one byte size per
    layer; the sizes must fit in the chunk's bytes from the chunk table."""
    layers = sum(_ITEM_LAYERS.get(t, n if t == _BYTE14 else 0) for t, n, _ in items)
    with open(path, "rb") as fh:
        for index, (points, nbytes) in enumerate(table):
            fh.seek(start + record)
            head = fh.read(4 + 4 * layers)
            if len(head) < 4 + 4 * layers:
                raise CorruptFileError(f"{path.name} is truncated: LAZ chunk {index} ends in its layer table.")
            in_chunk, *sizes = struct.unpack(f"<{1 + layers}I", head)
            if in_chunk > points or record + len(head) + sum(sizes) > nbytes:
                raise CorruptFileError(
                    f"{path.name}: LAZ chunk {index} announces {in_chunk:,} points in layers of "
                    f"{sum(sizes):,} bytes; the chunk table gives it {points:,} points in {nbytes:,} bytes."
                )
            start += int(nbytes)


def _crs_from_vlrs(vlrs) -> tuple[str | None, str | None, str | None]:
    crs = wkt = unit = None
    for vlr in vlrs:
        name = type(vlr).__name__
        if name == "WktCoordinateSystemVlr" and len(vlr.string) <= MAX_WKT_CHARS:
            wkt = vlr.string.strip("\x00")
            c, u = parse_wkt(wkt)
            crs = crs or c
            unit = unit or u
        elif name == "GeoKeyDirectoryVlr":
            keys = {k.id: k.value_offset for k in vlr.geo_keys}
            if keys.get(_PROJECTED_CS_TYPE, 32767) not in (0, 32767):
                crs = crs or f"EPSG:{keys[_PROJECTED_CS_TYPE]}"
                unit = unit or _LINEAR_UNITS.get(keys.get(_PROJ_LINEAR_UNITS, 9001), None)
            elif keys.get(_GT_MODEL_TYPE) == 2 or _GEOGRAPHIC_TYPE in keys:
                code = keys.get(_GEOGRAPHIC_TYPE)
                if code not in (None, 0, 32767):
                    crs = crs or f"EPSG:{code}"
                unit = unit or "degree"
            elif _PROJ_LINEAR_UNITS in keys:
                unit = unit or _LINEAR_UNITS.get(keys[_PROJ_LINEAR_UNITS])
    return crs, wkt, unit


def _xyz_layers(laspy):
    """The layers of a LAZ 1.4 point that hold X, Y (with the returns and channel) and Z: the
    rest (intensity, GPS time, RGB, ...) is skipped, not decompressed."""
    sel = laspy.DecompressionSelection
    return sel.XY_RETURNS_CHANNEL | sel.Z


def read_las(path: Path, sink, *, chunk_points: int, max_points: int = DEFAULT_MAX_POINTS) -> CloudMetadata:
    """Decode a LAS/LAZ file chunk by chunk into ``sink`` (:class:`analysis.io.Sink`), each
    chunk's integer records as they are (the sink scales them in its own loop).

    The header is checked against the file first (``check_header``), and a LAZ file's chunk
    table and layers before lazrs decodes (``check_laz``): both libraries trust them.
    """
    import laspy  # optional heavy dependency, loaded with the first LAS file

    size = path.stat().st_size
    check_header(path, size, max_points)
    try:  # a layered LAZ (LAS 1.4, point formats 6-10) decodes only the layers of X, Y and Z
        reader = laspy.open(str(path), decompression_selection=_xyz_layers(laspy))
    except BaseException as exc:  # laspy raises several types for a damaged header, lazrs panics
        reraise_fatal(exc)
        raise CorruptFileError(f"{path.name}: the LAS header cannot be read ({short(exc)}).") from exc
    with reader:
        header = reader.header
        count = int(header.point_count)
        if count == 0:
            raise EmptyCloudError(f"{path.name} is a valid LAS file but its header says it holds 0 points.")
        vlrs = list(header.vlrs) + list(getattr(header, "evlrs", None) or [])
        try:
            vlrs += list(reader.evlrs or [])
        except Exception:  # evlrs are optional; a file without them is fine
            pass
        crs, wkt, unit = _crs_from_vlrs(vlrs)
        compressed = header.are_points_compressed
        if compressed:
            check_laz(path, header, size)
        _decode(reader, path.name, count, chunk_points, sink)
        version = f"{header.version.major}.{header.version.minor}"
        meta = CloudMetadata(
            source_format="laz" if compressed else "las",
            point_count=count,
            crs=crs,
            crs_wkt=wkt,
            horizontal_unit=unit,
            extra={"las_version": version, "point_format": int(header.point_format.id)},
        )
    return meta


def _decode(reader, name: str, count: int, chunk_points: int, sink) -> None:
    """``count`` points into ``sink``: the first ``chunk_points`` as one block (a sink takes its
    origin from its first block, whatever the format), decoded in blocks of at most
    :data:`DECODE_POINTS` like the rest."""
    filled = 0
    sink.begin(count)
    scale, offset = np.asarray(reader.header.scales, dtype=float), np.asarray(reader.header.offsets, dtype=float)
    step = min(chunk_points, DECODE_POINTS)
    try:
        first, decoded = [], 0  # the first block's parts: X, Y, Z copied out of their records
        while decoded < min(count, chunk_points):
            chunk = reader.read_points(min(step, chunk_points - decoded))
            if not len(chunk):
                break
            first.append((np.array(chunk.X), np.array(chunk.Y), np.array(chunk.Z)))
            decoded += len(chunk)
            del chunk
        if first:  # read_points never reads beyond the header's count
            sink.add_scaled(*(np.concatenate(c) for c in zip(*first)), scale, offset)
            filled = decoded
        del first
        while filled < count:
            chunk = reader.read_points(step)
            if not len(chunk):
                break
            n = min(len(chunk), count - filled)
            sink.add_scaled(chunk.X[:n], chunk.Y[:n], chunk.Z[:n], scale, offset)
            filled += n
            del chunk  # before the next one is decoded: one record buffer alive, not two
    except BaseException as exc:  # laspy and lazrs raise many types, lazrs panics too
        reraise_fatal(exc)
        if isinstance(exc, HBIMError):  # the sink's own refusal (a cloud beyond the voxel grid's reach)
            raise
        raise CorruptFileError(
            f"{name}: decoding stopped after {filled} of {count} points ({exc}); the file is damaged or truncated."
        ) from exc
    if filled < count:
        raise CorruptFileError(f"{name} is truncated: {filled} of the {count} announced points are present.")
