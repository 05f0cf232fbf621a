"""Benchmark of a comparison of two 10M-point scans (issue 17: at most 30 s, memory the two
voxel grids plus at most 1 GB).

Two scans of the demo tower (gediminas) at the density that gives 10M points, written as LAZ
in scan order by :func:`bench.analysis.make_cloud` with different seeds (each its own noise
and sampling; nothing changed), each analysed once (``--report-only``). Then, ``--repeat``
times, each in a fresh process as a user starts it: ``hbim-symmetry compare A B --clouds ...
--out DIR`` (the registration, M3C2, patches, C2C and every file), with its wall seconds and
peak RSS (wait4). The grids are the voxelized clouds the comparison holds as float64 (24 bytes
a point). Prints the median and the range of each figure.

    .venv/bin/python bench/compare.py [--millions 10] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.analysis import CLI, _timed, make_cloud  # noqa: E402

BUDGET_S = 30.0  # the issue's
EXTRA_BYTES = 1 << 30  # memory beyond the two grids


def analysed(cloud: Path, bounds: list[float], out: Path) -> Path:
    """report.json of ``cloud`` (analysed once, cached beside it)."""
    report = out / f"{cloud.stem}-report" / "report.json"
    if not report.exists():
        _timed(
            [
                *CLI,
                "analyze",
                str(cloud),
                "--out",
                str(report.parent),
                "-q",
                "--report-only",
                "--segment-bounds",
                ",".join(f"{b:.3f}" for b in bounds),
            ]
        )
    return report


def grid_bytes(report: Path) -> int:
    """The voxelized cloud the comparison holds (float64, 3 coordinates)."""
    pre = json.loads(report.read_text())["preprocessing"]
    return 24 * int(pre["points_after_voxel"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--millions", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (a, bounds), (b, _) = (make_cloud("denser", args.millions, out, seed=s) for s in (7, 107))
    ra, rb = analysed(a, bounds, out), analysed(b, bounds, out)
    secs, rss = [], []
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            took, peak, _ = _timed([*CLI, "compare", str(ra), str(rb), "--clouds", str(a), str(b), "--out", tmp])
            m3c2 = json.loads((Path(tmp) / "comparison.json").read_text())["m3c2"]
        secs.append(took)
        rss.append(peak)
    grids = grid_bytes(ra) + grid_bytes(rb)
    print(
        f"clouds: {a.name}, {b.name}; grids {grids / 2**30:.2f} GiB; {m3c2['core_points']} core points, "
        f"median {1000 * m3c2['median_m']:+.3f} mm, {100 * m3c2['significant_fraction']:.1f} % significant"
    )
    print(
        f"compare: {np.median(secs):.1f} s (range {min(secs):.1f}-{max(secs):.1f}, {len(secs)} runs; budget "
        f"{BUDGET_S:g} s); peak RSS {np.median(rss) / 2**30:.2f} GiB (range {min(rss) / 2**30:.2f}-"
        f"{max(rss) / 2**30:.2f}), grids + {(np.median(rss) - grids) / 2**30:.2f} GiB (budget 1 GiB)"
    )


if __name__ == "__main__":
    main()
