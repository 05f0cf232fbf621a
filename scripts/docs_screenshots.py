"""The README's screenshots of the demo tower's datasheet (docs/datasheet-*.png): the demo
tower of `make demo` (synthetic octagon, TLS-like, automatic segmentation), its datasheet,
each figure group photographed in Debian's headless Chromium with the network blocked; and
the TLS-vs-ALS comparison page's Fig. 16 and 17; and the front page (docs/front-{1280,390}.png)
of a real server in open mode with two analyses and their comparison done.

    .venv/bin/python scripts/docs_screenshots.py [--out docs] [--only datasheet|front]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu"]
VIEWPORT = {"width": 1100, "height": 1400}
GROUPS = ("summary", "pcse", "axial", "panels", "edges")


def _shoot(page_path: Path, shots: dict[str, Path]) -> None:
    """Screenshots of the page's elements (CSS selector -> file), nothing fetched."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        ctx = browser.new_context(viewport=VIEWPORT)
        ctx.route("**/*", lambda r: r.continue_() if r.request.url.startswith(("file:", "data:")) else r.abort())
        page = ctx.new_page()
        page.goto(page_path.as_uri())
        for selector, out in shots.items():
            page.locator(selector).screenshot(path=str(out))
            print(out)
        browser.close()


def _wait(client, path: str) -> None:
    for _ in range(600):
        if client.get(path).json()["status"] in ("succeeded", "failed", "cancelled"):
            return
        time.sleep(0.5)
    raise SystemExit(f"{path} did not end")


def front(out: Path) -> None:
    """A server in open mode on a free loopback port, two hexagon ALS epochs of one tower
    analysed and compared through the API, then the front page at 1280 and 390 px wide."""
    import httpx
    from playwright.sync_api import sync_playwright

    from analysis.simulate import synthetic as sy

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        server = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--port", str(port), "--data-dir", f"{tmp}/data"]
        )
        try:
            client = httpx.Client(base_url=url, timeout=60)
            for _ in range(120):
                try:
                    client.get("/v1/health")
                    break
                except httpx.TransportError:
                    time.sleep(0.5)
            spec, jobs = sy.preset("hexagon")[0], []
            for seed, day in ((7, "2025-05-14"), (8, "2026-06-02")):
                scan = sy.generate(spec, sy.Sampling.als(density=250.0, seed=seed))
                cloud = sy.write_cloud(scan.points, f"{tmp}/{day}.laz")
                params = {"n_sides": 6, "tower_id": "bell-tower", "survey_date": day, "sensor": "ALS"}
                with open(cloud, "rb") as f:
                    r = client.post("/v1/jobs", files={"file": (f"{day}.laz", f)}, data={"params": json.dumps(params)})
                jobs.append(r.json()["id"])
            for j in jobs:
                _wait(client, f"/v1/jobs/{j}")
            cmp = client.post("/v1/comparisons", json={"a": jobs[0], "b": jobs[1]}).json()["id"]
            _wait(client, f"/v1/comparisons/{cmp}")
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
                for width in (1280, 390):
                    ctx = browser.new_context(viewport={"width": width, "height": 900})
                    ctx.route("**/*", lambda r: r.continue_() if r.request.url.startswith(url) else r.abort())
                    page = ctx.new_page()
                    page.goto(url + "/")
                    page.wait_for_selector("[data-comparison] [data-status=succeeded]")
                    page.screenshot(path=str(out / f"front-{width}.png"), full_page=True)
                    print(out / f"front-{width}.png")
                    ctx.close()
                browser.close()
        finally:
            server.terminate()
            server.wait(30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--only", choices=("datasheet", "front"))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.only != "datasheet":
        front(out)
    if args.only != "front":
        datasheet(out)


def datasheet(out: Path) -> None:
    from analysis.compare.clouds import compare_clouds
    from analysis.compare.differences import compare
    from analysis.params import AnalysisParams
    from analysis.pipeline import analyze
    from analysis.simulate import synthetic as sy
    from service.export.pages.comparison import write_comparison
    from service.export.pages.datasheet import write_datasheet

    spec, sampling = sy.preset("gediminas")
    tls = sy.generate(spec, sampling)
    report = analyze(tls.points, AnalysisParams(n_sides=spec.n_sides))
    als = sy.generate(spec, sy.Sampling.als())
    report_als = analyze(
        als.points, AnalysisParams(n_sides=spec.n_sides, segment_bounds=tuple(report.segmentation["bounds_m"]))
    )
    with tempfile.TemporaryDirectory() as tmp:
        sheet = write_datasheet(report, tmp, tls.points, pdf=False)["datasheet.html"]
        _shoot(sheet, {f"section#{g}": out / f"datasheet-{g}.png" for g in GROUPS})
        clouds = compare_clouds(tls.points.copy(), report, als.points.copy(), report_als)
        cmp = replace(compare(report, report_als), cloud_to_cloud=clouds.c2c.stats)
        page = write_comparison(cmp, Path(tmp) / "cmp", labels=("TLS", "ALS"), clouds=clouds, report_a=report)[
            "comparison.html"
        ]
        _shoot(page, {"#fig-16": out / "comparison-fig16.png", "#fig-17": out / "comparison-fig17.png"})


if __name__ == "__main__":
    main()
