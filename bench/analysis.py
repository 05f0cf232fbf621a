"""Benchmark of the analysis on TLS-like synthetic towers stored as LAZ.

For each size: seconds per stage, total, peak RSS per input point, and the ratio of the
whole analysis (read included) to a bare laspy decode of the same file. Each analysis runs in
a fresh process so that its peak RSS is its own.

    .venv/bin/python bench/analysis.py [--sizes 1,5,10,20] [--out bench/out]

Not a timed test: it prints figures.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_cloud(millions: float, out: Path) -> tuple[Path, list[float]]:
    from analysis import synthetic as sy

    path = out / f"tower_{millions:g}M.laz"
    spec, sampling = sy.preset("gediminas")
    meta = path.with_suffix(".json")
    if path.exists() and meta.exists():
        return path, json.loads(meta.read_text())["bounds"]
    # the preset gives ~0.94 M points at 2000 pts/m^2 of wall
    sampling = replace(sampling, density=2000.0 * millions / 0.94)
    syn = sy.generate(spec, sampling)
    sy.write_cloud(syn.points, path)
    meta.write_text(json.dumps({"points": len(syn.points), "bounds": spec.bounds.tolist()}))
    return path, spec.bounds.tolist()


def child(path: str, bounds: str) -> None:
    """Runs in the subprocess: decode alone, then the full analysis; prints one JSON line."""
    import numpy as np
    import laspy

    t = time.perf_counter()
    las = laspy.read(path)
    xyz = np.column_stack([las.x, las.y, las.z])
    decode = time.perf_counter() - t
    n = len(xyz)
    del las, xyz
    rss_decode = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    from analysis.params import AnalysisParams, parse_bounds
    from analysis.pipeline import Timings, analyze
    from analysis.readers import read_cloud

    tm = Timings()
    t = time.perf_counter()
    cloud = read_cloud(path)
    tm.mark("read")
    report = analyze(cloud, AnalysisParams(segment_bounds=parse_bounds(bounds)), timings=tm)
    total = time.perf_counter() - t
    import tempfile

    from service.export import export_all

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        export_all(report, tmp, points=cloud.points)
        export_s = time.perf_counter() - t
    print(json.dumps({"points": n, "decode_s": decode, "total_s": total, "stages": tm.stages, "export_s": export_s,
                      "rss_decode": rss_decode, "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1,5,10,20", help="millions of points")
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    ap.add_argument("--bounds", default="manual", choices=["manual", "auto"])
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for size in [float(s) for s in args.sizes.split(",")]:
        path, bounds = make_cloud(size, out)
        b = "auto" if args.bounds == "auto" else ",".join(f"{z:.3f}" for z in bounds)
        res = subprocess.run([sys.executable, __file__, "--child", str(path), b], capture_output=True, text=True,
                             env={**os.environ, "PYTHONPATH": str(ROOT)})
        if res.returncode:
            print(res.stderr)
            raise SystemExit(1)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        rows.append(r)
        st = " ".join(f"{k}={v:.2f}" for k, v in r["stages"].items())
        print(f"{r['points'] / 1e6:6.2f} M  total {r['total_s']:6.2f} s  decode {r['decode_s']:5.2f} s  "
              f"ratio {r['total_s'] / r['decode_s']:4.1f}x  peak RSS {r['rss'] / r['points']:6.1f} B/pt  "
              f"export {r['export_s']:.2f} s | {st}", flush=True)
    print("\n| points (M) | total (s) | laspy decode (s) | ratio | peak RSS (B/pt) | s per M points | export (s) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['points'] / 1e6:.2f} | {r['total_s']:.2f} | {r['decode_s']:.2f} | {r['total_s'] / r['decode_s']:.2f} | "
              f"{r['rss'] / r['points']:.0f} | {r['total_s'] / (r['points'] / 1e6):.2f} | {r['export_s']:.2f} |")


if __name__ == "__main__":
    main()
