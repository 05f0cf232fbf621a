"""``hbim-symmetry analyze``: a cloud in, the report and every export out."""

from __future__ import annotations

import gc
import importlib
import json
import sys
from pathlib import Path

from service.cli.options import add_cli_options, cli_values
from service.cli.progress import Progress
from service.params import options_from


def run_analysis(cloud_path: Path, out: Path, params, *, progress=None, export=None) -> dict:
    """Read, analyse and write ``out/report.json`` and, unless ``export`` is False, the IFC,
    IDS, USD, viewer and datasheet files beside it (``export``: ExportOptions or None for the
    defaults). The datasheet's Chromium starts with the analysis, so that its start overlaps
    it. The exporters' libraries (160 MB resident: pxr 83, ifcopenshell 44, matplotlib 30) load
    after the analysis, once the voxel cloud is dropped: loaded on a thread during it, they
    gained 0.6-0.8 s at 10M points but were the run's peak of memory (sparse-shuffled 10M:
    620-628 MB, 68-69 B/pt; after it the read's 573 MB is the peak)."""
    from analysis.pipeline import Timings, analyze_file  # scipy, numba: when the analysis runs
    from service.export import EXPORTER_MODULES, export_all, export_points, warm_browser

    _settled(())
    timings = Timings()
    browser = warm_browser(export)
    try:
        report, prep = analyze_file(cloud_path, params, progress=progress, timings=timings)
        out.mkdir(parents=True, exist_ok=True)
        if export is False:
            paths = {"report.json": out / "report.json"}
            paths["report.json"].write_text(report.to_json())
            timings.mark("export")
        else:
            points = export_points(prep)
            del prep  # the voxel cloud (12 B a point) is not needed beyond the exports' sample
            _settled(EXPORTER_MODULES, collect=True)
            paths = export_all(report, out, export, points=points, timings=timings, browser=browser)
    finally:
        if browser is not None:
            browser.close()
    return {"paths": paths, "report": paths["report.json"], "timings": timings.stages, "result": report}


# Set by service.cli.entry, in the command's own process (not by main(), which tests call).
OWN_PROCESS = False


def _settled(modules, collect: bool = False) -> None:
    """Import ``modules``; then, in the command's own process, move every object alive into the
    collector's permanent generation (``gc.freeze``), as run_analysis does once the analysis's
    modules are in and again once the exporters' are. The modules' objects (numba's, scipy's,
    ifcopenshell's, pxr's, matplotlib's) live as long as the process, and every full collection
    walked them all: the collector took 0.30-0.35 s of a denser 10M run, 0.16-0.19 s with both
    freezes. What the run makes after them is collected as before. What is garbage in a cycle
    at a freeze would never be collected: ``collect`` (after the analysis, whose arrays such a
    cycle could hold) collects first; a test process, calling main() again and again, does not
    freeze at all."""
    for name in modules:
        importlib.import_module(name)
    if OWN_PROCESS:
        if collect:
            gc.collect()
        gc.freeze()


def run(args) -> int:
    params, opts = options_from(cli_values(args))
    export = False if args.report_only else opts
    bar = Progress(not args.quiet)
    try:
        res = run_analysis(Path(args.cloud), Path(args.out), params, progress=bar, export=export)
    finally:
        bar.close()
    rep = res["result"]
    if args.timings:
        Path(args.timings).write_text(json.dumps(res["timings"], indent=1) + "\n")
    for w in rep.warnings:  # what was left out or imputed: on stderr, even with -q
        print(f"hbim-symmetry: warning: {w.code}: {w.message}", file=sys.stderr)
    if not args.quiet:
        for name, path in res["paths"].items():
            print(f"{name:>20}: {path}")
        print(
            f"{len(rep.segments)} segment(s), N = {rep.n_sides}, cardinal angle {rep.cardinal_angle_deg:.4f} deg, "
            f"{sum(res['timings'].values()):.1f} s"
        )
    return 0


def add(sub) -> None:
    a = sub.add_parser("analyze", help="analyse a cloud and write DIR/report.json")
    a.add_argument("cloud", help="LAS/LAZ/COPC, E57, PLY, PCD or XYZ/TXT/CSV/PTS file")
    a.add_argument("--out", required=True, help="output directory")
    a.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    add_cli_options(a)
    a.add_argument("--report-only", action="store_true", help="write report.json only (no IFC/USD)")
    a.add_argument(
        "--timings", metavar="FILE", help="write the seconds of every stage (read .. export) to FILE as JSON"
    )
    a.set_defaults(func=run)
