"""``hbim-symmetry``: command-line interface.

Exit status: 0 success; 2 bad input or a cloud that is not a polygonal tower (one-line
reason on stderr); 1 internal error. The analysis and export options of ``analyze`` and
``submit`` are generated from the parameter table (:mod:`service.params`) and checked by its
one validation, so they answer as the API does.

The exporters (ifcopenshell, pxr) and the server (FastAPI, uvicorn) are imported by the
commands that use them: ``--help``, ``synth`` and ``compare`` start without them.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import httpx
from tqdm import tqdm

from analysis import __version__
from analysis import synthetic as sy
from analysis.compare import SIGNIFICANCE, c2c_cloud, cloud_to_cloud, compare
from analysis.errors import HBIMError
from analysis.params import AnalysisParams
from analysis.pipeline import Timings, analyze_file
from analysis.results import Report
from service.comparisons import C2C_MAX_POINTS, C2C_SEED
from service.params import PARAMETER, add_cli_options, cli_values, job_params, options_from
from service.settings import Settings

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT = 0, 1, 2
# submit: bytes read from the cloud per request body chunk, and the job's polling period
UPLOAD_CHUNK = 1 << 20
POLL_S = 0.5
# submit: a server that does not answer within CONNECT_S is down; a download or an upload's
# answer may take READ_S (a large file on a slow link)
CONNECT_S, READ_S = 60.0, 600.0
# serve: in-flight requests get this long to finish at shutdown
GRACEFUL_SHUTDOWN_S = 5


class _Progress:
    """tqdm bar on stderr fed by the pipeline's (stage, fraction) callbacks."""

    def __init__(self, enabled: bool):
        self.bar = None
        if enabled:
            self.bar = tqdm(total=100, file=sys.stderr, unit="%", bar_format="{desc:<14} |{bar}| {n:.0f}% {elapsed}")

    def __call__(self, stage: str, frac: float) -> None:
        if self.bar is not None:
            self.bar.set_description_str(stage)
            self.bar.n = round(100 * frac)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_analysis(cloud_path: Path, out: Path, params, *, progress=None, export=None) -> dict:
    """Read, analyse and write ``out/report.json`` and, unless ``export`` is False, the IFC,
    IDS and USD files beside it (``export``: ExportOptions or None for the defaults)."""
    from service.export import export_all, export_points, warm_browser  # heavy (ifcopenshell, pxr): only when exporting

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
            paths = export_all(report, out, export, points=points, timings=timings, browser=browser)
    finally:
        if browser is not None:
            browser.close()
    return {"paths": paths, "report": paths["report.json"], "timings": timings.stages, "result": report}


def cmd_analyze(args) -> int:
    params, opts = options_from(cli_values(args))
    export = False if args.report_only else opts
    bar = _Progress(not args.quiet)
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
        print(f"{len(rep.segments)} segment(s), N = {rep.n_sides}, cardinal angle {rep.cardinal_angle_deg:.4f} deg, "
              f"{sum(res['timings'].values()):.1f} s")
    return EXIT_OK


def cmd_serve(args) -> int:
    import uvicorn  # the server's stack (FastAPI, uvicorn): only for serve

    from service.app import create_app  # likewise

    if args.data_dir:
        os.environ["HBIM_DATA_DIR"] = str(Path(args.data_dir).resolve())
    os.environ["HBIM_HOST"], os.environ["HBIM_PORT"] = args.host, str(args.port)
    settings = Settings()
    settings.check_open_mode()
    if not settings.api_keys:
        print(f"hbim-symmetry: no HBIM_API_KEYS: serving OPEN (no authentication) on {args.host} only", file=sys.stderr)
    mode = f"{settings.worker_count} local worker process(es)" if settings.QUEUE == "local" else "Celery workers"
    print(f"hbim-symmetry: http://{args.host}:{args.port}/v1  data in {settings.DATA_DIR}  jobs on {mode}", file=sys.stderr)
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="warning", timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S)
    return EXIT_OK


def cmd_submit(args) -> int:
    given = cli_values(args)
    checked = job_params(given)  # the server's answer to bad parameters, before any upload
    params = {k: checked[k] for k in given}
    headers = {"Authorization": f"Bearer {args.api_key}"} if args.api_key else {}
    server = args.server.rstrip("/")
    with httpx.Client(base_url=server, headers=headers, timeout=httpx.Timeout(CONNECT_S, read=READ_S)) as client:
        r = _upload(client, Path(args.cloud), params, args.quiet)
        if r.status_code != 202:
            body = r.json().get("detail", r.text) if r.headers.get("content-type", "").endswith("json") else r.text
            print(f"hbim-symmetry: error: {r.status_code} {body}", file=sys.stderr)
            return EXIT_INPUT if 400 <= r.status_code < 500 else EXIT_INTERNAL
        job = r.json()
        print(f"job {job['id']} queued ({server}{r.headers.get('location', '')})")
        if not args.wait:
            return EXIT_OK
        job = _follow(client, job, args.quiet)
        for w in job.get("warnings") or ():
            print(f"hbim-symmetry: warning: {w['code']}: {w['message']}", file=sys.stderr)
        if job["status"] != "succeeded":
            err = job.get("error") or {}
            print(f"hbim-symmetry: job {job['status']}: {err.get('code')}: {err.get('message')}", file=sys.stderr)
            return EXIT_INPUT if job["status"] == "failed" and err.get("code") != "internal_error" else EXIT_INTERNAL
        if args.out:
            _download(client, job, Path(args.out))
    return EXIT_OK


def _upload(client: httpx.Client, path: Path, params: dict, quiet: bool) -> httpx.Response:
    """POST the cloud and its parameters, with a progress bar of the bytes sent."""
    with open(path, "rb") as fh, tqdm(total=path.stat().st_size, unit="B", unit_scale=True, desc="upload",
                                       file=sys.stderr, disable=quiet) as bar:
        class _Reader:
            def read(self, n=-1):
                data = fh.read(UPLOAD_CHUNK if n is None or n < 0 else n)
                bar.update(len(data))
                return data

        return client.post("/v1/jobs", files={"file": (path.name, _Reader(), "application/octet-stream")},
                           data={"params": json.dumps(params)})


def _follow(client: httpx.Client, job: dict, quiet: bool) -> dict:
    """Poll the job until it ends, with a progress bar of its stages."""
    with tqdm(total=100, unit="%", desc="analysis", file=sys.stderr, disable=quiet,
              bar_format="{desc:<14} |{bar}| {n:.0f}% {elapsed}") as bar:
        while job["status"] in ("queued", "running"):
            time.sleep(POLL_S)
            job = client.get(f"/v1/jobs/{job['id']}").json()
            bar.set_description_str(job.get("stage") or job["status"])
            bar.n = round(100 * job["progress"])
            bar.refresh()
    return job


def _download(client: httpx.Client, job: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name in job["artifacts"]:
        with client.stream("GET", f"/v1/jobs/{job['id']}/artifacts/{name}") as resp:
            resp.raise_for_status()
            with open(out / name, "wb") as fh:
                for chunk in resp.iter_bytes():
                    fh.write(chunk)
        print(f"{name:>20}: {out / name}")


def cmd_compare(args) -> int:
    """B - A with sigmas and 2-sigma flags; with --clouds the cloud-to-cloud distances; with
    --out DIR the comparison job's files (comparison.json, .csv, .html, figures, c2c.csv)."""
    a = Report.from_dict(json.loads(Path(args.report_a).read_text()))
    b = Report.from_dict(json.loads(Path(args.report_b).read_text()))
    cmp = compare(a, b)
    c2c = None
    if args.clouds:
        pa, pb = (c2c_cloud(p) for p in args.clouds)
        c2c = cloud_to_cloud(pa, a, pb, b, threshold_m=args.threshold, seed=C2C_SEED, max_points=C2C_MAX_POINTS)
        cmp = replace(cmp, cloud_to_cloud=c2c.stats)
    if not args.out:
        sys.stdout.write(json.dumps(cmp.to_dict(), indent=2) + "\n")
        return EXIT_OK
    from service.export.comparison import write_comparison  # matplotlib: only when writing the files

    sparse = None if c2c is None else (a if c2c.source == "a" else b)
    paths = write_comparison(cmp, Path(args.out), labels=(args.report_a, args.report_b), c2c=c2c, sparse_report=sparse)
    for name, path in paths.items():
        print(f"{name:>24}: {path}")
    print(f"{len(cmp.flagged())} difference(s) beyond {SIGNIFICANCE:g} sigma")
    return EXIT_OK


def cmd_templates(args) -> int:
    from service.ifc_templates import write_templates  # heavy (ifcopenshell, ifctester)

    name = PARAMETER["pset_name"].check(cli_values(args).get("pset_name", PARAMETER["pset_name"].default))
    for path in write_templates(args.out, name):
        print(path)
    return EXIT_OK


def cmd_synth(args) -> int:
    spec, sampling = sy.preset(args.preset)
    if args.sensor == "als":
        sampling = sy.Sampling.als()
    if args.n_sides is not None and args.n_sides != spec.n_sides:
        spec = replace(spec, n_sides=args.n_sides)
    if args.density is not None:
        sampling = replace(sampling, density=args.density)
    sampling = replace(sampling, seed=args.seed)
    syn = sy.generate(spec, sampling)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cloud = sy.write_cloud(syn.points, out / f"tower.{args.format}")
    truth = sy.save_truth(syn, out / "truth.json")
    print(f"cloud: {cloud} ({len(syn.points)} points)")
    print(f"truth: {truth}")
    print(f"segment bounds: {','.join(f'{z:.3f}' for z in spec.bounds)}")
    return EXIT_OK


def cmd_demo(args) -> int:
    """Generate the demo tower, analyse it, compare with its truth, print where things are."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec, sampling = sy.preset("gediminas")
    print("1/3 generating a synthetic octagonal tower (4 segments, TLS-like) ...", flush=True)
    syn = sy.generate(spec, sampling)
    cloud = sy.write_cloud(syn.points, out / "tower.laz")
    truth = sy.truth(syn)
    (out / "truth.json").write_text(json.dumps({"truth": truth, **sy.spec_to_dict(spec, sampling)}, indent=2))
    print(f"2/3 analysing {cloud} ({len(syn.points)} points, segmentation auto) ...", flush=True)
    bar = _Progress(True)
    try:
        res = run_analysis(cloud, out, AnalysisParams(n_sides=spec.n_sides), progress=bar)
    finally:
        bar.close()
    rep = res["result"].to_dict()
    print("3/3 comparison with the known geometry:")
    print(f"   segment bounds found {[round(z, 3) for z in rep['segmentation']['bounds_m']]}  true {spec.bounds.tolist()}")
    print(f"   cardinal angle       {rep['cardinal_angle_deg']:.4f} deg  true {truth['cardinal_angle_deg']:.4f} deg")
    for se, st in zip(rep["segments"], truth["segments"]):
        print(f"   segment {se['index']}: dv {se['axis']['dv_deg']:.4f} deg (true {st['axis']['dv_deg']:.4f}), "
              f"mean dn {sum(w['dn_deg'] for w in se['walls']) / len(se['walls']):.3f} deg "
              f"(true {sum(w['dn_deg'] for w in st['walls']) / len(st['walls']):.3f})")
    print(f"outputs in {out.resolve()}: tower.laz, truth.json, " + ", ".join(res["paths"]))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hbim-symmetry", description="Symmetry parameters of polygonal towers from point clouds.")
    p.add_argument("--version", action="version", version=f"hbim-symmetry {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log what the pipeline does")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("analyze", help="analyse a cloud and write DIR/report.json")
    a.add_argument("cloud", help="LAS/LAZ/COPC, E57, PLY, PCD or XYZ/TXT/CSV/PTS file")
    a.add_argument("--out", required=True, help="output directory")
    a.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    add_cli_options(a)
    a.add_argument("--report-only", action="store_true", help="write report.json only (no IFC/USD)")
    a.add_argument("--timings", metavar="FILE", help="write the seconds of every stage (read .. export) to FILE as JSON")
    a.set_defaults(func=cmd_analyze)
    v = sub.add_parser("serve", help="run the HTTP service (embedded job store and workers)")
    v.add_argument("--host", default="127.0.0.1")
    v.add_argument("--port", type=int, default=8000)
    v.add_argument("--data-dir", default=None, help="uploads, artifacts and the job store (default: HBIM_DATA_DIR or ./data)")
    v.set_defaults(func=cmd_serve)
    u = sub.add_parser("submit", help="upload a cloud to a server, wait, download the outputs")
    u.add_argument("cloud")
    u.add_argument("--server", default="http://127.0.0.1:8000")
    u.add_argument("--api-key", default=None, help="bearer secret (or none for an open server)")
    u.add_argument("--wait", action="store_true", help="wait for the job to end")
    u.add_argument("--out", default=None, help="download the artifacts here (with --wait)")
    u.add_argument("-q", "--quiet", action="store_true")
    add_cli_options(u)
    u.set_defaults(func=cmd_submit)
    c = sub.add_parser("compare", help="compare two analyses (TLS vs ALS, two epochs): differences B - A")
    c.add_argument("report_a")
    c.add_argument("report_b")
    c.add_argument("--clouds", nargs=2, metavar=("CLOUD_A", "CLOUD_B"), help="also cloud-to-cloud distances")
    c.add_argument("--threshold", type=float, default=0.05, help="distance truncation (m)")
    c.add_argument("--out", default=None, help="write comparison.json, comparison.csv, comparison.html (with its "
                   "figures) and, with --clouds, c2c.csv into this directory (default: the JSON on stdout)")
    c.set_defaults(func=cmd_compare)
    t = sub.add_parser("templates", help="write the property-set templates (IFC) and the IDS for a set name")
    add_cli_options(t, only=("pset_name",))
    t.add_argument("--out", default="ifc_templates")
    t.set_defaults(func=cmd_templates)
    s = sub.add_parser("synth", help="write a synthetic tower cloud and its ground truth")
    s.add_argument("--preset", default="gediminas", choices=["gediminas", "hexagon", "dodecagon"])
    s.add_argument("--sensor", default="tls", choices=["tls", "als"])
    s.add_argument("--n-sides", type=int, default=None)
    s.add_argument("--density", type=float, default=None, help="points per m^2 of wall")
    s.add_argument("--format", default="laz", choices=["laz", "las", "ply"])
    s.add_argument("--seed", type=int, default=7)
    s.add_argument("--out", required=True)
    s.set_defaults(func=cmd_synth)
    d = sub.add_parser("demo", help="synthetic tower -> analysis -> comparison with the truth")
    d.add_argument("--out", default="demo-output")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except HBIMError as exc:
        print(f"hbim-symmetry: error: {exc.message}", file=sys.stderr)
        return EXIT_INPUT
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        print(f"hbim-symmetry: error: {exc.strerror}: {exc.filename}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        return 130
    except Exception as exc:  # an internal error: say so, keep the trace for -v
        if args.verbose:
            raise
        print(f"hbim-symmetry: internal error ({type(exc).__name__}: {exc}); rerun with -v and report it.", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
