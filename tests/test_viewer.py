"""The viewer page in a real headless Chromium (Debian's, driven by Playwright) with
every request outside the page's own origin aborted: it loads, draws the tower in the walls'
colours, a click on a wall shows its properties (with sigmas when the report has them), and
nothing is logged as an error. Both the viewer.html beside the CLI outputs and
GET /v1/jobs/{id}/viewer of a real server are tested."""

from __future__ import annotations

import dataclasses
import io
import os
import shutil
import subprocess

import numpy as np
import pytest
from helpers import ROOT, offline_page
from PIL import Image
from service_helpers import KEYS, Server, submit, wait

from analysis.results import Report
from analysis.simulate import synthetic as sy
from service.export import colours, export_all
from service.export.ifc.model import element_guid
from service.export.options import ExportOptions
from service.export.viewer import write_viewer

VIEWPORT = {"width": 1200, "height": 800}
SIDE_PX = 400  # the side panel's width: the 3D view is the rest
BACKGROUND = (0xF4, 0xF4, 0xF4)
READY_MS = 60_000
# a pixel is "reddish" / "bluish" when one channel leads the other by this much (0-255)
HUE_MARGIN = 40
SIGMA_DN_DEG = 0.0123  # a planted sigma, to see it in the page


def _with_sigmas(report: Report) -> Report:
    """The report with a dn_deg sigma on every wall (the lead's uncertainty step fills them)."""
    segs = [
        dataclasses.replace(s, walls=[dataclasses.replace(w, dn_deg_sigma=SIGMA_DN_DEG) for w in s.walls])
        for s in report.segments
    ]
    return dataclasses.replace(report, segments=segs)


@pytest.fixture(scope="module")
def page_file(analysed, tmp_path_factory):
    _, _, rep = analysed("gediminas", "tls")
    report = _with_sigmas(Report.from_dict(rep))
    paths = export_all(report, tmp_path_factory.mktemp("viewer"), ExportOptions(sensor="TLS", datasheet_pdf="off"))
    return report, paths["viewer.html"]


def _open(browser, url: str, headers: dict | None = None):
    """A page at ``url`` with only its own origin reachable; returns (page, problems, blocked)."""
    origin = url.split("/v1/")[0] if url.startswith("http") else "file://"
    ctx = browser.new_context(viewport=VIEWPORT, extra_http_headers=headers or {})
    blocked, problems = [], []
    page = offline_page(ctx, lambda u: u.startswith(origin) or u.startswith(("data:", "blob:")), blocked, problems)
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=READY_MS)
    return page, problems, blocked


def _view_pixels(page) -> np.ndarray:

    img = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
    return img[:, : VIEWPORT["width"] - SIDE_PX]


def _check_page(page, report: Report, problems, blocked):
    walls = [w for s in report.segments for w in s.walls]
    assert page.evaluate("() => window.hbimViewer.walls") == len(walls)
    px = _view_pixels(page)
    drawn = (np.abs(px - BACKGROUND).sum(axis=2) > 30).mean()
    assert drawn > 0.05, f"only {drawn:.1%} of the view differs from the background"
    # the walls' colours: the map spans cool to warm, so both show
    rng = colours.legend(report)
    ts = [colours.wall_t(w, colours.DEFAULT_PARAMETER, rng) for w in walls]
    red = ((px[..., 0] - px[..., 2]) > HUE_MARGIN).mean()
    blue = ((px[..., 2] - px[..., 0]) > HUE_MARGIN).mean()
    assert max(ts) > 0.5 and min(ts) < -0.5
    assert red > 0.002 and blue > 0.002, (red, blue)
    # a click on a wall in front: its properties, the sigma beside the value
    hit = page.evaluate("() => window.hbimViewer.visibleWall()")
    assert hit is not None
    page.mouse.click(hit["x"], hit["y"])
    panel = page.locator("#properties")
    assert panel.get_attribute("data-guid") == hit["guid"]
    text = panel.inner_text()
    assert "NormalDeviation" in text and "WallLabel" in text and "Qto_WallBaseQuantities" in text
    assert f"\u00b1 {SIGMA_DN_DEG:.2g} \u00b0" in text, text[:600]
    # the legend is in physical units
    assert page.inner_text("#legend-max").endswith(" m")
    assert not problems, problems
    assert not blocked, blocked


def test_viewer_html_offline(browser, page_file):
    report, path = page_file
    page, problems, blocked = _open(browser, path.as_uri())
    _check_page(page, report, problems, blocked)
    # another parameter recolours the walls and the legend follows
    before = _view_pixels(page)
    page.select_option("#parameter", "NormalDeviation")
    assert (np.abs(_view_pixels(page) - before).sum(axis=2) > 30).mean() > 0.01
    assert page.evaluate("() => window.hbimViewer.parameter()") == "NormalDeviation"
    assert page.inner_text("#legend-max").endswith("\u00b0")
    page.screenshot(path=str(path.with_name("viewer.png")))
    page.context.close()


def test_viewer_starts_with_the_colour_parameter(browser, page_file, tmp_path):
    """The page opens with the walls coloured by the export's colour_parameter (the IFC's own
    surface colours), not always by the default; the legend is in that property's unit."""
    report, path = page_file
    other = write_viewer(path.with_name("model.ifc"), tmp_path / "viewer.html", "Pset_HBIMSymmetry", "rms_m")
    page, problems, blocked = _open(browser, other.as_uri())
    assert page.evaluate("() => window.hbimViewer.parameter()") == "PlaneFitRMS"
    assert page.eval_on_selector("#parameter", "s => s.value") == "PlaneFitRMS"
    assert page.inner_text("#legend-max").endswith(" m")
    assert not problems and not blocked, (problems, blocked)
    page.context.close()


def test_viewer_page_is_self_contained(page_file):
    _, path = page_file
    text = path.read_text()
    assert "http://" not in text.split("<script>")[0] and "https://" not in text.split("<script>")[0]
    assert "Content-Security-Policy" in text and "default-src 'none'" in text


def test_job_viewer_route(browser, tmp_path):
    """GET /v1/jobs/{id}/viewer of a real server (API keys on): 401 without a key, the page
    with it, and the page works in Chromium with only the server's origin reachable."""

    spec, _ = sy.preset("hexagon")
    syn = sy.generate(spec, sy.Sampling.als(density=250.0))
    cloud = sy.write_cloud(syn.points, tmp_path / "hexagon.laz")
    srv = Server(tmp_path / "data").start()
    try:
        with srv.client("alice") as c:
            r = submit(
                c,
                cloud,
                {
                    "n_sides": 6,
                    "segment_bounds": [float(z) for z in spec.bounds],
                    "tower_id": "route-test",
                    "datasheet_pdf": "off",
                },
            )
            assert r.status_code == 202, r.text
            job = wait(c, r.json()["id"])
            assert job["status"] == "succeeded", job
            assert "viewer.html" in job["artifacts"]
            url = f"{srv.url}/v1/jobs/{job['id']}/viewer"
            assert c.get(url).headers["content-type"].startswith("text/html")
        with srv.client(None) as anon:
            assert anon.get(url).status_code == 401
        with srv.client("bob") as other:
            assert other.get(url).status_code == 404
        report = Report.from_dict(srv.client("alice").get(f"/v1/jobs/{job['id']}/artifacts/report.json").json())
        page, problems, blocked = _open(browser, url, {"Authorization": f"Bearer {KEYS['alice']}"})
        assert page.evaluate("() => window.hbimViewer.walls") == 12
        px = _view_pixels(page)
        assert (np.abs(px - BACKGROUND).sum(axis=2) > 30).mean() > 0.05
        hit = page.evaluate("() => window.hbimViewer.visibleWall()")
        page.mouse.click(hit["x"], hit["y"])
        assert page.locator("#properties").get_attribute("data-guid") == hit["guid"]
        assert "NormalDeviation" in page.inner_text("#properties")
        assert not problems and not blocked, (problems, blocked)
        assert report.n_sides == 6 and report.tower_id == "route-test"  # tower_id through the API

        model = srv.client("alice").get(f"/v1/jobs/{job['id']}/artifacts/model.ifc").content
        assert element_guid(report, "IfcWall", "Wall 1-E").encode() in model
        page.context.close()
    finally:
        srv.stop()


def test_bundle_is_current(tmp_path):
    """service/export/viewer_assets/viewer.js is what `npm run build` in viewer/ makes from the lock
    file (committed so that a fresh clone, the Docker image and the worker have it)."""

    viewer = ROOT / "viewer"
    if shutil.which("node") is None or not (viewer / "node_modules" / "esbuild").is_dir():
        pytest.fail("the viewer's npm packages are not installed: run `make setup` (npm ci in viewer/)")
    committed = (ROOT / "service" / "export" / "viewer_assets" / "viewer.js").read_bytes()
    res = subprocess.run(
        ["npm", "run", "--silent", "build"],
        cwd=viewer,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "VIEWER_OUT": str(tmp_path) + "/"},
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "viewer.js").read_bytes() == committed
