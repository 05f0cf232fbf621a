"""Readers on the shared real files (their quirks) and on files written here."""

from __future__ import annotations

import re
import struct
import time
from pathlib import Path

import hostile_files as hf
import numpy as np
import pye57
import pytest

from analysis.errors import CorruptFileError, EmptyCloudError, InputError, TooManyPointsError, UnsupportedFormatError
from analysis.io import ArraySink, _ascii, _e57, read_cloud, sniff_format
from analysis.io import _pcd as pcd_reader
from analysis.io._ascii import parse_numeric_lines
from analysis.pipeline import analyze
from analysis.simulate.synthetic import write_cloud

# file -> (format, points returned, points in the file)
REAL = {
    "laspy_simple.laz": ("laz", 1065, 1065),
    "laspy_simple1_4.las": ("las", 22600, 22600),
    "laspy_1_4_w_evlr.laz": ("laz", 1000, 1000),
    "laspy_fullwave.laz": ("laz", 10750, 10750),
    "laspy_simple.copc.laz": ("laz", 1065, 1065),
    "pdal_data.xyz": ("xyz", 400, 400),
    "pdal_test.pts": ("pts", 19, 19),
    "pdal_simple_text.ply": ("ply", 3, 3),
    "pyransac3d_caixa.ply": ("ply", 46370, 46370),
    "pcl_lamppost.pcd": ("pcd", 1771, 1771),
    "pcl_milk.pcd": ("pcd", 13704, 13704),
    "pcl_table_scene_mug_stereo_textured.pcd": ("pcd", 209280, 307200),
    "pye57_pumpAVisualReferenceImage.e57": ("e57", 155201, 155201),
    "libe57td_ColourRepresentation.e57": ("e57", 153, 153),
    "e57rs_tiny_spherical.e57": ("e57", 180, 360),
}


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_files(real_clouds, name):
    fmt, n, total = REAL[name]
    c = read_cloud(real_clouds / name)
    assert c.metadata.source_format == fmt
    assert len(c.points) == n
    assert c.metadata.point_count == total
    assert c.metadata.point_count == n + c.metadata.dropped_nonfinite + c.metadata.dropped_invalid
    assert c.points.dtype == np.float64 and c.points.shape == (n, 3) and c.points.flags.c_contiguous
    assert np.isfinite(c.points).all()


def test_real_crs(real_clouds):
    assert read_cloud(real_clouds / "laspy_simple1_4.las").metadata.horizontal_unit == "degree"
    m = read_cloud(real_clouds / "laspy_1_4_w_evlr.laz").metadata
    assert m.crs == "EPSG:2903" and m.horizontal_unit == "US survey foot"
    assert read_cloud(real_clouds / "laspy_simple.copc.laz").metadata.crs == "EPSG:2991"


def test_spherical_e57_is_converted(real_clouds):
    c = read_cloud(real_clouds / "e57rs_tiny_spherical.e57")
    # every range in that file is 1 m
    assert np.allclose(np.linalg.norm(c.points, axis=1), 1.0)


@pytest.mark.parametrize(
    "name,error,words",
    [
        ("pdal_no-points.las", EmptyCloudError, "0 points"),
        ("libe57td_bad-crc.e57", CorruptFileError, "checksum"),
    ],
)
def test_real_bad_files(real_clouds, name, error, words):
    with pytest.raises(error, match=words) as exc:
        read_cloud(real_clouds / name)
    assert "\n" not in str(exc.value)


def test_degrees_are_refused_by_the_analysis(real_clouds):

    with pytest.raises(InputError, match="metres"):
        analyze(read_cloud(real_clouds / "laspy_simple1_4.las"))


@pytest.fixture
def pts():
    return np.random.default_rng(1).uniform(-5, 5, (1000, 3)) + [582000.123, 6061000.456, 120.0]


@pytest.mark.parametrize("suffix", [".las", ".laz", ".ply"])
def test_roundtrip(tmp_path, pts, suffix):
    path = write_cloud(pts, tmp_path / f"c{suffix}")
    c = read_cloud(path)
    assert len(c.points) == 1000
    assert np.allclose(c.points, pts, atol=0.0006 if suffix != ".ply" else 0)


def _ply(tmp_path, fmt, body: bytes, props=("double x", "double y", "double z"), n=4, extra_header=""):
    head = (
        f"ply \nformat {fmt} 1.0\n{extra_header}element vertex {n}\n"
        + "".join(f"property {p}\n" for p in props)
        + "end_header\n"
    )
    path = tmp_path / "t.ply"
    path.write_bytes(head.encode() + body)
    return path


def test_ply_types_and_endianness(tmp_path):
    rec = np.zeros(4, dtype=[("x", ">f4"), ("y", ">f4"), ("z", ">f4"), ("i", ">u2")])
    rec["x"], rec["y"], rec["z"] = [1, 2, 3, 4], [5, 6, 7, 8], [9, 10, 11, 12]
    path = _ply(tmp_path, "binary_big_endian", rec.tobytes(), ("float x", "float y", "float z", "ushort i"))
    c = read_cloud(path)
    assert np.allclose(c.points[:, 0], [1, 2, 3, 4]) and np.allclose(c.points[:, 2], [9, 10, 11, 12])


def test_ply_ascii_with_faces(tmp_path):
    body = b"0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n"
    path = _ply(tmp_path, "ascii", body, extra_header="comment made by hand \n")
    path.write_bytes(
        path.read_bytes().replace(b"end_header", b"element face 1\nproperty list uchar int vertex_indices\nend_header")
    )
    assert len(read_cloud(path).points) == 4


def test_ply_header_claiming_1e12_points(tmp_path):
    path = _ply(tmp_path, "binary_little_endian", np.zeros(12).tobytes(), n=10**12)
    with pytest.raises(CorruptFileError, match="truncated"):
        read_cloud(path)


def test_ply_truncated(tmp_path):
    path = _ply(tmp_path, "binary_little_endian", np.zeros(9).tobytes(), n=4)
    with pytest.raises(CorruptFileError, match="truncated"):
        read_cloud(path)


def test_ply_truncated_ascii(tmp_path):
    path = _ply(tmp_path, "ascii", b"0 0 0\n1 1 1\n", n=4)
    with pytest.raises(CorruptFileError, match="truncated"):
        read_cloud(path)


def test_ply_without_xyz(tmp_path):
    path = _ply(tmp_path, "ascii", b"1\n2\n", props=("float a",), n=2)
    with pytest.raises(UnsupportedFormatError, match="x/y/z"):
        read_cloud(path)


def _pcd(tmp_path, data: str, body: bytes, n: int, organised=False):
    w, h = (n // 2, 2) if organised else (n, 1)
    head = (
        f"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
        f"WIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {data}\n"
    )
    path = tmp_path / "t.pcd"
    path.write_bytes(head.encode() + body)
    return path


def test_pcd_ascii_and_binary_with_nans(tmp_path):
    p = _pcd(tmp_path, "ascii", b"1 2 3 0\nnan nan nan 0\n4 5 6 7\n7 8 9 1\n", 4, organised=True)
    c = read_cloud(p)
    assert len(c.points) == 3 and c.metadata.dropped_nonfinite == 1 and c.metadata.point_count == 4
    rec = np.zeros(4, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"] = [1, np.nan, 3, 4]
    p = _pcd(tmp_path, "binary", rec.tobytes(), 4)
    c = read_cloud(p)
    assert len(c.points) == 3 and c.metadata.dropped_nonfinite == 1


def test_pcd_compressed_corrupt(tmp_path):
    p = _pcd(tmp_path, "binary_compressed", struct.pack("<II", 10, 64) + b"\x1f" * 10, 4)
    with pytest.raises(CorruptFileError):
        read_cloud(p)


@pytest.mark.parametrize(
    "text,n",
    [
        ("x,y,z,intensity\n1,2,3,4\n4,5,6,7\n", 2),
        ("3\n1 2 3 10 20 30 40\n4 5 6 1 2 3 4\n7 8 9 1 2 3 4\n", 3),
        ("1;2;3\n4;5;6\n", 2),
        ("# comment\n1\t2\t3\n4\t5\t6\n", 2),
    ],
)
def test_text_dialects(tmp_path, text, n):
    p = tmp_path / "c.txt"
    p.write_text(text)
    assert sniff_format(p) == "xyz"
    assert len(read_cloud(p).points) == n


def test_format_sniffed_from_content_not_extension(tmp_path, pts):
    p = write_cloud(pts, tmp_path / "c.laz")
    renamed = tmp_path / "scan.xyz"
    p.rename(renamed)
    assert sniff_format(renamed) == "las"
    assert len(read_cloud(renamed).points) == 1000


def test_random_bytes_named_las(tmp_path):
    p = tmp_path / "x.las"
    p.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(UnsupportedFormatError, match="not a point cloud format"):
        read_cloud(p)


def test_empty_file(tmp_path):
    p = tmp_path / "e.ply"
    p.write_bytes(b"")
    with pytest.raises(EmptyCloudError, match="empty"):
        read_cloud(p)


def test_nan_filled_cloud(tmp_path):
    p = tmp_path / "n.xyz"
    p.write_text("nan nan nan\nnan nan nan\n")
    with pytest.raises(EmptyCloudError, match="finite"):
        read_cloud(p)


def test_truncated_laz(tmp_path, pts):
    p = write_cloud(np.repeat(pts, 100, axis=0), tmp_path / "c.laz")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError):
        read_cloud(p)


def test_truncated_las(tmp_path, pts):
    p = write_cloud(pts, tmp_path / "c.las")
    data = p.read_bytes()
    p.write_bytes(data[: len(data) - 500])
    with pytest.raises(CorruptFileError, match="truncated"):
        read_cloud(p)


def test_chunked_read_equals_whole(tmp_path, pts):
    p = write_cloud(pts, tmp_path / "c.laz")
    assert np.array_equal(read_cloud(p, chunk_points=77).points, read_cloud(p).points)
    q = write_cloud(pts, tmp_path / "c.ply")
    assert np.array_equal(read_cloud(q, chunk_points=77).points, read_cloud(q).points)


@pytest.mark.parametrize("name", ["pcl_milk.pcd", "pcl_table_scene_mug_stereo_textured.pcd"])
def test_compressed_pcd_fast_path_equals_reference_decoder(real_clouds, name):

    path = real_clouds / name
    hdr, start = pcd_reader._header(path)
    fields = hdr["FIELDS"]
    dtypes = [np.dtype(f"<{ {'F': 'f', 'I': 'i', 'U': 'u'}[t] }{s}") for t, s in zip(hdr["TYPE"], hdr["SIZE"])]
    counts = [int(c) for c in hdr["COUNT"]]
    n = int(hdr["POINTS"][0])
    fast = pcd_reader._open3d_xyz(path, n)
    with open(path, "rb") as fh:
        fh.seek(start)
        comp, raw = struct.unpack("<II", fh.read(8))
        buf = pcd_reader.lzf_decompress(fh.read(comp), raw)
    ref = np.empty((n, 3))
    off = 0
    for f, dt, c in zip(fields, dtypes, counts):
        if f in "xyz":
            ref[:, "xyz".index(f)] = np.frombuffer(buf, dtype=dt, count=n, offset=off)
        off += n * dt.itemsize * c
    assert fast is not None
    assert np.array_equal(np.isnan(fast), np.isnan(ref))
    assert np.array_equal(fast[np.isfinite(fast)], ref[np.isfinite(ref)])


# --- hostile files: refused in bounded time and memory, the lying field named ----
def _peak_mb_of(fn) -> tuple[float, BaseException | None]:
    """Run ``fn``; (growth of this process's VmHWM in MB, its exception)."""

    def field(name):
        return int(next(l for l in Path("/proc/self/status").read_text().splitlines() if l.startswith(name)).split()[1])

    Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS
    rest = field("VmRSS:")
    try:
        fn()
        err = None
    except BaseException as exc:  # returned to the caller
        err = exc
    return (field("VmHWM:") - rest) / 1024, err


@pytest.mark.serial
@pytest.mark.parametrize("tokens", [24, 34, 200])
def test_backtracking_text_is_linear(tmp_path, tokens):

    path = hf.backtracking_text(tmp_path, tokens)
    t0 = time.perf_counter()
    with pytest.raises(UnsupportedFormatError):
        read_cloud(path)
    assert time.perf_counter() - t0 < 0.05


@pytest.mark.serial
@pytest.mark.parametrize(
    "make,error,words",
    [
        ("long_line", CorruptFileError, r"line 1 is 54 MB long; a point row has 3 to 30 numbers"),
        ("wide_csv", CorruptFileError, r"line 1 is 2\.0 MB long; a point row has 3 to 30 numbers"),
        ("lying_pcd", CorruptFileError, r"compressed size field says 600,000,000 bytes"),
        ("laz_claiming", CorruptFileError, r"number_of_point_records says 4,000,000,000 points"),
        (
            "las14_claiming",
            CorruptFileError,
            r"number_of_point_records \(64-bit, LAS 1\.4\) says 4,611,686,018,427,387,904",
        ),
    ],
)
def test_hostile_files_fail_at_once_with_the_field_named(tmp_path, make, error, words):

    path = getattr(hf, make)(tmp_path)
    t0 = time.perf_counter()
    mb, err = _peak_mb_of(lambda: read_cloud(path))
    assert isinstance(err, error) and re.search(words, err.message), err
    assert time.perf_counter() - t0 < 1.0 and mb < 64, (mb, time.perf_counter() - t0)


def test_point_cap_is_refused_before_allocation(tmp_path, pts):

    path = write_cloud(pts, tmp_path / "c.las")
    with pytest.raises(TooManyPointsError, match="more than the 999 one analysis takes"):
        read_cloud(path, max_points=999)
    text = tmp_path / "c.xyz"
    text.write_text("1 2 3\n" * 1000)
    with pytest.raises(TooManyPointsError, match="more than 999 points"):
        read_cloud(text, max_points=999)


def test_text_rows_with_long_lines_later_in_the_file(tmp_path):
    p = tmp_path / "c.xyz"
    p.write_bytes(b"1 2 3\n" * 1000 + b"4 5 6 " * 2000 + b"\n" + b"7 8 9\n")
    with pytest.raises(CorruptFileError, match="line 1001 is 12 KiB long"):
        read_cloud(p)


def test_text_blocks_equal_one_parse(tmp_path):
    """Block boundaries (small blocks here) change nothing: comments, blank lines, CRLF."""

    rng = np.random.default_rng(3)
    rows = [f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in rng.uniform(-9, 9, (500, 3))]
    text = "\r\n".join(rows[:200]) + "\n\n# a comment\n" + "\n".join(rows[200:]) + "\n"
    p = tmp_path / "c.xyz"
    p.write_text(text)
    sink = ArraySink()
    with open(p, "rb") as fh:
        parse_numeric_lines(fh, None, (0, 1, 2), name="c", block_bytes=97, sink=sink)
    small = sink.array()
    assert np.array_equal(small, read_cloud(p).points)
    assert np.allclose(small, [[float(v) for v in r.split()] for r in rows], atol=1e-4)


HEADER_LIMITS = {
    "ply-2000-properties": (
        "h.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\n" + b"property float a\n" * 2000 + b"end_header\n",
        "more than 1024 properties",
    ),
    "ply-40-digit-count": (
        "h.ply",
        b"ply\nformat ascii 1.0\nelement vertex " + b"9" * 40 + b"\nend_header\n",
        "malformed PLY element",
    ),
    "pcd-superscript-width": (
        "h.pcd",
        b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH \xb2\nPOINTS 1\nDATA ascii\n1 2 3\n",
        "WIDTH must be whole numbers",
    ),
}


@pytest.mark.parametrize("case", HEADER_LIMITS)
def test_ply_and_pcd_header_limits(tmp_path, case):
    name, data, match = HEADER_LIMITS[case]
    (tmp_path / name).write_bytes(data)
    with pytest.raises(CorruptFileError, match=match):
        read_cloud(tmp_path / name)


def test_e57_lying_record_count_and_dtd(tmp_path):

    path = tmp_path / "s.e57"
    e57 = pye57.E57(str(path), mode="w")
    xyz = np.random.default_rng(0).uniform(0, 1, (200, 3))
    e57.write_scan_raw({"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2]})
    e57.close()
    data = path.read_bytes()
    assert len(read_cloud(path).points) == 200
    # the same length, and the same place relative to the page checksums: less indentation
    lying = data.replace(b'recordCount="200">\n        <', b'recordCount="900000000">\n  <', 1)
    assert lying != data and len(lying) == len(data)
    path.write_bytes(lying)
    with pytest.raises(CorruptFileError, match="recordCount of scan 0 says 900,000,000 points"):
        _e57.check_scans(path, 10**9)
    path.write_bytes(
        data.replace(b'<?xml version="1.0" encoding="UTF-8"?>', b'<!DOCTYPE e [<!ENTITY a "x">]>'.ljust(38))
    )
    with pytest.raises(CorruptFileError, match="DTD"):
        read_cloud(path)


# --- the text readers' compiled fast path (analysis.io._rows) --------------------------------
def _numpy_rows(text: str, cols, delimiter, max_rows=None):
    """numpy's reading of the rows (the readers' own numpy path, which the fast path stands in for)."""
    return _ascii._numpy_rows(text.encode("utf-8"), list(cols), delimiter, max_rows, "rows.txt", 1)


def _fast_rows(text: str, cols, delimiter, max_rows=None):
    from analysis.io._rows import plain_rows

    block = text.encode("utf-8")
    return plain_rows(block, np.flatnonzero(np.frombuffer(block, dtype=np.uint8) == 10), cols, delimiter, max_rows)


@pytest.mark.parametrize("fmt", ["%.3f", "%.6f", "%.9f", "%g", "%.15g", "%e", "%.12e", "%d"])
def test_plain_rows_are_numpys_doubles_bit_for_bit(fmt):
    """Exports' number formats, blank- and comma-separated, LF and CRLF, magnitudes 1e-3 to 1e7
    (1e5 at nine decimals: at most 15 significant digits): the compiled parser takes every row
    and gives numpy's doubles exactly (a product by an inexact 10^-k would not)."""
    rng = np.random.default_rng(5)
    top = 5 if fmt == "%.9f" else 7
    for k, (sep, delim, eol) in enumerate(
        [(" ", None, "\n"), ("\t", None, "\r\n"), (",", ",", "\n"), ("; ", ";", "\n")]
    ):
        v = rng.uniform(-1, 1, size=(4000, 5)) * 10.0 ** rng.integers(-2, top + 1, size=(4000, 5))
        v = np.round(v) if fmt == "%d" else v
        text = eol.join(sep.join(fmt % x for x in row) for row in v) + (eol if k % 2 else "")
        got, want = _fast_rows(text, (0, 2, 4), delim), _numpy_rows(text, (0, 2, 4), delim)
        assert got is not None, (fmt, sep)
        assert got.shape == want.shape and np.array_equal(got.view(np.int64), want.view(np.int64)), (fmt, sep)


def test_rows_the_fast_path_takes_numpy_reads_the_same():
    """Random rows mixing plain numbers with what is not (nan, comments, stray bytes, short
    rows, a CR inside a row, 20-digit numbers): whenever the compiled parser takes a block,
    numpy reads it too, to the same doubles; what it declines, numpy parses or refuses."""
    rng = np.random.default_rng(6)
    odd = ["nan", "inf", "#", "#x", "abc", "-", ".", "1e", "1,5", "\u00a0", "1\r", "1\v2", "", "  ", "0x10", "1_0"]
    odd += ["12345678901234567890", "9007199254740993", "1e23", "0.000000000000000000000001", "5e-324", "+3.", ".5"]
    odd += ["9007199254740993e1", "0.9007199254740993", "18446744073709551616", "36893488147419103232e-3"]
    odd += ["0." + "0" * 40 + "1e45", "1e022", "1E+0", "007", "-0", "1..2", "+-1", "\x00"]
    taken = 0
    for _ in range(4000):
        delim = [None, ",", ";"][rng.integers(3)]
        rows = []
        for _ in range(rng.integers(1, 5)):
            toks = [
                f"{rng.normal() * 10.0 ** rng.integers(-3, 7):.{rng.integers(0, 8)}f}"
                if rng.random() < 0.75
                else odd[rng.integers(len(odd))]
                for _ in range(rng.integers(1, 7))
            ]
            rows.append((delim or " ").join(toks) + ("\r" if rng.random() < 0.2 else ""))
        text = "\n".join(rows) + ("\n" if rng.random() < 0.8 else "")
        cols = [(0, 1, 2), (1, 2, 3), (0, 2, 4)][rng.integers(3)]
        got = _fast_rows(text, cols, delim)
        if got is None:
            continue
        taken += 1
        want = _numpy_rows(text, cols, delim)  # raises if numpy refuses what the fast path took
        assert got.shape == want.shape and np.array_equal(got.view(np.int64), want.view(np.int64)), repr(text)
    assert taken > 200


@pytest.mark.parametrize(
    "text",
    [
        "0.9007199254740993 9007.199254740993 3\n",  # a mantissa of 2^53 + 1: not an exact double
        "9007199254740993e1 2 3\n",
        "18446744073709551616 2 3\n",  # 2^64: a uint64 mantissa would wrap to 0
        "-18446.744073709551616E16 1 2\n",
        "0." + "0" * 999 + "1e1001 2 3\n",  # 1e1 written with a thousand fraction digits
        "1e100001 2 3\n",
    ],
)
def test_numbers_beyond_the_fast_path_are_numpys(text):
    """Mantissas beyond 2^53 or 19 digits and exponents the fraction offsets: the fast path
    declines them or gives numpy's doubles (its review found each of these read wrongly)."""
    got, want = _fast_rows(text, (0, 1, 2), None), _numpy_rows(text, (0, 1, 2), None)
    assert got is None or np.array_equal(got.view(np.int64), want.view(np.int64))


def test_a_text_file_with_comments_and_nan_reads_through_numpy(tmp_path):
    """Rows the fast path declines (a comment line, nan) are read by numpy as before."""
    p = tmp_path / "mixed.xyz"
    p.write_text("1.5 2.5 3.5\n# a comment\n4 5 6\nnan 1 2\n")
    sink = ArraySink()
    with open(p, "rb") as fh:
        n = parse_numeric_lines(fh, None, (0, 1, 2), name=p.name, sink=sink)
    assert n == 3 and sink.nonfinite == 1
    assert np.array_equal(sink.array(), [[1.5, 2.5, 3.5], [4, 5, 6]])
