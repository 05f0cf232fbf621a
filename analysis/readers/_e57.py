"""E57 through pye57 (libE57Format): every scan, its pose applied, spherical scans converted."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError
from analysis.readers._common import CloudMetadata, short


def read_e57(path: Path, *, chunk_points: int) -> tuple[np.ndarray, CloudMetadata]:
    import pye57

    try:
        e57 = pye57.E57(str(path))
    except Exception as exc:
        raise CorruptFileError(f"{path.name}: the E57 file cannot be opened ({short(exc)}); it is damaged or not E57.") from exc
    parts = []
    total = 0
    try:
        n_scans = e57.scan_count
        if n_scans == 0:
            raise EmptyCloudError(f"{path.name} is a valid E57 file but holds no scan.")
        for index in range(n_scans):
            # Colour and intensity are not needed; asking only for coordinates also means a scan
            # whose colour fields are unreadable (other writers' extensions) still reads.
            data = e57.read_scan(index, ignore_missing_fields=True, transform=True)
            xyz = np.column_stack([data["cartesianX"], data["cartesianY"], data["cartesianZ"]]).astype(np.float64)
            total += int(e57.get_header(index).point_count)
            parts.append(xyz)
    except EmptyCloudError:
        raise
    except Exception as exc:
        raise CorruptFileError(f"{path.name}: reading the E57 scans failed ({short(exc)}); the file is damaged.") from exc
    finally:
        try:
            e57.close()
        except Exception:  # closing a half-read file may fail again; the first error matters
            pass
    points = np.concatenate(parts) if len(parts) > 1 else parts[0]
    invalid = total - len(points)
    meta = CloudMetadata(
        source_format="e57",
        point_count=total,
        dropped_invalid=max(invalid, 0),  # points flagged invalid by the scanner
        extra={"scans": n_scans},
    )
    return points, meta
