"""Benchmark of the analysis on synthetic towers stored as a scanner or a merge tool writes them.

Four families of clouds, each written once and cached under ``--out``:

- ``denser``: the demo tower (gediminas, 17 m) scanned ever more densely, LAS 1.2 point
  format 3 (XYZ only filled), in scan order: the wall it covers is fixed, so above the voxel
  grid's fill the time and memory should grow sub-linearly (about 2 points per 1 cm voxel at 10M);
- ``wider``: the same tower scaled up (height and apothems x k) at the 10M cloud's density:
  the points cover k^2 as much wall, so the time should grow linearly;
- ``sparse-shuffled``: what registration and merge tools export: LAS 1.4 point format 7
  (layered LAZ) with intensity, returns, GPS time, RGB, classification, scan angle and point
  source filled, the points in random order, the tower scaled so that there is about one point
  per 1 cm voxel (``SPARSE_DENSITY``): the voxel grid merges almost nothing;
- ``e57``: the 10M ``denser`` tower as 4 scans (one per quadrant of azimuth, as 4 stations
  see it), each in its own scanner frame with its pose (rotation about z and translation),
  written by pye57; its decode is pye57 reading every scan with its pose applied;
- ``pts``: the 10M ``denser`` tower as a PTS text export (Leica Cyclone's: a count line, then
  x y z intensity r g b, coordinates to the millimetre), in scan order; its decode is
  ``np.loadtxt`` of its x, y, z.

Every LAS cloud is written in parts of at most ``PART_POINTS`` points (another seed each), each
part in scan order (columns of azimuth about the tower, bottom to top in a column) as a
terrestrial scanner writes it, not in the generator's order (``sparse-shuffled``: then shuffled).

For each cloud, each in a fresh process as a user starts it, ``--runs`` times (the table
gives the runs' range): ``laspy.read`` of the file (the decode; pye57 for E57, np.loadtxt for PTS),
``hbim-symmetry analyze`` with the true bounds (total wall time with imports, the seconds per
stage from ``--timings``, peak RSS per input point from ``wait4``), the same with
``--segment-bounds auto``, and for the 10M cloud once with ``--voxel-size 0``.

    .venv/bin/python bench/analysis.py [--sizes 1,10,30,100] [--runs 2] \
        [--families denser,wider,sparse-shuffled,e57,pts]

Not a timed test: it prints the table the README shows.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
CLI = [str(Path(sys.executable).with_name("hbim-symmetry"))]

PRESET = "gediminas"
PRESET_POINTS_M = 0.94  # the preset's sampling (2000 pts/m^2 of wall) gives 0.94 M points
BASE_DENSITY = 2000.0
PART_POINTS_M = 10.0  # a cloud is generated and written in parts of at most this many M points
AZIMUTH_BIN_RAD = 0.0005  # scan columns: 0.5 mrad, a TLS's angular step at a few tens of metres
WIDER_BASE_M = 10.0  # the 'wider' family keeps the density of this cloud
# 'sparse-shuffled': a 1 cm-spaced export, about one point per 1 cm voxel of a wall (10^4 per m^2)
SPARSE_DENSITY = 10_000.0
E57_SCANS = 4  # stations, one per quadrant of azimuth
E57_STATION_M = 25.0  # each scan's frame: its station this far from the tower, turned to face it


def _spec(family: str, millions: float):
    """The tower and the density (pts/m^2 of wall) of one bench cloud."""
    from analysis.simulate import synthetic as sy

    spec, _ = sy.preset(PRESET)
    if family in ("denser", "e57", "pts") or (family == "wider" and millions <= WIDER_BASE_M):
        return spec, BASE_DENSITY * millions / PRESET_POINTS_M
    if family == "sparse-shuffled":  # the wall area that holds the points at SPARSE_DENSITY
        k = float(np.sqrt(millions / PRESET_POINTS_M * BASE_DENSITY / SPARSE_DENSITY))
        return _scaled(spec, k), SPARSE_DENSITY
    return _scaled(spec, float(np.sqrt(millions / WIDER_BASE_M))), BASE_DENSITY * WIDER_BASE_M / PRESET_POINTS_M


def _scaled(spec, k: float):
    """The tower with k times its heights, apothems and offsets (k^2 the wall area)."""
    segs = tuple(
        replace(s, height_m=s.height_m * k, apothem_m=s.apothem_m * k, offset_m=(s.offset_m[0] * k, s.offset_m[1] * k))
        for s in spec.segments
    )
    return replace(spec, segments=segs)


def _scan_order(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``points`` sorted as a scanner writes them: by azimuth column, then up the column."""
    az = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    col = np.floor(az / AZIMUTH_BIN_RAD).astype(np.int64)
    return points[np.lexsort((points[:, 2], col))]


def make_cloud(family: str, millions: float, out: Path, seed: int = 7) -> tuple[Path, list[float]]:
    """Write (once) the file of one bench cloud (its parts scanned with seeds ``seed``,
    ``seed`` + 1, ...: another seed is another scan of the same tower); returns it and the
    segments' true bounds."""
    fam = "denser" if family == "wider" and millions <= WIDER_BASE_M else family
    suffix = {"e57": ".e57", "pts": ".pts"}.get(fam, ".laz")
    path = out / (
        f"tower_{fam}_{millions:g}M{suffix}" if seed == 7 else f"tower_{fam}_{millions:g}M_seed{seed}{suffix}"
    )
    meta = path.with_suffix(".json")
    if path.exists() and meta.exists():
        return path, json.loads(meta.read_text())["bounds"]
    spec, density = _spec(fam, millions)
    tmp = path.with_name(path.stem + ".part" + suffix)
    parts = _parts(spec, density, millions, seed)
    if fam == "e57":
        count = _write_e57(tmp, spec, parts)
    elif fam == "pts":
        count = _write_pts(tmp, parts, seed)
    else:
        count = _write_las(tmp, spec, parts, shuffled=fam == "sparse-shuffled", seed=seed)
    tmp.rename(path)
    meta.write_text(json.dumps({"points": count, "bounds": spec.bounds.tolist(), "family": fam}))
    return path, spec.bounds.tolist()


def _parts(spec, density: float, millions: float, seed: int):
    """The cloud's parts in scan order, one at a time (each its own seed)."""
    from analysis.simulate import synthetic as sy

    parts = max(1, int(np.ceil(millions / PART_POINTS_M)))
    for i in range(parts):
        syn = sy.generate(spec, replace(sy.Sampling.tls(), density=density / parts, seed=seed + i))
        yield _scan_order(syn.points, np.array(spec.origin))


def _write_las(path: Path, spec, parts, shuffled: bool, seed: int) -> int:
    """LAS 1.2 point format 3 with XYZ only (scan order), or (``shuffled``) LAS 1.4 point
    format 7 with every attribute filled and the points in random order."""
    import laspy

    header = (
        laspy.LasHeader(point_format=7, version="1.4") if shuffled else laspy.LasHeader(point_format=3, version="1.2")
    )
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(np.array(spec.origin)) - 1000.0
    if shuffled:  # a merge tool holds the whole cloud, then writes it in no order
        pts = np.concatenate(list(parts))
        parts = [pts[np.random.default_rng(seed).permutation(len(pts))]]
        del pts
    count = 0
    with laspy.open(str(path), mode="w", header=header, do_compress=True) as writer:
        for pts in parts:
            rec = laspy.ScaleAwarePointRecord.zeros(len(pts), header=header)
            rec.x, rec.y, rec.z = pts[:, 0], pts[:, 1], pts[:, 2]
            if shuffled:
                _fill_attributes(rec, pts, np.random.default_rng(seed + 1))
            writer.write_points(rec)
            count += len(pts)
            del pts, rec
    return count


def _fill_attributes(rec, pts: np.ndarray, rng) -> None:
    """Every attribute of point format 7 filled as a merged TLS export has them: intensity
    falling with height, first of one or two returns, GPS time, RGB of a brick wall, class 6
    (building), a scan angle, the station as point source, user data."""
    n = len(pts)
    z = pts[:, 2] - pts[:, 2].min()
    rec.intensity = np.clip(40000 - 800 * z + rng.normal(0, 3000, n), 0, 65535).astype(np.uint16)
    rec.number_of_returns = rng.integers(1, 3, n, dtype=np.uint8)
    rec.return_number = np.minimum(rng.integers(1, 3, n, dtype=np.uint8), rec.number_of_returns)
    rec.gps_time = 3.5e8 + rng.uniform(0, 3600, n)
    rgb = np.array([38000, 21000, 15000]) + rng.normal(0, 4000, (n, 3))
    rec.red, rec.green, rec.blue = np.clip(rgb, 0, 65535).astype(np.uint16).T
    rec.classification = np.full(n, 6, dtype=np.uint8)
    rec.scan_angle = rng.integers(-15000, 15000, n, dtype=np.int16)
    rec.point_source_id = rng.integers(1, 5, n, dtype=np.uint16)
    rec.user_data = rng.integers(0, 255, n, dtype=np.uint8)


def _write_e57(path: Path, spec, parts) -> int:
    """E57_SCANS scans, one per quadrant of azimuth about the tower, each in the frame of a
    station E57_STATION_M from it, turned to face it, with that pose in the file."""
    import pye57

    pts = np.concatenate(list(parts))
    centre = np.array(spec.origin, dtype=float)
    quadrant = (np.floor((np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]) + np.pi) / (np.pi / 2))).astype(int)
    e57 = pye57.E57(str(path), mode="w")
    for q in range(E57_SCANS):
        az = -np.pi + (q + 0.5) * np.pi / 2  # the quadrant's middle: the station looks back at the tower
        station = centre + E57_STATION_M * np.array([np.cos(az), np.sin(az), 0.0])
        yaw = az + np.pi
        rot = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
        local = (pts[quadrant % E57_SCANS == q] - station) @ rot  # world = rot @ local + station
        data = {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2]}
        quat = _quaternion(yaw)
        e57.write_scan_raw(data, name=f"station {q + 1}", rotation=quat, translation=station)
    e57.close()
    return len(pts)


def _write_pts(path: Path, parts, seed: int) -> int:
    """A count line, then one row per point: x y z to the millimetre, an intensity (-2047..2047,
    Cyclone's range) and an RGB colour."""
    pts = np.concatenate(list(parts))
    rng = np.random.default_rng(seed)
    with open(path, "w") as fh:
        fh.write(f"{len(pts)}\n")
        for s in range(0, len(pts), 1_000_000):
            block = pts[s : s + 1_000_000]
            attrs = np.column_stack([rng.integers(-2047, 2048, len(block)), rng.integers(0, 256, (len(block), 3))])
            np.savetxt(fh, np.column_stack([block, attrs]), fmt="%.3f %.3f %.3f %d %d %d %d")
    return len(pts)


def _quaternion(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a rotation by ``yaw`` about z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _timed(cmd: list[str]) -> tuple[float, int, str]:
    """Run ``cmd``; its wall seconds, its peak RSS (bytes, from wait4) and its stderr."""
    t = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}
    )
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    took = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err}")
    return took, usage.ru_maxrss * 1024, err


def decode_seconds(path: Path) -> float:
    """``laspy.read`` of ``path`` and its coordinates as float64 (E57: pye57 reading every
    scan with its pose applied; PTS: np.loadtxt of x, y, z), in a fresh process."""
    code = (
        "import sys,time,numpy as np,laspy;t=time.perf_counter();l=laspy.read(sys.argv[1]);"
        "x=np.column_stack([l.x,l.y,l.z]);print(time.perf_counter()-t)"
    )
    if path.suffix == ".pts":
        code = (
            "import sys,time,numpy as np;t=time.perf_counter();"
            "x=np.loadtxt(sys.argv[1],skiprows=1,usecols=(0,1,2));print(time.perf_counter()-t)"
        )
    if path.suffix == ".e57":
        code = (
            "import sys,time,numpy as np,pye57;t=time.perf_counter();e=pye57.E57(sys.argv[1]);"
            "x=[np.column_stack([d['cartesianX'],d['cartesianY'],d['cartesianZ']]) for d in "
            "(e.read_scan(i,transform=True,ignore_missing_fields=True) for i in range(e.scan_count))];"
            "print(time.perf_counter()-t)"
        )
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def analyse(path: Path, bounds: str, *extra: str) -> dict:
    """``hbim-symmetry analyze`` as a user runs it: wall seconds, peak RSS, stage seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        timings = Path(tmp) / "timings.json"
        took, rss, _ = _timed(
            [
                *CLI,
                "analyze",
                str(path),
                "--out",
                tmp,
                "-q",
                "--segment-bounds",
                bounds,
                "--timings",
                str(timings),
                *extra,
            ]
        )
        return {"total_s": took, "rss": rss, "stages": json.loads(timings.read_text())}


def bench_cloud(family: str, millions: float, out: Path, zero_voxel: bool, runs: int) -> dict:
    """One cloud's row: its decode and its analyses, each run ``runs`` times (lists)."""
    # generated in a child: a fork inherits its parent's peak RSS (ru_maxrss), so the process
    # that starts the measured runs must stay small (this one: numpy only, ~30 MB)
    res = subprocess.run(
        [sys.executable, __file__, "--make", family, str(millions), str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    if res.returncode:
        raise SystemExit(res.stderr)
    path, bounds = (lambda d: (Path(d["path"]), d["bounds"]))(json.loads(res.stdout))
    n = json.loads(path.with_suffix(".json").read_text())["points"]
    manual = ",".join(f"{z:.3f}" for z in bounds)
    row = {"family": family, "points": n, "decode_s": [], "manual": [], "auto": []}
    for _ in range(runs):
        row["decode_s"].append(decode_seconds(path))
        row["manual"].append(analyse(path, manual))
        row["auto"].append(analyse(path, "auto"))
    if zero_voxel:
        row["voxel0"] = analyse(path, manual, "--voxel-size", "0", "--report-only")
    return row


def _span(values, fmt: str = ".2f") -> str:
    """The runs' range: ``a`` or ``a-b``."""
    lo, hi = min(values), max(values)
    return f"{lo:{fmt}}" if f"{lo:{fmt}}" == f"{hi:{fmt}}" else f"{lo:{fmt}}-{hi:{fmt}}"


def _ratios(runs: list[dict], decode: list[float]) -> list[float]:
    """Each run's total over the median decode."""
    return [r["total_s"] / float(np.median(decode)) for r in runs]


def _line(r: dict) -> str:
    m, a, d, n = r["manual"], r["auto"], r["decode_s"], r["points"]
    st = " ".join(f"{k}={_span([x['stages'].get(k, 0.0) for x in m])}" for k in m[0]["stages"])
    v0 = f"  voxel 0: {r['voxel0']['rss'] / n:.0f} B/pt {r['voxel0']['total_s']:.1f} s" if "voxel0" in r else ""
    return (
        f"{r['family']:>15} {n / 1e6:6.1f} M  CLI {_span([x['total_s'] for x in m])} s  decode {_span(d)} s  "
        f"{_span(_ratios(m, d), '.1f')}x  auto {_span([x['total_s'] for x in a])} s {_span(_ratios(a, d), '.1f')}x  "
        f"RSS {_span([x['rss'] / n for x in m], '.0f')} B/pt "
        f"(auto {_span([x['rss'] / n for x in a], '.0f')}){v0} | {st}"
    )


STAGES = (
    "read",
    "find_tower",
    "wall_planes",
    "inliers",
    "factors_uncertainty",
    "export_imports",
    "export",
    "datasheet",
)


def table(rows: list[dict]) -> str:
    """The README's table: each figure as the range of the runs."""
    head = (
        "| cloud | points (M) | decode (s) | CLI total (s) | ratio | auto (s) | auto ratio | peak RSS (B/pt) | "
        + " | ".join(f"{s} (s)" for s in STAGES)
        + " |\n|"
        + "---|" * (8 + len(STAGES))
    )
    lines = [head]
    for r in rows:
        m, a, d, n = r["manual"], r["auto"], r["decode_s"], r["points"]
        cells = [
            r["family"],
            f"{n / 1e6:.1f}",
            _span(d),
            _span([x["total_s"] for x in m]),
            _span(_ratios(m, d)),
            _span([x["total_s"] for x in a]),
            _span(_ratios(a, d)),
            _span([x["rss"] / n for x in m], ".0f"),
            *(_span([x["stages"].get(s, 0.0) for x in m]) for s in STAGES),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,10,30,100", help="millions of points")
    ap.add_argument("--families", default="denser,wider,sparse-shuffled,e57,pts")
    ap.add_argument("--runs", type=int, default=2, help="runs of each cloud (the table shows their range)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    ap.add_argument("--json", help="also write the rows to this file")
    ap.add_argument("--make", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.make:
        path, bounds = make_cloud(args.make[0], float(args.make[1]), Path(args.make[2]))
        print(json.dumps({"path": str(path), "bounds": bounds}))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for family in args.families.split(","):
        for size in [float(s) for s in args.sizes.split(",")]:
            if family == "wider" and size <= WIDER_BASE_M:
                continue  # the families share their clouds up to the base
            rows.append(
                bench_cloud(family, size, out, zero_voxel=size == WIDER_BASE_M and family == "denser", runs=args.runs)
            )
            print(_line(rows[-1]), flush=True)
    print("\n" + table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
