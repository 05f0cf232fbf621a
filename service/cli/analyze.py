"""``hbim-symmetry analyze``: a cloud in, the report and every export out."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from service.cli.options import add_cli_options, cli_values
from service.cli.progress import Progress
from service.params import options_from

# The analysis stage at whose start the exporters begin to load (see _preloading): after the
# read (whose decode uses both cores) and the automatic segmentation (the peaks of memory).
# sparse-shuffled 10M, manual bounds: 12.58-12.60 s without, 11.81-12.02 s from here (11.05-11.43
# from the first stage, but auto's peak then rose 627 -> 759 MB; from here 669 MB).
PRELOAD_AT = "wall_planes"


def run_analysis(cloud_path: Path, out: Path, params, *, progress=None, export=None) -> dict:
    """Read, analyse and write ``out/report.json`` and, unless ``export`` is False, the IFC,
    IDS, USD, viewer and datasheet files beside it (``export``: ExportOptions or None for the
    defaults). The datasheet's Chromium starts with the analysis and the exporters' libraries
    load from its PRELOAD_AT stage on, so both overlap the analysis."""
    from analysis.pipeline import Timings, analyze_file  # scipy, numba: when the analysis runs
    from service.export import export_all, export_points, preload_exporters, warm_browser

    timings = Timings()
    browser = warm_browser(export)
    loading: list = []  # the preload's thread, once started
    try:
        say = progress if export is False else _preloading(progress, lambda: loading.append(preload_exporters()))
        report, prep = analyze_file(cloud_path, params, progress=say, timings=timings)
        out.mkdir(parents=True, exist_ok=True)
        if export is False:
            paths = {"report.json": out / "report.json"}
            paths["report.json"].write_text(report.to_json())
            timings.mark("export")
        else:
            points = export_points(prep)
            del prep  # the voxel cloud (12 B a point) is not needed beyond the exports' sample
            paths = export_all(report, out, export, points=points, timings=timings, browser=browser)
    finally:
        if browser is not None:
            browser.close()
        for thread in loading:  # not left importing while the interpreter ends (a failed analysis)
            thread.join()
    return {"paths": paths, "report": paths["report.json"], "timings": timings.stages, "result": report}


def _preloading(progress, preload):
    """``progress``, and ``preload()`` at the PRELOAD_AT stage: the exporters' libraries load
    while the analysis runs, not while the file is decoded on both cores, and not beside the
    read's or the segmentation's peak of memory."""
    started = False

    def say(stage: str, frac: float) -> None:
        nonlocal started
        if not started and stage == PRELOAD_AT:
            started = True
            preload()
        if progress is not None:
            progress(stage, frac)

    return say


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
