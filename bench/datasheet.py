"""Benchmark of the datasheet: seconds to write datasheet.html and its figures from
an analysis's report and its cloud, for clouds of 1M to 10M points, and the print to PDF.

The datasheet uses the report's numbers and a capped sample of the cloud
(``service.export.pages.figures.PCSE_SAMPLE_CAP`` points for the PCSE image), so its cost should not
grow with the cloud. Each size: the synthetic TLS-like octagon (bench/analysis.py's), analysed
once with manual bounds, then the datasheet timed ``--repeat`` times in this process (the
first includes matplotlib's import).

    .venv/bin/python bench/datasheet.py [--sizes 1,10] [--repeat 3] [--out bench/out]

Not a timed test: it prints figures. The issue's budget: at most 3 s at 10M points.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.analysis import make_cloud  # noqa: E402 - the same clouds as the analysis benchmark

BUDGET_S = 3.0  # the limit at 10M points


def measure(millions: float, out: Path, repeat: int) -> dict:
    from analysis.io import read_cloud
    from analysis.params import AnalysisParams
    from analysis.pipeline import analyze

    path, bounds = make_cloud("denser", millions, out)  # denser: the same tower, more points per m^2
    cloud = read_cloud(path)
    t = time.perf_counter()
    report = analyze(cloud, AnalysisParams(n_sides=8, segment_bounds=tuple(bounds)))
    analysis_s = time.perf_counter() - t
    t = time.perf_counter()
    from service.export.pages.datasheet import write_datasheet
    from service.export.pages.page import PdfPrint

    import_s = time.perf_counter() - t
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeat):
            t = time.perf_counter()
            paths = write_datasheet(report, tmp, cloud.points, pdf=False)
            times.append(time.perf_counter() - t)
        t = time.perf_counter()
        pdf = PdfPrint(paths["datasheet.html"], Path(tmp) / "datasheet.pdf").result()
        pdf_s = time.perf_counter() - t if pdf else None
        size = paths["datasheet.html"].stat().st_size
    return {
        "points": len(cloud.points),
        "analysis_s": analysis_s,
        "import_s": import_s,
        "first_s": times[0],
        "best_s": min(times),
        "pdf_s": pdf_s,
        "html_kb": size / 1024,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1,10", help="millions of points, comma-separated")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "out"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(
        "| points (M) | analysis (s) | matplotlib import (s) | datasheet first (s) | datasheet best (s) | "
        "PDF print (s) | html (KB) |"
    )
    print("|---|---|---|---|---|---|---|")
    for m in (float(x) for x in args.sizes.split(",")):
        r = measure(m, out, args.repeat)
        pdf = f"{r['pdf_s']:.2f}" if r["pdf_s"] is not None else "no Chromium"
        print(
            f"| {r['points'] / 1e6:.2f} | {r['analysis_s']:.1f} | {r['import_s']:.2f} | {r['first_s']:.2f} | "
            f"{r['best_s']:.2f} | {pdf} | {r['html_kb']:.0f} |",
            flush=True,
        )
        if r["points"] >= 9.5e6:
            verdict = "within" if r["first_s"] + r["import_s"] <= BUDGET_S else "OVER"
            print(
                f"10M: import + first datasheet {r['import_s'] + r['first_s']:.2f} s, {verdict} the "
                f"{BUDGET_S:g} s budget",
                flush=True,
            )


if __name__ == "__main__":
    main()
