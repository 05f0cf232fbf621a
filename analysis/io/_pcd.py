"""PCD (Point Cloud Library): ascii, binary and binary_compressed; organised clouds hand their
NaN placeholders to the sink, which drops (and counts) them."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from analysis.errors import CorruptFileError, EmptyCloudError, UnsupportedFormatError
from analysis.io._ascii import parse_numeric_lines, read_line
from analysis.io._common import DEFAULT_MAX_POINTS, CloudMetadata, check_count

_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
# A PCL header has its ten keys and a few comments.
MAX_HEADER_LINES = 64
# PCL's widest point types (a VFH signature: one field of COUNT 308) stay far below these.
MAX_FIELDS, MAX_FIELD_COUNT, MAX_RECORD_BYTES = 256, 4096, 1 << 20
# LZF's best case is a 3-byte back-reference that copies 264 bytes: 88 raw bytes per
# compressed byte at most, so a raw size beyond that is a lie.
LZF_MAX_RATIO = 88
_DTYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("I", 1): "<i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
    ("U", 1): "<u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
}


def looks_like_pcd(head: bytes) -> bool:
    text = head.decode("latin-1")
    return "\nFIELDS " in "\n" + text and ("\nDATA " in text or "\nPOINTS " in text)


def _header(path: Path):
    hdr: dict[str, list[str]] = {}
    with open(path, "rb") as fh:
        for line_no in range(1, MAX_HEADER_LINES + 1):
            raw = read_line(fh, path.name, line_no, max_cols=MAX_FIELDS)
            if not raw:
                raise CorruptFileError(f"{path.name}: the PCD header has no DATA line.")
            line = raw.decode("latin-1").strip()
            if not line or line.startswith("#"):
                continue
            words = line.split()
            if words[0] not in _KEYS:
                raise CorruptFileError(f"{path.name}: unexpected PCD header line {line[:80]!r}.")
            hdr[words[0]] = words[1:]
            if words[0] == "DATA":
                return hdr, fh.tell()
    raise CorruptFileError(f"{path.name}: the PCD header has no DATA line in its first {MAX_HEADER_LINES} lines.")


def _ints(name: str, hdr: dict, key: str, default: list[str]) -> list[int]:
    words = hdr.get(key) or default
    if not all(w.isascii() and w.isdigit() and len(w) <= 19 for w in words):
        raise CorruptFileError(f"{name}: the PCD header's {key} must be whole numbers, got {' '.join(words)[:80]!r}.")
    return [int(w) for w in words]


def _layout(name: str, hdr: dict):
    """(fields, dtypes, counts, points) of the header, every field checked."""
    fields = hdr.get("FIELDS", [])
    if not 1 <= len(fields) <= MAX_FIELDS or len(set(fields)) != len(fields):
        raise CorruptFileError(f"{name}: the PCD header's FIELDS must name 1 to {MAX_FIELDS} distinct fields.")
    for axis in "xyz":
        if axis not in fields:
            raise UnsupportedFormatError(f"{name}: the PCD file has no {axis} field.")
    n_f = len(fields)
    sizes = _ints(name, hdr, "SIZE", ["4"] * n_f)
    types = hdr.get("TYPE") or ["F"] * n_f
    counts = _ints(name, hdr, "COUNT", ["1"] * n_f)
    if not (len(sizes) == len(types) == len(counts) == n_f):
        raise CorruptFileError(f"{name}: FIELDS, SIZE, TYPE and COUNT of the PCD header disagree in length.")
    if any(not 1 <= c <= MAX_FIELD_COUNT for c in counts):
        raise CorruptFileError(f"{name}: a PCD COUNT is outside 1..{MAX_FIELD_COUNT}.")
    if any(counts[fields.index(axis)] != 1 for axis in "xyz"):
        raise CorruptFileError(f"{name}: the PCD fields x, y and z must have COUNT 1.")
    try:
        dtypes = [np.dtype(_DTYPES[(t, s)]) for t, s in zip(types, sizes)]
    except KeyError as exc:
        raise CorruptFileError(
            f"{name}: unknown PCD field type/size {exc.args[0]} (TYPE F/I/U with SIZE 1, 2, 4 or 8)."
        ) from exc
    if sum(dt.itemsize * c for dt, c in zip(dtypes, counts)) > MAX_RECORD_BYTES:
        raise CorruptFileError(f"{name}: the PCD header describes points of more than {MAX_RECORD_BYTES} bytes.")
    width = _ints(name, hdr, "WIDTH", ["0"])[0]
    height = _ints(name, hdr, "HEIGHT", ["1"])[0]
    n = _ints(name, hdr, "POINTS", [str(width * height)])[0]
    return fields, dtypes, counts, n, width, height


def read_pcd(path: Path, sink, *, chunk_points: int, max_points: int = DEFAULT_MAX_POINTS) -> CloudMetadata:
    """x, y, z handed to ``sink`` in blocks (ascii, binary) or at once (binary_compressed:
    the LZF block decodes as a whole). NaN placeholders of organised clouds go to the sink
    as they are: it drops and counts them."""
    name = path.name
    hdr, start = _header(path)
    fields, dtypes, counts, n, width, height = _layout(name, hdr)
    if n == 0:
        raise EmptyCloudError(f"{name} is a valid PCD file but holds 0 points.")
    data = hdr["DATA"][0].lower() if hdr.get("DATA") else ""
    col_of, col = {}, 0  # column offsets (in values, for ascii) of x, y, z
    for f, c in zip(fields, counts):
        col_of[f] = col
        col += c
    meta = CloudMetadata(source_format="pcd", point_count=n, extra={"pcd_data": data, "width": width, "height": height})
    sink.begin(n)
    size = path.stat().st_size
    rec = np.dtype(
        [
            (f"{f}_{i}" if c > 1 else f, (dt, (c,)) if c > 1 else dt)
            for i, (f, dt, c) in enumerate(zip(fields, dtypes, counts))
        ]
    )
    if data == "ascii":
        # a value is one character and a separator at least
        check_count(name, "POINTS", n, max_points, room=size - start + 1, per_point=2 * col)
        with open(path, "rb") as fh:
            fh.seek(start)
            parse_numeric_lines(
                fh, n, [col_of[a] for a in "xyz"], name=name, max_cols=col, max_points=max_points, sink=sink
            )
        return meta
    if data == "binary":
        check_count(name, "POINTS", n, max_points, room=size - start, per_point=rec.itemsize)
        arr = np.memmap(path, dtype=rec, mode="r", offset=start, shape=(n,))
        step = max(1, chunk_points)
        out = np.empty((min(n, step), 3), dtype=np.float64)
        with np.errstate(invalid="ignore"):  # NaN placeholders: the sink drops and counts them
            for s0 in range(0, n, step):
                block = arr[s0 : s0 + step]
                for k, axis in enumerate("xyz"):
                    out[: len(block), k] = block[axis]
                sink.add_xyz(out[: len(block)])
        del arr
        return meta
    if data == "binary_compressed":
        sink.add_xyz(_read_compressed(path, start, n, fields, dtypes, counts, max_points))
        return meta
    raise UnsupportedFormatError(f"{name}: PCD DATA type {data!r} is not ascii, binary or binary_compressed.")


def _read_compressed(path: Path, start: int, n: int, fields, dtypes, counts, max_points: int) -> np.ndarray:
    """binary_compressed: uint32 compressed size, uint32 raw size, then LZF data whose raw
    layout is field after field (all x, then all y, ...). Both sizes are checked against the
    file and against each other before anything is allocated."""
    name, size = path.name, path.stat().st_size
    with open(path, "rb") as fh:
        fh.seek(start)
        sizes = fh.read(8)
        if len(sizes) < 8:
            raise CorruptFileError(f"{name}: the compressed PCD block is missing.")
        comp, raw = struct.unpack("<II", sizes)
        if comp > size - start - 8:
            raise CorruptFileError(
                f"{name}: the compressed PCD block's compressed size field says {comp:,} bytes, "
                f"but the file has {max(size - start - 8, 0):,} after the header: it is truncated."
            )
        record = sum(dt.itemsize * c for dt, c in zip(dtypes, counts))
        if raw != n * record:
            raise CorruptFileError(
                f"{name}: the compressed PCD block's uncompressed size field ({raw:,} bytes) "
                f"disagrees with the header's POINTS ({n:,} points of {record} bytes)."
            )
        check_count(name, "POINTS", n, max_points, room=comp, per_point=record / LZF_MAX_RATIO)
        payload = fh.read(comp)
    fast = _open3d_xyz(path, n)
    if fast is not None:
        return fast
    buf = lzf_decompress(payload, raw, name=name)  # names the damage when open3d fails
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
        import open3d as o3d  # optional heavy dependency (C++ LZF); the pure-Python decoder is the fallback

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
                if ip + length > n_in or op + length > out_size:
                    raise ValueError(f"a literal run of {length} bytes at input byte {ip} runs past the end")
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
                if ref < 0 or op + length > out_size:
                    raise ValueError(f"a back-reference at input byte {ip} points outside the output")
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
