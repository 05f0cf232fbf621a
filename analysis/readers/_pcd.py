"""PCD (Point Cloud Library): ascii, binary and binary_compressed; organised clouds keep their
NaN placeholders until the common step drops (and counts) them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, UnsupportedFormatError
from analysis.readers._common import CloudMetadata
from analysis.readers._ascii import parse_numeric_lines

_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")


def looks_like_pcd(head: bytes) -> bool:
    text = head.decode("latin-1")
    return "\nFIELDS " in "\n" + text and ("\nDATA " in text or "\nPOINTS " in text)


def _header(path: Path):
    hdr: dict[str, list[str]] = {}
    with open(path, "rb") as fh:
        while True:
            raw = fh.readline()
            if not raw:
                raise CorruptFileError(f"{path.name}: the PCD header has no DATA line.")
            line = raw.decode("latin-1").strip()
            if not line or line.startswith("#"):
                continue
            words = line.split()
            if words[0] not in _KEYS:
                raise CorruptFileError(f"{path.name}: unexpected PCD header line {line!r}.")
            hdr[words[0]] = words[1:]
            if words[0] == "DATA":
                return hdr, fh.tell()


def read_pcd(path: Path, *, chunk_points: int) -> tuple[np.ndarray, CloudMetadata]:
    name = path.name
    hdr, start = _header(path)
    fields = hdr.get("FIELDS", [])
    for axis in "xyz":
        if axis not in fields:
            raise UnsupportedFormatError(f"{name}: the PCD file has no {axis} field.")
    n_f = len(fields)
    sizes = [int(s) for s in hdr.get("SIZE", ["4"] * n_f)]
    types = hdr.get("TYPE", ["F"] * n_f)
    counts = [int(c) for c in hdr.get("COUNT", ["1"] * n_f)]
    if not (len(sizes) == len(types) == len(counts) == n_f):
        raise CorruptFileError(f"{name}: FIELDS, SIZE, TYPE and COUNT of the PCD header disagree in length.")
    width = int(hdr.get("WIDTH", ["0"])[0])
    height = int(hdr.get("HEIGHT", ["1"])[0])
    n = int(hdr.get("POINTS", [str(width * height)])[0])
    if n == 0:
        raise EmptyCloudError(f"{name} is a valid PCD file but holds 0 points.")
    data = hdr["DATA"][0].lower() if hdr.get("DATA") else ""
    kind = {"F": "f", "I": "i", "U": "u"}
    try:
        dtypes = [np.dtype(f"<{kind[t]}{s}") for t, s in zip(types, sizes)]
    except (KeyError, TypeError) as exc:
        raise CorruptFileError(f"{name}: unknown PCD field type/size ({exc}).") from exc
    # column offsets (in values, for ascii) of x, y, z
    col_of = {}
    col = 0
    for f, c in zip(fields, counts):
        col_of[f] = col
        col += c
    meta = CloudMetadata(source_format="pcd", point_count=n, extra={"pcd_data": data, "width": width, "height": height})
    size = path.stat().st_size
    if data == "ascii":
        if n * 6 > size - start + 6:
            raise CorruptFileError(f"{name} is truncated: it announces {n} points but has only {size} bytes.")
        with open(path, "rb") as fh:
            fh.seek(start)
            pts = parse_numeric_lines(fh, n, [col_of[a] for a in "xyz"], name=name, chunk_lines=chunk_points)
        return pts, meta
    rec = np.dtype([(f"{f}_{i}" if c > 1 else f, (dt, (c,)) if c > 1 else dt) for i, (f, dt, c) in enumerate(zip(fields, dtypes, counts))])
    if data == "binary":
        need = start + n * rec.itemsize
        if need > size:
            raise CorruptFileError(f"{name} is truncated: {n} points need {need} bytes, the file has {size}.")
        arr = np.memmap(path, dtype=rec, mode="r", offset=start, shape=(n,))
        out = np.empty((n, 3), dtype=np.float64)
        for k, axis in enumerate("xyz"):
            out[:, k] = arr[axis]
        del arr
        return out, meta
    if data == "binary_compressed":
        return _read_compressed(path, start, n, fields, dtypes, counts), meta
    raise UnsupportedFormatError(f"{name}: PCD DATA type {data!r} is not ascii, binary or binary_compressed.")


def _read_compressed(path: Path, start: int, n: int, fields, dtypes, counts) -> np.ndarray:
    """binary_compressed: uint32 compressed size, uint32 raw size, then LZF data whose raw
    layout is field after field (all x, then all y, ...)."""
    with open(path, "rb") as fh:
        fh.seek(start)
        sizes = np.frombuffer(fh.read(8), dtype="<u4")
        if len(sizes) < 2:
            raise CorruptFileError(f"{path.name}: the compressed PCD block is missing.")
        comp, raw = int(sizes[0]), int(sizes[1])
        payload = fh.read(comp)
    expected = sum(n * dt.itemsize * c for dt, c in zip(dtypes, counts))
    if len(payload) < comp or raw != expected:
        raise CorruptFileError(
            f"{path.name}: the compressed PCD block is truncated or its size ({raw}) disagrees with the header ({expected})."
        )
    fast = _open3d_xyz(path, n)
    if fast is not None:
        return fast
    buf = lzf_decompress(payload, raw, name=path.name)  # names the damage when open3d fails
    out = np.empty((n, 3), dtype=np.float64)
    offset = 0
    for f, dt, c in zip(fields, dtypes, counts):
        nbytes = n * dt.itemsize * c
        if f in ("x", "y", "z"):
            out[:, "xyz".index(f)] = np.frombuffer(buf, dtype=dt, count=n, offset=offset)
        offset += nbytes
    return out


def _open3d_xyz(path: Path, n: int) -> np.ndarray | None:
    """open3d's C++ PCD reader (LZF included), NaNs kept; None when it fails or disagrees."""
    try:
        import open3d as o3d

        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        pc = o3d.io.read_point_cloud(str(path), format="pcd", remove_nan_points=False, remove_infinite_points=False)
        pts = np.asarray(pc.points, dtype=np.float64)
    except Exception:  # open3d missing or refusing: the pure-Python decoder follows
        return None
    return pts if pts.shape == (n, 3) else None


def lzf_decompress(data: bytes, out_size: int, *, name: str = "file") -> bytes:
    """Decode an LZF stream (liblzf format, as PCL writes it) into ``out_size`` bytes.

    LZF is a byte-sequential format, so this loops over tokens (not points): a literal run
    copies up to 32 bytes, a back-reference copies from earlier output. The fast path is
    open3d's reader; this is its reference (the tests compare both) and the fallback that
    names the damage in a corrupt file.
    """
    out = bytearray(out_size)
    ip = op = 0
    n_in = len(data)
    try:
        while ip < n_in:
            ctrl = data[ip]
            ip += 1
            if ctrl < 32:
                length = ctrl + 1
                out[op : op + length] = data[ip : ip + length]
                ip += length
                op += length
            else:
                length = ctrl >> 5
                ref = op - ((ctrl & 0x1F) << 8) - 1
                if length == 7:
                    length += data[ip]
                    ip += 1
                ref -= data[ip]
                ip += 1
                length += 2
                if ref < 0:
                    raise ValueError("back-reference before the start")
                if ref + length <= op:
                    out[op : op + length] = out[ref : ref + length]
                else:  # overlapping copy: repeat the pattern byte by byte
                    for k in range(length):
                        out[op + k] = out[ref + k]
                op += length
    except (IndexError, ValueError) as exc:
        raise CorruptFileError(f"{name}: the compressed PCD data is corrupt ({exc}).") from exc
    if op != out_size:
        raise CorruptFileError(f"{name}: the compressed PCD data decodes to {op} bytes, {out_size} expected.")
    return bytes(out)
