"""Benchmark of the analysis on scan-ordered synthetic towers stored as LAZ (issue 8).

Two families of clouds, both written once and cached under ``--out``:

- ``denser``: the demo tower (gediminas, 17 m) scanned ever more densely: the wall it covers
  is fixed, so above the voxel grid's fill the time and memory should grow sub-linearly;
- ``wider``: the same tower scaled up (height and apothems x k) at the 10M cloud's density:
  the points cover k^2 as much wall, so the time should grow linearly.

Every cloud is written in parts of at most ``PART_POINTS`` points (another seed each), each
part in scan order (columns of azimuth about the tower, bottom to top in a column) as a
terrestrial scanner writes it, not in the generator's order.

For each cloud, each in a fresh process as a user starts it: ``laspy.read`` of the file
(the decode), ``hbim-symmetry analyze`` with the true bounds (total wall time with imports,
the seconds per stage from ``--timings``, peak RSS per input point from ``wait4``), the
same with ``--segment-bounds auto``, and for the 10M cloud once with ``--voxel-size 0``.

    .venv/bin/python bench/analysis.py [--sizes 1,10,30,100] [--families denser,wider]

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


def _spec(family: str, millions: float):
    """The tower and the density (pts/m^2 of wall) of one bench cloud."""
    from analysis import synthetic as sy

    spec, _ = sy.preset(PRESET)
    if family == "denser" or millions <= WIDER_BASE_M:
        return spec, BASE_DENSITY * millions / PRESET_POINTS_M
    k = float(np.sqrt(millions / WIDER_BASE_M))  # k^2 the wall area
    segs = tuple(replace(s, height_m=s.height_m * k, apothem_m=s.apothem_m * k,
                         offset_m=(s.offset_m[0] * k, s.offset_m[1] * k)) for s in spec.segments)
    return replace(spec, segments=segs), BASE_DENSITY * WIDER_BASE_M / PRESET_POINTS_M


def _scan_order(points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``points`` sorted as a scanner writes them: by azimuth column, then up the column."""
    az = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    col = np.floor(az / AZIMUTH_BIN_RAD).astype(np.int64)
    return points[np.lexsort((points[:, 2], col))]


def make_cloud(family: str, millions: float, out: Path) -> tuple[Path, list[float]]:
    """Write (once) the LAZ of one bench cloud; returns it and the segments' true bounds."""
    import laspy

    from analysis import synthetic as sy

    fam = "denser" if millions <= WIDER_BASE_M else family
    path = out / f"tower_{fam}_{millions:g}M.laz"
    meta = path.with_suffix(".json")
    if path.exists() and meta.exists():
        return path, json.loads(meta.read_text())["bounds"]
    spec, density = _spec(family, millions)
    parts = max(1, int(np.ceil(millions / PART_POINTS_M)))
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.floor(np.array(spec.origin)) - 1000.0
    count, tmp = 0, path.with_suffix(".part")
    with laspy.open(str(tmp), mode="w", header=header, do_compress=True) as writer:
        for i in range(parts):
            syn = sy.generate(spec, replace(sy.Sampling.tls(), density=density / parts, seed=7 + i))
            pts = _scan_order(syn.points, np.array(spec.origin))
            del syn
            rec = laspy.ScaleAwarePointRecord.zeros(len(pts), header=header)
            rec.x, rec.y, rec.z = pts[:, 0], pts[:, 1], pts[:, 2]
            writer.write_points(rec)
            count += len(pts)
            del pts, rec
    tmp.rename(path)
    meta.write_text(json.dumps({"points": count, "bounds": spec.bounds.tolist(), "family": fam}))
    return path, spec.bounds.tolist()


def _timed(cmd: list[str]) -> tuple[float, int, str]:
    """Run ``cmd``; its wall seconds, its peak RSS (bytes, from wait4) and its stderr."""
    t = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    took = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{err}")
    return took, usage.ru_maxrss * 1024, err


def decode_seconds(path: Path) -> float:
    """``laspy.read`` of ``path`` and its coordinates as float64, in a fresh process."""
    code = ("import sys,time,numpy as np,laspy;t=time.perf_counter();l=laspy.read(sys.argv[1]);"
            "x=np.column_stack([l.x,l.y,l.z]);print(time.perf_counter()-t)")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def analyse(path: Path, bounds: str, *extra: str) -> dict:
    """``hbim-symmetry analyze`` as a user runs it: wall seconds, peak RSS, stage seconds."""
    with tempfile.TemporaryDirectory() as tmp:
        timings = Path(tmp) / "timings.json"
        took, rss, _ = _timed([*CLI, "analyze", str(path), "--out", tmp, "-q", "--segment-bounds", bounds,
                               "--timings", str(timings), *extra])
        return {"total_s": took, "rss": rss, "stages": json.loads(timings.read_text())}


def bench_cloud(family: str, millions: float, out: Path, zero_voxel: bool) -> dict:
    # generated in a child: a fork inherits its parent's peak RSS (ru_maxrss), so the process
    # that starts the measured runs must stay small (this one: numpy only, ~30 MB)
    res = subprocess.run([sys.executable, __file__, "--make", family, str(millions), str(out)], capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if res.returncode:
        raise SystemExit(res.stderr)
    path, bounds = (lambda d: (Path(d["path"]), d["bounds"]))(json.loads(res.stdout))
    n = json.loads(path.with_suffix(".json").read_text())["points"]
    row = {"family": family, "points": n, "decode_s": decode_seconds(path)}
    row["manual"] = analyse(path, ",".join(f"{z:.3f}" for z in bounds))
    row["auto"] = analyse(path, "auto")
    if zero_voxel:
        row["voxel0"] = analyse(path, ",".join(f"{z:.3f}" for z in bounds), "--voxel-size", "0", "--report-only")
    return row


def _line(r: dict) -> str:
    m, a, d, n = r["manual"], r["auto"], r["decode_s"], r["points"]
    st = " ".join(f"{k}={v:.2f}" for k, v in m["stages"].items())
    v0 = f"  voxel 0: {r['voxel0']['rss'] / n:.0f} B/pt {r['voxel0']['total_s']:.1f} s" if "voxel0" in r else ""
    return (f"{r['family']:>6} {n / 1e6:6.1f} M  CLI {m['total_s']:6.2f} s  decode {d:5.2f} s  {m['total_s'] / d:4.1f}x  "
            f"auto {a['total_s']:6.2f} s {a['total_s'] / d:4.1f}x  RSS {m['rss'] / n:5.1f} B/pt (auto {a['rss'] / n:5.1f})"
            f"{v0} | {st}")


def table(rows: list[dict]) -> str:
    head = ("| cloud | points (M) | laspy.read (s) | CLI total (s) | ratio | auto (s) | auto ratio | peak RSS (B/pt) |"
            " auto RSS (B/pt) | export (s) | datasheet (s) | s per M points |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        m, a, d, n = r["manual"], r["auto"], r["decode_s"], r["points"]
        lines.append(f"| {r['family']} | {n / 1e6:.1f} | {d:.2f} | {m['total_s']:.2f} | {m['total_s'] / d:.2f} | "
                     f"{a['total_s']:.2f} | {a['total_s'] / d:.2f} | {m['rss'] / n:.0f} | {a['rss'] / n:.0f} | "
                     f"{m['stages'].get('export', 0.0):.2f} | {m['stages'].get('datasheet', 0.0):.2f} | "
                     f"{m['total_s'] / (n / 1e6):.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,10,30,100", help="millions of points")
    ap.add_argument("--families", default="denser,wider")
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
            if family != "denser" and size <= WIDER_BASE_M:
                continue  # the families share their clouds up to the base
            rows.append(bench_cloud(family, size, out, zero_voxel=size == WIDER_BASE_M))
            print(_line(rows[-1]), flush=True)
    print("\n" + table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
