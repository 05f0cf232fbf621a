"""The datasheet (spec 21): each figure draws the report's numbers (checked against
the report by means of their own, not by the code that drew them), every value is on the page
with its sigma, partial and imputed walls are marked, the figures are SVG files of their own,
and the page is self-contained."""

from __future__ import annotations

import base64
import dataclasses
import io
import os
import re
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from helpers import ROOT, offline_page
from PIL import Image

from analysis.quantities import at, scalar_estimates
from analysis.results import Report
from service.export import colours
from service.export.pages import figures
from service.export.pages.datasheet import FIGURES, start_datasheet, write_datasheet
from service.export.pages.page import STATUS_MARK, decimals, value_sigma

SVG = "{http://www.w3.org/2000/svg}"
XLINK = "{http://www.w3.org/1999/xlink}"
# the PCSE probes: a quarter of the wall in from each edge, at 30 % and 70 % of the segment's
# height (the synthetic walls have a window at their centre: there the depth is the recess's)
PROBE_U, PROBE_V = (0.25, 0.75), (0.3, 0.7)
# a cell's mean depth against the plane through the four edge depths: 3 mm noise over a few
# points, and ledges or outliers in a few cells
CELL_TOL_MM, CELL_SHARE = 3.0, 0.85
# the colour of a pixel read back as a depth, against the cell's depth: one step of the
# 256-colour map over the legend's range, and rounding
COLOUR_TOL_STEPS = 1.5


@pytest.fixture(scope="module")
def demo(analysed):
    syn, _, rep = analysed("gediminas", "tls")
    return Report.from_dict(rep), syn.points


@pytest.fixture(scope="module")
def sheet(demo, tmp_path_factory):
    report, points = demo
    return report, points, write_datasheet(report, tmp_path_factory.mktemp("sheet"), points, pdf=False)


def _by_id(svg_path) -> dict[str, ET.Element]:
    root = ET.parse(svg_path).getroot()
    return {e.get("id"): e for e in root.iter() if e.get("id")}


def _text(el: ET.Element) -> str:
    return "".join(t.text or "" for t in el.iter(SVG + "text"))


def _cardinal(report: Report) -> np.ndarray:
    """R_Z(2 c pi / N - theta), written out here (spec 10)."""
    a = 2 * report.cardinal_shift * np.pi / report.n_sides - np.radians(report.cardinal_angle_deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _wall_depth_mm(report: Report, s, w, u: float, v: float) -> tuple[float, float, float]:
    """(x_pcse, y_pcse, depth from z_ref in mm) of the wall's point at fraction u across and v
    up, from the report's edge quantities alone: the edges are at the theoretical half width
    w(y) moved by dl/2 and dm, their depths are the dz (spec 14); the plane between them."""
    a, h, n = report.side_length_m, report.apothem_m, report.n_sides
    y = s.h_bottom_m + v * (s.h_top_m - s.h_bottom_m)
    d0, d1 = s.reference_line
    centre = a * (2 * w.eta + 1) / 2

    def at_pos(pos, yy):
        g = h + d0 + d1 * yy
        half = g * np.tan(np.pi / n) + getattr(w, f"dl_{pos}_m") / 2
        mid = centre + getattr(w, f"dm_{pos}_m")
        return mid - half, mid + half, getattr(w, f"dz_{pos}_left_m"), getattr(w, f"dz_{pos}_right_m")

    lb, rb, zlb, zrb = at_pos("bot", s.h_bottom_m)
    lt, rt, zlt, zrt = at_pos("top", s.h_top_m)
    xl, xr = lb + v * (lt - lb), rb + v * (rt - rb)
    zl, zr = zlb + v * (zlt - zlb), zrb + v * (zrt - zrb)
    return xl + u * (xr - xl), y, 1000 * (zl + u * (zr - zl))


def _png_of(svg_path, image_id: str) -> tuple[np.ndarray, bool]:
    """The embedded PNG of an SVG image element as (rows, cols, 4), and whether the SVG flips
    it (row 0 at the bottom)."""
    el = _by_id(svg_path)[image_id]
    data = el.get(XLINK + "href").split("base64,", 1)[1]
    img = np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGBA")).astype(float)
    m = re.fullmatch(r"matrix\(([^)]*)\)", el.get("transform") or "")
    return img, m is not None and float(m.group(1).split()[3]) < 0


def _depth_of_colour(rgb: np.ndarray, rng_mm: float) -> float:
    """The depth (mm) whose colour on the map is nearest to ``rgb`` (0-255)."""
    table = np.array(colours.table(256)) * 255
    k = int(np.argmin(np.abs(table - rgb[:3]).sum(axis=1)))
    return -rng_mm + 2 * rng_mm * (k + 0.5) / 256  # entry k spans [k, k + 1) / 256 of the range


def test_pcse_image_draws_each_walls_depth(sheet):
    """Fig. 8/9: the cell at a point of a wall holds the depth the report's edge depths give
    there, and the image's pixel of that cell has that depth's colour."""
    report, points, paths = sheet
    raster = figures.pcse_raster(report, points)
    img, flipped = _png_of(paths["datasheet-pcse.svg"], "pcse-image")
    rows, cols = raster.depth_mm.shape
    assert img.shape[:2] == (rows, cols)
    near, checked = 0, 0
    for s in report.segments:
        for w in s.walls:
            for u in PROBE_U:
                for v in PROBE_V:
                    x, y, want = _wall_depth_mm(report, s, w, u, v)
                    ix, iy = int(x / raster.cell_m), int(y / raster.cell_m)
                    cell = raster.depth_mm[iy, ix]
                    if np.isnan(cell):
                        continue
                    checked += 1
                    near += abs(cell - want) < CELL_TOL_MM
                    px = img[iy if flipped else rows - 1 - iy, ix]
                    step = 2 * raster.range_mm / 256
                    seen = _depth_of_colour(px, raster.range_mm)
                    assert abs(seen - np.clip(cell, -raster.range_mm, raster.range_mm)) <= COLOUR_TOL_STEPS * step, (
                        s.index,
                        w.label,
                        seen,
                        cell,
                    )
    assert checked >= 0.9 * len(report.segments) * report.n_sides * 4
    assert near >= CELL_SHARE * checked, (near, checked)


def test_pcse_legend_is_in_millimetres_and_symmetric(sheet):
    report, points, paths = sheet
    text = paths["datasheet-pcse.svg"].read_text()
    assert "(mm)" in text and "reference line" in text
    raster = figures.pcse_raster(report, points)
    worst = max(abs(getattr(w, k)) for s in report.segments for w in s.walls for k in colours.DZ_KEYS)
    assert raster.range_mm == max(figures.PCSE_MIN_RANGE_MM, np.ceil(worst * 1000))


def test_axial_factor_values_and_lines(sheet):
    """Fig. 11: the printed dv, hz, dl and T are the report's to the printed precision, the
    lines run through the axis points (cardinal orientation, offsets exaggerated by the factor
    printed on the page)."""
    report, _, paths = sheet
    ids = _by_id(paths["datasheet-axis.svg"])
    for s in report.segments:
        assert _text(ids[f"axis-s{s.index}-dv_deg"]) == f"dv {s.axis.dv_deg:.4f}\u00b0"
        assert _text(ids[f"axis-s{s.index}-hz_deg"]) == f"hz {s.axis.hz_deg:.1f}\u00b0"
        assert _text(ids[f"axis-s{s.index}-dl_mm_per_m"]) == f"dl {s.axis.dl_mm_per_m:.3f} mm/m"
    for t in report.transitions:
        nums = [float(x) for x in re.findall(r"-?\d+\.\d+", _text(ids[f"axis-t{t.lower}-t_mm"]))]
        assert nums == pytest.approx([round(v, 2) for v in t.t_mm], abs=0.006)
    k = figures.exaggeration(report)
    fig = figures.axis_figure(report)
    rot, base = _cardinal(report), np.array(report.segments[0].axis.bottom)
    for comp, ax in enumerate(fig.axes[:2]):
        for s, line in zip(report.segments, ax.lines):
            xs, zs = line.get_data()
            b, t = rot @ (np.array(s.axis.bottom) - base), rot @ (np.array(s.axis.top) - base)
            assert xs == pytest.approx([b[comp] * k, t[comp] * k], abs=1e-9)
            assert zs == pytest.approx([b[2], t[2]], abs=1e-9)
    assert f"x{k:g}" in paths["datasheet.html"].read_text()


def test_plan_layout(sheet):
    """Fig. 12: each segment's polygon is its edges at its bottom height (cardinal frame),
    each wall's dN and label are printed where they belong."""
    report, _, paths = sheet
    ids = _by_id(paths["datasheet-plan.svg"])
    fig = figures.plan_figure(report)
    rot, base = _cardinal(report), np.array(report.segments[0].axis.bottom)
    lines = fig.axes[0].lines[1:]  # the first is the reference prism
    for s, line in zip(report.segments, lines):
        verts = []
        for e in sorted(s.edges, key=lambda e: e.walls[0]):
            p, v = np.array(e.point), np.array(e.direction)
            verts.append((rot @ (p + v * (s.z_bottom_m - p[2]) / v[2] - base))[:2])
        xs, ys = line.get_data()
        assert np.column_stack([xs, ys])[:-1] == pytest.approx(np.array(verts), abs=1e-9)
        for w in s.walls:
            assert _text(ids[f"plan-s{s.index}-w{w.eta}"]) == f"{w.dn_deg:.2f}\u00b0"
    for w in report.segments[0].walls:
        assert _text(ids[f"plan-label-w{w.eta}"]) == w.label


def test_edge_factor_arrows(sheet):
    """Fig. 13/14: every arrow's label is the report's value (mm with one decimal, degrees with
    three), and its colour is that value's on the diverging map of the figure's range."""
    report, _, paths = sheet
    ids = _by_id(paths["datasheet-edges.svg"])
    rng = figures.edge_range_mm(report)
    table = np.array(colours.table(256))
    drawn = 0
    for s in report.segments:
        for w in s.walls:
            for key in figures.EDGE_LENGTH_KEYS:
                value = getattr(w, key)
                gid = f"s{s.index}-w{w.eta}-{key}"
                if not key.startswith("dm_"):
                    assert float(_text(ids[gid])) == pytest.approx(round(value * 1000, 1), abs=0.051), gid
                stroke = re.search(r"stroke: (#[0-9a-f]{6})", ET.tostring(ids[gid + "-arrow"], encoding="unicode"))
                rgb = np.array([int(stroke.group(1)[i : i + 2], 16) for i in (1, 3, 5)]) / 255
                want = table[int(np.clip((value * 1000 / rng + 1) / 2, 0, 1) * 255)]
                assert np.abs(rgb - want).max() < 2.5 / 255 + 1 / 64, (gid, rgb, want)
                drawn += 1
            for pos in ("bot", "top"):
                assert float(_text(ids[f"s{s.index}-w{w.eta}-delta_{pos}_deg"])) == pytest.approx(
                    round(getattr(w, f"delta_{pos}_deg"), 3), abs=0.00051
                )
    assert drawn == len(report.segments) * report.n_sides * len(figures.EDGE_LENGTH_KEYS)


def test_every_value_with_its_sigma(sheet):
    """Every scalar estimate of the tower, each axis and each wall is on the page as
    'value ± sigma' (lengths in mm)."""
    report, _, paths = sheet
    text = paths["datasheet.html"].read_text()
    assert value_sigma(report.cardinal_angle_deg, report.cardinal_angle_deg_sigma) in text
    for s in report.segments:
        for q in scalar_estimates("axis"):
            scale = 1000.0 if q.unit == "m" else 1.0
            assert value_sigma(getattr(s.axis, q.key), getattr(s.axis, q.sigma_key), scale) in text, q.key
        for w in s.walls:
            for q in scalar_estimates("wall"):
                scale = 1000.0 if q.unit == "m" else 1.0
                got = value_sigma(getattr(w, q.key), getattr(w, q.sigma_key), scale)
                assert got in text and "\u00b1" in got, (s.index, w.label, q.key)
    for t in report.transitions:
        for v, sv in zip(t.t_mm, t.t_mm_sigma):
            assert value_sigma(v, sv) in text


def test_value_sigma_prints_sigma_with_two_digits():
    assert value_sigma(0.0736658, 0.000347) == "0.07367 \u00b1 0.00035"
    assert value_sigma(94.7675, 0.2151) == "94.77 \u00b1 0.22"
    assert value_sigma(0.0211, 0.000202, 1000.0) == "21.10 \u00b1 0.20"
    assert value_sigma(None, 0.1) == "\u2014"
    assert decimals(None, 12.5) == 2 and decimals(12.0) == 0


def test_partial_and_imputed_walls_are_marked(demo, tmp_path):
    report, points = demo
    seg = report.segments[1]
    walls = [dataclasses.replace(w, status={1: "partial", 2: "imputed"}.get(w.eta, "measured")) for w in seg.walls]
    marked = dataclasses.replace(
        report, segments=[report.segments[0], dataclasses.replace(seg, walls=walls), *report.segments[2:]]
    )
    text = write_datasheet(marked, tmp_path, points[:20000], pdf=False)["datasheet.html"].read_text()
    label1, label2 = walls[1].label, walls[2].label
    assert f'<tr class="partial"><td class=l>{label1}{STATUS_MARK["partial"]}</td>' in text
    assert f'<tr class="imputed"><td class=l>{label2}{STATUS_MARK["imputed"]}</td>' in text
    assert text.count('<tr class="imputed">') == 3 and text.count('<tr class="partial">') == 3  # 3 wall tables
    assert "imputed: not seen" in text


def test_files_and_self_contained(sheet):
    """One SVG per figure, the page inline and offline: no script, no URL to fetch, a CSP
    that forbids any, a print stylesheet with a page break per figure group."""
    report, _, paths = sheet
    assert {f"datasheet-{f}.svg" for f in FIGURES} <= set(paths)
    for f in FIGURES:
        root = ET.parse(paths[f"datasheet-{f}.svg"]).getroot()
        assert root.tag == SVG + "svg"
    text = paths["datasheet.html"].read_text()
    assert "<script" not in text and not re.search(r"""(src|href)=["'](https?:|//)""", text)
    assert "default-src 'none'" in text and "@media print" in text and "break-before: page" in text
    for fig_id in ("fig-pcse", "fig-axis", "fig-plan", "fig-edges"):
        assert f'<figure id="{fig_id}"><svg' in text
    ids = re.findall(r'id="([^"]+)"', text)
    assert len(ids) == len(set(ids)), "element ids repeat on the page"


def test_without_points_no_pcse_image(demo, tmp_path):
    report, _ = demo
    paths = write_datasheet(report, tmp_path, None, pdf=False)
    assert "datasheet-pcse.svg" not in paths
    assert 'id="fig-pcse"' in paths["datasheet.html"].read_text()


def test_same_report_same_files(demo, tmp_path):
    report, points = demo
    a = write_datasheet(report, tmp_path / "a", points, pdf=False)
    b = write_datasheet(report, tmp_path / "b", points, pdf=False)
    for name in a:
        assert a[name].read_bytes() == b[name].read_bytes(), name


def test_every_wall_quantity_has_a_column():
    """The wall tables cover every scalar wall estimate of the quantity table."""
    from service.export.pages.datasheet import WALL_TABLES

    shown = {k for _, keys in WALL_TABLES for k in keys}
    assert {q.key for q in scalar_estimates("wall")} == shown
    assert all(q.key in {x.key for x in at("wall")} for q in scalar_estimates("wall"))


# --- in a real browser ---------------------------------------------------------------------
# A4 at Chromium's 96 dpi, what the print stylesheet lays out for
VIEWPORT = {"width": 1100, "height": 1400}
# a figure is drawn when its screenshot's grey levels spread at least this much (0-255)
MIN_PIXEL_STD = 20.0
GROUPS = ("summary", "pcse", "axial", "panels", "edges")
REALISTIC = "tls-top-unseen"


def _pdf_pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type\s*/Page\b(?!s)", pdf))


def _check_in_browser(browser, paths, shots=None):
    """Open the datasheet with every request outside the file aborted: each figure is there
    and not blank, no console error, nothing fetched."""
    ctx = browser.new_context(viewport=VIEWPORT)
    blocked, problems = [], []
    page = offline_page(
        ctx, lambda u: u == paths["datasheet.html"].as_uri() or u.startswith("data:"), blocked, problems
    )
    page.goto(paths["datasheet.html"].as_uri())
    page.wait_for_load_state("load")
    for group_id in GROUPS:
        assert page.locator(f"section#{group_id}").count() == 1, group_id
    for fig_id in ("fig-pcse", "fig-axis", "fig-plan", "fig-edges"):
        el = page.locator(f"#{fig_id} svg")
        assert el.count() == 1, fig_id
        png = el.screenshot()
        grey = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
        assert grey.std() > MIN_PIXEL_STD, (fig_id, grey.std())
        if shots is not None:
            (shots / f"datasheet-{fig_id}.png").write_bytes(png)
    assert not problems, problems
    assert not blocked, blocked
    ctx.close()


def test_demo_datasheet_in_chromium(browser, sheet, tmp_path):
    report, points, _ = sheet
    paths = write_datasheet(report, tmp_path, points, pdf=True)
    _check_in_browser(browser, paths)
    assert "datasheet.pdf" in paths, "Chromium is here: the datasheet is printed"
    pages = _pdf_pages(paths["datasheet.pdf"].read_bytes())
    assert pages >= len(GROUPS), pages


def test_realistic_scan_datasheet_in_chromium(browser, scans, tmp_path):
    """A simulated TLS survey whose upper walls are not seen (analysis.simulate): partial or
    imputed walls are marked on the page, which still renders whole."""
    syn = scans.scan(REALISTIC)[0]
    report = Report.from_dict(scans.report(REALISTIC, False))
    paths = write_datasheet(report, tmp_path, syn.points, pdf=True)
    _check_in_browser(browser, paths)
    text = paths["datasheet.html"].read_text()
    marked = [w for s in report.segments for w in s.walls if (w.status or "measured") != "measured"]
    assert marked, "the scenario has walls seen in part"
    for w in marked:
        assert f'<tr class="{w.status}"><td class=l>{w.label}{STATUS_MARK[w.status]}</td>' in text
    assert _pdf_pages(paths["datasheet.pdf"].read_bytes()) >= len(GROUPS)


@pytest.mark.chromium
def test_a_warm_chromium_prints_the_datasheet_and_ends(sheet, tmp_path):
    """The PDF printed by a Chromium started ahead (service.export.pages.devtools, over its DevTools
    pipe) has a page per figure group like the cold print; the browser is gone after close();
    a browser that died prints nothing and the HTML stays the datasheet."""
    from service.export.pages.devtools import Browser

    report, points, _ = sheet
    browser = Browser.start()
    assert browser is not None, "Chromium is here"
    try:
        _, printing = start_datasheet(report, tmp_path / "warm", points, browser=browser)
        pdf = printing.result()
        assert pdf is not None and _pdf_pages(pdf.read_bytes()) >= len(GROUPS)
        pid = browser.proc.pid
    finally:
        browser.close()
    assert browser.proc is None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    dead = Browser.start()
    dead.proc.kill()
    dead.proc.wait()
    paths, printing = start_datasheet(report, tmp_path / "dead", points, browser=dead)
    assert printing.result() is None and not (tmp_path / "dead" / "datasheet.pdf").exists()
    assert paths["datasheet.html"].is_file()
    dead.close()


@pytest.mark.chromium
def test_a_warm_chromium_dies_with_the_process_that_started_it(tmp_path):
    """An analysis child killed mid-run (the worker's timeout, the memory cap, kill -9) leaves no
    Chromium behind: the browser ends when its DevTools pipe closes."""
    code = (
        "import sys, time\nfrom service.export.pages.devtools import Browser\nb = Browser.start()\n"
        "print(b.proc.pid, flush=True)\ntime.sleep(60)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    pid = int(child.stdout.readline())
    os.kill(pid, 0)  # running
    child.kill()
    child.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if not _running(pid):
            return
        time.sleep(0.1)
    os.kill(pid, 9)
    pytest.fail("the browser outlived the process that started it")


def _running(pid: int) -> bool:
    """Alive and not a zombie (an orphan's exit is reaped by whatever PID 1 this machine has)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state != "Z"


@pytest.mark.chromium
def test_a_cancelled_warm_print_leaves_no_pdf_and_no_browser(sheet, tmp_path):
    """The export failed while the PDF printed (export_all cancels it): no PDF, the browser
    gone, the print's thread ended."""
    from service.export.pages.devtools import Browser

    report, points, _ = sheet
    browser = Browser.start()
    _, printing = start_datasheet(report, tmp_path, points, browser=browser)
    pid = browser.proc.pid
    printing.cancel()
    assert browser.proc is None and not _running(pid)
    assert printing.result() is None and not (tmp_path / "datasheet.pdf").exists()
