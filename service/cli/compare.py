"""``hbim-symmetry compare``: two analyses of one tower (TLS vs ALS, two epochs), B - A with
sigmas and 2-sigma flags; with their clouds, the registration, M3C2 and the changed patches."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from analysis.compare.params import MIN_PATCH_M2, THRESHOLD_M


def run(args) -> int:
    """B - A with sigmas and 2-sigma flags; with --clouds the registration, M3C2, patches and
    C2C; with --out DIR the comparison job's files (the one routine,
    :func:`service.runs.comparison.compare_files`), else comparison.json on stdout."""
    import tempfile

    from analysis.compare.differences import SIGNIFICANCE
    from service.runs.comparison import Side, compare_files

    clouds = [Path(p) for p in args.clouds] if args.clouds else [None, None]
    a = Side(args.report_a, Path(args.report_a), clouds[0])
    b = Side(args.report_b, Path(args.report_b), clouds[1])
    with tempfile.TemporaryDirectory(prefix="hbim-compare-") as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        paths = compare_files(a, b, out, threshold_m=args.threshold, min_patch_m2=args.min_patch)
        data = json.loads(paths["comparison.json"].read_text())
        if not args.out:
            sys.stdout.write(json.dumps(data, indent=2) + "\n")
            return 0
    for name, path in paths.items():
        print(f"{name:>24}: {path}")
    print(f"{data['significant']['count']} difference(s) beyond {SIGNIFICANCE:g} sigma")
    if "m3c2" in data:
        m = data["m3c2"]
        print(
            f"M3C2: median {1000 * (m['median_m'] or 0):+.2f} mm, {100 * m['significant_fraction']:.1f} % of "
            f"{m['core_points']} core points significant, {m['patches_listed']} patch(es) of at least "
            f"{m['min_patch_m2']:g} m^2 in changes.bcfzip"
        )
    for w in data.get("cloud_warnings", []):
        print(f"warning: {w['code']}: {w['message']}", file=sys.stderr)
    return 0


def add(sub) -> None:
    c = sub.add_parser("compare", help="compare two analyses (TLS vs ALS, two epochs): differences B - A")
    c.add_argument("report_a")
    c.add_argument("report_b")
    c.add_argument(
        "--clouds",
        nargs=2,
        metavar=("CLOUD_A", "CLOUD_B"),
        help="the analysed clouds: also the registration, M3C2 distances, patches (BCF) and cloud-to-cloud distances",
    )
    c.add_argument("--threshold", type=float, default=THRESHOLD_M, help="cloud-to-cloud truncation (m)")
    c.add_argument(
        "--min-patch", type=float, default=MIN_PATCH_M2, help="a significant patch of this area (m^2) is a BCF topic"
    )
    c.add_argument(
        "--out",
        default=None,
        help="write comparison.json, comparison.csv, comparison.html (with its figures) and, with --clouds, "
        "m3c2.csv, c2c.csv and changes.bcfzip into this directory (default: comparison.json on stdout)",
    )
    c.set_defaults(func=run)
