"""``hbim-symmetry synth`` (a synthetic tower and its truth) and ``demo`` (generate, analyse
and compare with the truth)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from service.cli.progress import Progress

PRESETS = ("gediminas", "hexagon", "dodecagon")


def run_synth(args) -> int:
    from analysis.simulate import synthetic as sy
    from analysis.simulate.truth import save_truth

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
    truth = save_truth(syn, out / "truth.json")
    print(f"cloud: {cloud} ({len(syn.points)} points)")
    print(f"truth: {truth}")
    print(f"segment bounds: {','.join(f'{z:.3f}' for z in spec.bounds)}")
    return 0


def run_demo(args) -> int:
    """Generate the demo tower, analyse it, compare with its truth, print where things are."""
    from analysis.params import AnalysisParams
    from analysis.simulate import synthetic as sy
    from analysis.simulate.truth import truth as truth_of
    from service.cli.analyze import run_analysis

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec, sampling = sy.preset("gediminas")
    print("1/3 generating a synthetic octagonal tower (4 segments, TLS-like) ...", flush=True)
    syn = sy.generate(spec, sampling)
    cloud = sy.write_cloud(syn.points, out / "tower.laz")
    truth = truth_of(syn)
    (out / "truth.json").write_text(json.dumps({"truth": truth, **sy.spec_to_dict(spec, sampling)}, indent=2))
    print(f"2/3 analysing {cloud} ({len(syn.points)} points, segmentation auto) ...", flush=True)
    bar = Progress(True)
    try:
        res = run_analysis(cloud, out, AnalysisParams(n_sides=spec.n_sides), progress=bar)
    finally:
        bar.close()
    rep = res["result"].to_dict()
    print("3/3 comparison with the known geometry:")
    print(
        f"   segment bounds found {[round(z, 3) for z in rep['segmentation']['bounds_m']]}  true {spec.bounds.tolist()}"
    )
    print(f"   cardinal angle       {rep['cardinal_angle_deg']:.4f} deg  true {truth['cardinal_angle_deg']:.4f} deg")
    for se, st in zip(rep["segments"], truth["segments"]):
        print(
            f"   segment {se['index']}: dv {se['axis']['dv_deg']:.4f} deg (true {st['axis']['dv_deg']:.4f}), "
            f"mean dn {sum(w['dn_deg'] for w in se['walls']) / len(se['walls']):.3f} deg "
            f"(true {sum(w['dn_deg'] for w in st['walls']) / len(st['walls']):.3f})"
        )
    print(f"outputs in {out.resolve()}: tower.laz, truth.json, " + ", ".join(res["paths"]))
    return 0


def add(sub) -> None:
    s = sub.add_parser("synth", help="write a synthetic tower cloud and its ground truth")
    s.add_argument("--preset", default="gediminas", choices=PRESETS)
    s.add_argument("--sensor", default="tls", choices=["tls", "als"])
    s.add_argument("--n-sides", type=int, default=None)
    s.add_argument("--density", type=float, default=None, help="points per m^2 of wall")
    s.add_argument("--format", default="laz", choices=["laz", "las", "ply"])
    s.add_argument("--seed", type=int, default=7)
    s.add_argument("--out", required=True)
    s.set_defaults(func=run_synth)
    d = sub.add_parser("demo", help="synthetic tower -> analysis -> comparison with the truth")
    d.add_argument("--out", default="demo-output")
    d.set_defaults(func=run_demo)
