"""Fuzzing the sniffer and every reader with a seeded byte mutator.

10,000 mutations (HBIM_FUZZ_CASES) of small valid files of every format (headers and
bodies: bit flips, "interesting" integers written over header fields, numbers in text
headers replaced, truncation, splices, repeated and over-long lines). Each case is read into
both sinks every reader streams into, an array (read_cloud) and the voxel grid (what an
analysis reads with); it must either parse or raise a typed HBIMError, the same in both,
within 1 s (or 5x the median of its seed's cases, if longer) and with under 256 MB of peak
resident memory above the process's resting size (VmHWM, reset before each case through
/proc/self/clear_refs). Cases
run in two worker processes watched from here, so a crash or a hang in a C library is a
reported failure of its case, not a dead test run.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import random
import re
import resource
import struct
import sys
import tempfile
import time
import traceback
from pathlib import Path

import laspy
import numpy as np
import pye57
import pyproj

from analysis.errors import HBIMError
from analysis.io import read_cloud, sniff_format, stream_cloud
from analysis.prepare.voxel import VoxelGrid

# cases per run: HBIM_FUZZ_CASES (make test runs the default; a longer hunt sets more)
CASES = int(os.environ.get("HBIM_FUZZ_CASES", "10000"))
SEED = int(os.environ.get("HBIM_FUZZ_SEED", "20261212"))
WORKERS = 2
# a case must end within CASE_TIME_S, or within TIME_FACTOR x the median of its seed's cases if
# that is longer (this 2-core machine is shared: a bound at the median's scale would flake)
CASE_TIME_S = 1.0
TIME_FACTOR = 5.0
CASE_MEMORY_MB = 256
GRID_M = 0.01  # the voxel grid of the second sink: the analysis's default cell
MAX_CASE_BYTES = 200_000  # cases stay small: a case's cost is its reader's, not the disk's
HANG_S = 20.0  # a worker silent this long is stuck in a case: it is killed and the case fails
# Room for the worker's own address space; an allocation beyond it is a MemoryError (a failure).
ADDRESS_SPACE_SLACK = 4 << 30
INTERESTING = [
    0,
    1,
    2,
    3,
    7,
    8,
    255,
    256,
    1023,
    1024,
    65535,
    65536,
    2**31 - 1,
    2**31,
    2**32 - 1,
    2**32,
    2**53,
    2**62,
    2**63 - 1,
    2**64 - 1,
]
# Where the binary formats keep their sizes and counts: (offset, width) of the LAS header
# (header size, offset to points, VLR count, format, record length, counts, EVLRs, the first
# VLR's LASzip chunk size and items) and of the E57 header (length, XML offset and length,
# page size). A third of the integer mutations aim at one of them.
FIELDS = {
    ".las": [
        (94, 2),
        (96, 4),
        (100, 4),
        (104, 1),
        (105, 2),
        (107, 4),
        (235, 8),
        (243, 4),
        (247, 8),
        (227 + 54 + 12, 4),
        (227 + 54 + 32, 2),
        (227 + 54 + 36, 2),
        (375 + 54 + 12, 4),
        (375 + 54 + 32, 2),
    ],
    ".e57": [(16, 8), (24, 8), (32, 8), (40, 8)],
}
FIELDS[".laz"] = FIELDS[".las"]
TEXT_NUMBERS = [
    b"0",
    b"-1",
    b"1",
    b"3",
    b"255",
    b"65536",
    b"4294967296",
    b"9" * 19,
    b"9" * 40,
    b"1e308",
    b"-1e308",
    b"nan",
    b"inf",
    b"1.5",
    b"0x10",
    b"",
    b"a",
    b"1" * 5000,
]


# --- seeds ---------------------------------------------------------------------------------
def _lzf_literals(data: bytes) -> bytes:
    """A valid LZF stream made of literal runs only (what the decoder must also accept)."""
    out = bytearray()
    for i in range(0, len(data), 32):
        run = data[i : i + 32]
        out.append(len(run) - 1)
        out += run
    return bytes(out)


def make_seeds(folder: Path) -> list[Path]:
    """Small valid files of every format and dialect the readers take."""
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, (200, 3))
    seeds = []

    def put(name: str, data: bytes) -> None:
        (folder / name).write_bytes(data)
        seeds.append(folder / name)

    for ver, fmt, ext in (("1.2", 3, "las"), ("1.2", 1, "laz"), ("1.4", 6, "las"), ("1.4", 7, "laz")):
        h = laspy.LasHeader(point_format=fmt, version=ver)
        h.scales = [0.001] * 3
        las = laspy.LasData(h)
        las.x, las.y, las.z = pts.T
        las.write(str(folder / f"v{ver}-{fmt}.{ext}"))
        seeds.append(folder / f"v{ver}-{fmt}.{ext}")
    h = laspy.LasHeader(point_format=6, version="1.4")  # a WKT CRS, as scanners' LAS 1.4 files carry
    h.scales = [0.001] * 3
    h.add_crs(pyproj.CRS.from_epsg(3346))
    las = laspy.LasData(h)
    las.x, las.y, las.z = pts.T
    las.write(str(folder / "wkt.las"))
    seeds.append(folder / "wkt.las")
    e57 = pye57.E57(str(folder / "s.e57"), mode="w")
    e57.write_scan_raw({"cartesianX": pts[:, 0], "cartesianY": pts[:, 1], "cartesianZ": pts[:, 2]})
    e57.close()
    seeds.append(folder / "s.e57")
    vert = "element vertex 200\nproperty double x\nproperty double y\nproperty double z\n"
    put(
        "a.ply",
        f"ply\nformat ascii 1.0\ncomment c\n{vert}end_header\n".encode()
        + b"".join(b"%.3f %.3f %.3f\n" % tuple(p) for p in pts),
    )
    put(
        "le.ply",
        f"ply\nformat binary_little_endian 1.0\n{vert}element face 1\nproperty list uchar int v\nend_header\n".encode()
        + pts.astype("<f8").tobytes()
        + b"\x03"
        + np.array([0, 1, 2], "<i4").tobytes(),
    )
    put("be.ply", f"ply\nformat binary_big_endian 1.0\n{vert}end_header\n".encode() + pts.astype(">f8").tobytes())
    put(
        "faces-first.ply",
        f"ply\nformat ascii 1.0\nelement face 2\nproperty list uchar int vertex_indices\n{vert}"
        "end_header\n3 0 1 2\n3 1 2 3\n".encode()
        + b"".join(b"%.3f %.3f %.3f\n" % tuple(p) for p in pts),
    )
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 200\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 200\nDATA {}\n"
    )
    f4 = pts.astype("<f4")
    put("a.pcd", head.format("ascii").encode() + b"".join(b"%.3f %.3f %.3f\n" % tuple(p) for p in pts))
    put("b.pcd", head.format("binary").encode() + f4.tobytes())
    raw = np.ascontiguousarray(f4.T).tobytes()  # binary_compressed: field after field
    comp = _lzf_literals(raw)
    put("c.pcd", head.format("binary_compressed").encode() + struct.pack("<II", len(comp), len(raw)) + comp)
    organised = (
        "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 20\nHEIGHT 10\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 200\nDATA binary\n"
    )
    rec = np.zeros(200, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"], rec["y"], rec["z"] = f4.T
    rec["x"][::7] = np.nan  # organised clouds' placeholders
    put("o.pcd", organised.encode() + rec.tobytes())
    rows = b"".join(b"%.3f %.3f %.3f 12 200\n" % tuple(p) for p in pts)
    put("s.xyz", rows)
    put("c.csv", b"x,y,z,i\n" + rows.replace(b" ", b","))
    put("p.pts", b"200\n" + rows)
    return seeds


# --- mutators ------------------------------------------------------------------------------
def _flip(rnd: random.Random, b: bytearray, lo: int, hi: int) -> None:
    for _ in range(rnd.randint(1, 8)):
        i = rnd.randrange(lo, max(hi, lo + 1)) if hi > lo else 0
        if i < len(b):
            b[i] ^= 1 << rnd.randrange(8)


def _integer(rnd: random.Random, b: bytearray, lo: int, hi: int, fields=()) -> None:
    if fields and rnd.random() < 1 / 3:
        i, width = rnd.choice(fields)
        order = "little"
    else:
        width = rnd.choice((1, 2, 4, 8))
        i = rnd.randrange(lo, max(hi - width, lo + 1))
        order = rnd.choice(("little", "big"))
    value = rnd.choice(INTERESTING) if rnd.random() < 0.8 else rnd.getrandbits(8 * width)
    value = (value - rnd.choice((0, 1))) % (1 << (8 * width))
    if i + width <= len(b):
        b[i : i + width] = value.to_bytes(width, order)


def _text_number(rnd: random.Random, b: bytearray) -> bytearray:
    head = bytes(b[:2048])
    spots = [m.span() for m in re.finditer(rb"[-+]?\d+(?:\.\d+)?", head)]
    if not spots:
        return b
    s, e = rnd.choice(spots)
    return bytearray(b[:s] + rnd.choice(TEXT_NUMBERS) + b[e:])


def _lines(rnd: random.Random, b: bytearray) -> bytearray:
    lines = bytes(b).split(b"\n")
    k = rnd.randrange(len(lines))
    what = rnd.randrange(4)
    times = min(rnd.choice((2, 100, 5000)), MAX_CASE_BYTES // (len(lines[k]) + 1))
    if what == 0:
        lines[k : k + 1] = [lines[k]] * times
    elif what == 1:
        lines[k] = lines[k] * times
    elif what == 2:
        lines[k] = b" ".join([b"11"] * rnd.randint(20, 40)) + b" x"
    else:
        del lines[k]
    return bytearray(b"\n".join(lines))


def mutate(rnd: random.Random, seed: bytes, other: bytes, suffix: str = "") -> bytes:
    """One to three mutations of ``seed`` (a file ending in ``suffix``); ``other`` is another
    seed for splices."""
    b = bytearray(seed)
    header = min(len(b), 512)
    for _ in range(rnd.randint(1, 3)):
        op = rnd.randrange(9)
        if op == 0:
            _flip(rnd, b, 0, header)
        elif op == 1:
            _integer(rnd, b, 0, header, FIELDS.get(suffix, ()))
        elif op == 2:
            _flip(rnd, b, header, len(b))
        elif op == 3 and len(b) > 1:
            b = b[: rnd.randrange(len(b))]
        elif op == 4:
            b += rnd.randbytes(rnd.choice((1, 17, 1000)))
        elif op == 5 and len(b) > 8:
            i, j = sorted(rnd.sample(range(len(b)), 2))
            b[i:i] = b[i:j] * rnd.choice((1, 2, 50))
        elif op == 6:
            b = _text_number(rnd, b)
        elif op == 7:
            b = _lines(rnd, b)
        else:
            cut = rnd.randrange(max(len(b), 1))
            b = b[:cut] + bytearray(other[rnd.randrange(max(len(other), 1)) :])
        if len(b) > MAX_CASE_BYTES:
            b = b[:MAX_CASE_BYTES]
    return bytes(b)


# --- the worker ----------------------------------------------------------------------------
def _status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise KeyError(key)


def _one(path: Path) -> str:
    """The sniffer, then the two sinks every reader streams into: the array (read_cloud) and
    the voxel grid (what an analysis reads with); both must agree on parse or refusal."""
    outcomes = []
    for read in (_as_array, _into_grid):
        try:
            sniff_format(path)
            read(path)
            outcomes.append("parsed")
        except HBIMError as exc:
            assert exc.message and "\n" not in exc.message, repr(exc.message)
            outcomes.append(exc.code)
    assert outcomes[0] == outcomes[1] or "needs_roi" in outcomes, outcomes  # a grid's reach is its own refusal
    return outcomes[0]


def _as_array(path: Path) -> None:
    cloud = read_cloud(path)
    assert cloud.points.ndim == 2 and cloud.points.shape[1] == 3


def _into_grid(path: Path) -> None:
    grid = VoxelGrid(GRID_M)
    meta = stream_cloud(path, grid)
    assert meta.point_count >= 0 and grid.points().shape[1] == 3


def fuzz_worker(conn, seed_paths: list[str], start: int, stop: int, folder: str) -> None:
    """Run cases ``start..stop``; send ("start", i) before each and ("done", i, outcome,
    seconds, MB) after; an exception that is not an HBIMError is sent as the outcome."""
    # open3d (heavy, compressed PCD only) is imported here, in the case workers, before the
    # first case's clock starts, and not by the test process
    import open3d  # noqa: F401

    VoxelGrid(GRID_M).add_xyz(np.zeros((2, 3)))  # the grid's compiled kernels loaded before the clock starts

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (_status_kb("VmSize") * 1024 + ADDRESS_SPACE_SLACK, hard))
    seeds = [Path(p).read_bytes() for p in seed_paths]
    names = [Path(p).name for p in seed_paths]
    for i in range(start, stop):
        rnd = random.Random(SEED * 100_003 + i)
        k = i % len(seeds)
        data = mutate(rnd, seeds[k], seeds[rnd.randrange(len(seeds))], Path(names[k]).suffix)
        path = Path(folder) / f"case{i}-{names[k]}"
        path.write_bytes(data)
        conn.send(("start", i))
        Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS, so the peak is this case's
        rest = _status_kb("VmRSS")
        t0 = time.perf_counter()
        try:
            outcome = _one(path)
        except BaseException as exc:  # a failure to report, whatever it is
            outcome = "EXCEPTION " + "".join(traceback.format_exception_only(type(exc), exc)).strip()[:500]
        seconds = time.perf_counter() - t0
        conn.send(("done", i, outcome, seconds, (_status_kb("VmHWM") - rest) / 1024))
        path.unlink()
    conn.send(("end",))


def run_fuzz(folder: Path, cases: int = CASES) -> tuple[dict, list, float, float]:
    """All cases over ``WORKERS`` watched processes: (outcome counts, failures, slowest s,
    largest MB)."""
    seeds = [str(p) for p in make_seeds(folder)]
    ctx = mp.get_context("spawn")
    todo = [(w * cases // WORKERS, (w + 1) * cases // WORKERS) for w in range(WORKERS)]
    outcomes, failures, slowest, largest, times = {}, [], 0.0, 0.0, {}
    running, heavy = [], []

    def launch(start: int, stop: int) -> None:
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=fuzz_worker, args=(child, seeds, start, stop, str(folder)), daemon=True)
        proc.start()
        child.close()
        running.append({"proc": proc, "conn": parent, "stop": stop, "current": None, "last": time.monotonic()})

    for start, stop in todo:
        launch(start, stop)
    while running:
        for w in list(running):
            msg = None
            if w["conn"].poll(0.05):
                try:
                    msg = w["conn"].recv()
                    w["last"] = time.monotonic()
                except EOFError:  # the worker is gone
                    msg = ("died",)
            if msg and msg[0] == "start":
                w["current"] = msg[1]
            elif msg and msg[0] == "done":
                _, i, outcome, seconds, mb = msg
                w["current"] = None
                slowest, largest = max(slowest, seconds), max(largest, mb)
                heavy.append((seconds, mb, i, outcome[:120]))
                heavy.sort(reverse=True)
                del heavy[8:]
                key = outcome if not outcome.startswith("EXCEPTION") else "EXCEPTION"
                outcomes[key] = outcomes.get(key, 0) + 1
                times.setdefault(i % len(seeds), []).append((seconds, i, outcome))
                if key == "EXCEPTION" or mb > CASE_MEMORY_MB:
                    failures.append((i, outcome, round(seconds, 3), round(mb, 1)))
            elif msg and msg[0] == "end":
                w["proc"].join(5)
                running.remove(w)
            elif (msg and msg[0] == "died") or time.monotonic() - w["last"] > HANG_S:
                stuck = msg is None
                w["proc"].kill()
                w["proc"].join(5)
                running.remove(w)
                i = w["current"]
                failures.append((i, "hang" if stuck else f"crash (exit code {w['proc'].exitcode})", None, None))
                outcomes["crash"] = outcomes.get("crash", 0) + 1
                nxt = (i + 1) if i is not None else w["stop"]
                if nxt < w["stop"]:
                    launch(nxt, w["stop"])
    for per_seed in times.values():  # too slow: beyond CASE_TIME_S and TIME_FACTOR x its seed's median
        bound = max(CASE_TIME_S, TIME_FACTOR * float(np.median([s for s, _, _ in per_seed])))
        failures += [(i, outcome, round(s, 3), None) for s, i, outcome in per_seed if s > bound]
    run_fuzz.heavy = heavy  # the slowest cases, for a look from __main__
    return outcomes, failures, slowest, largest


def test_fuzz_sniffers_and_readers(tmp_path):
    t0 = time.monotonic()
    outcomes, failures, slowest, largest = run_fuzz(tmp_path)
    took = time.monotonic() - t0
    total = sum(outcomes.values())
    print(
        f"\nfuzz: {total} cases in {took:.1f} s; slowest {slowest * 1000:.0f} ms, largest peak +{largest:.0f} MB; "
        f"outcomes {dict(sorted(outcomes.items(), key=lambda kv: -kv[1]))}"
    )
    assert total == CASES
    assert not failures, f"{len(failures)} failing cases (index, outcome, s, MB): {failures[:20]}"
    assert len(outcomes) >= 4  # parsed and several kinds of refusal: the mutator reaches the readers


if __name__ == "__main__":  # a quick look: python tests/test_fuzz_readers.py [cases]
    with tempfile.TemporaryDirectory() as d:
        res = run_fuzz(Path(d), int(sys.argv[1]) if len(sys.argv) > 1 else 1000)
        print(res[0], res[2], res[3])
        for h in run_fuzz.heavy:
            print("slow", h)
        for f in res[1][:40]:
            print(f)
