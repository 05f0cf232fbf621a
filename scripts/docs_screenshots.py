"""The README's screenshots of the demo tower's datasheet (docs/datasheet-*.png): the demo
tower of `make demo` (synthetic octagon, TLS-like, automatic segmentation), its datasheet,
each figure group photographed in Debian's headless Chromium with the network blocked; and
the TLS-vs-ALS comparison page's Fig. 16.

    .venv/bin/python scripts/docs_screenshots.py [--out docs]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHROMIUM = "/usr/bin/chromium"
VIEWPORT = {"width": 1100, "height": 1400}
GROUPS = ("summary", "pcse", "axial", "panels", "edges")


def _shoot(page_path: Path, shots: dict[str, Path]) -> None:
    """Screenshots of the page's elements (CSS selector -> file), nothing fetched."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox", "--disable-gpu"])
        ctx = browser.new_context(viewport=VIEWPORT)
        ctx.route("**/*", lambda r: r.continue_() if r.request.url.startswith(("file:", "data:")) else r.abort())
        page = ctx.new_page()
        page.goto(page_path.as_uri())
        for selector, out in shots.items():
            page.locator(selector).screenshot(path=str(out))
            print(out)
        browser.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs"))
    out = Path(ap.parse_args().out)
    out.mkdir(parents=True, exist_ok=True)
    from analysis import synthetic as sy
    from analysis.compare import cloud_to_cloud, compare
    from analysis.params import AnalysisParams
    from analysis.pipeline import analyze
    from service.export.comparison import write_comparison
    from service.export.datasheet import write_datasheet

    spec, sampling = sy.preset("gediminas")
    tls = sy.generate(spec, sampling)
    report = analyze(tls.points, AnalysisParams(n_sides=spec.n_sides))
    als = sy.generate(spec, sy.Sampling.als())
    report_als = analyze(als.points, AnalysisParams(n_sides=spec.n_sides, segment_bounds=tuple(
        report.segmentation["bounds_m"])))
    with tempfile.TemporaryDirectory() as tmp:
        sheet = write_datasheet(report, tmp, tls.points, pdf=False)["datasheet.html"]
        _shoot(sheet, {f"section#{g}": out / f"datasheet-{g}.png" for g in GROUPS})
        c2c = cloud_to_cloud(tls.points, report, als.points, report_als, max_points=200_000)
        cmp = replace(compare(report, report_als), cloud_to_cloud=c2c.stats)
        page = write_comparison(cmp, Path(tmp) / "cmp", labels=("TLS", "ALS"), c2c=c2c,
                                sparse_report=report_als)["comparison.html"]
        _shoot(page, {"#fig-16": out / "comparison-fig16.png", "#fig-17": out / "comparison-fig17.png"})


if __name__ == "__main__":
    main()
