"""LAS and LAZ (COPC included: a COPC file is a valid LAZ 1.4 file) through laspy + lazrs."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError
from analysis.readers._common import CloudMetadata

# GeoTIFF keys (GeoKeyDirectoryTag) used to name the CRS and its linear unit.
_GT_MODEL_TYPE = 1024
_GEOGRAPHIC_TYPE = 2048
_PROJECTED_CS_TYPE = 3072
_PROJ_LINEAR_UNITS = 3076
_LINEAR_UNITS = {9001: "metre", 9002: "foot", 9003: "US survey foot"}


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


def _crs_from_vlrs(vlrs) -> tuple[str | None, str | None, str | None]:
    crs = wkt = unit = None
    for vlr in vlrs:
        name = type(vlr).__name__
        if name == "WktCoordinateSystemVlr":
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


def read_las(path: Path, *, chunk_points: int) -> tuple[np.ndarray, CloudMetadata]:
    """Decode a LAS/LAZ file chunk by chunk into a preallocated float64 (N, 3) array."""
    import laspy

    try:
        reader = laspy.open(str(path))
    except Exception as exc:  # laspy raises several types for a damaged header
        raise CorruptFileError(f"{path.name}: the LAS header cannot be read ({exc}).") from exc
    with reader:
        header = reader.header
        count = int(header.point_count)
        if count == 0:
            raise EmptyCloudError(f"{path.name} is a valid LAS file but its header says it holds 0 points.")
        size = path.stat().st_size
        record = header.point_format.size
        if not header.are_points_compressed and header.offset_to_point_data + count * record > size:
            raise CorruptFileError(
                f"{path.name} is truncated: the header announces {count} points "
                f"({header.offset_to_point_data + count * record} bytes) but the file has {size} bytes."
            )
        vlrs = list(header.vlrs) + list(getattr(header, "evlrs", None) or [])
        try:
            vlrs += list(reader.evlrs or [])
        except Exception:  # evlrs are optional; a file without them is fine
            pass
        crs, wkt, unit = _crs_from_vlrs(vlrs)
        out = np.empty((count, 3), dtype=np.float64)
        filled = 0
        try:
            for chunk in reader.chunk_iterator(chunk_points):
                n = len(chunk)
                if filled + n > count:
                    n = count - filled
                # Scaled coordinates straight into the output rows: no per-chunk stacking copy.
                out[filled : filled + n, 0] = chunk.x[:n]
                out[filled : filled + n, 1] = chunk.y[:n]
                out[filled : filled + n, 2] = chunk.z[:n]
                filled += n
                if filled >= count:
                    break
        except Exception as exc:
            raise CorruptFileError(
                f"{path.name}: decoding stopped after {filled} of {count} points ({exc}); the file is damaged or truncated."
            ) from exc
        if filled < count:
            raise CorruptFileError(f"{path.name} is truncated: {filled} of the {count} announced points are present.")
        version = f"{header.version.major}.{header.version.minor}"
        meta = CloudMetadata(
            source_format="laz" if header.are_points_compressed else "las",
            point_count=count,
            crs=crs,
            crs_wkt=wkt,
            horizontal_unit=unit,
            extra={"las_version": version, "point_format": int(header.point_format.id)},
        )
    return out, meta
