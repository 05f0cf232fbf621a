"""Comparisons with sigmas: a TLS and an ALS scan of one tower agree within the ALS
tolerances, a second epoch with planted changes flags exactly what the changes move, and the
comparison's files (JSON, CSV, HTML with Fig. 15-17, c2c.csv) hold the numbers; the CLI
writes the same files."""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from contract import COMPARISON_FILES
from tolerances import ONLY_IF, TOL, family

from analysis.compare.c2c import C2C_MAX_POINTS, C2C_VOXEL_M, c2c_cloud, c2c_nn
from analysis.compare.clouds import compare_clouds
from analysis.compare.differences import DIAGNOSTICS, SIGNIFICANCE, compare
from analysis.core.geometry import line_at_z
from analysis.errors import InputError
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.prepare.preprocess import prepare_file
from analysis.reference.edges import edges
from analysis.results import Report
from analysis.simulate import synthetic as sy
from service.export.pages.comparison import FIG15, write_comparison

# the planted changes of the second epoch: segment 2 leans 0.05 deg more (towards its lean's
# azimuth), wall j = 2 of segment 3 stands 5 mm further out
TILT_SEGMENT, TILT_DEG = 2, 0.05
MOVED_SEGMENT, MOVED_WALL, MOVE_M = 3, 2, 0.005
# the recovered planted changes, against what was planted
TILT_TOL_DEG, MOVE_TOL_M = 0.005, 0.0025
# the share of flagged differences for two sensors of one unchanged tower
MAX_FLAGGED_SHARE = 0.05
EDGE_KEYS = ("dl_", "dm_", "delta_", "dz_")


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def second_epoch(syn: sy.Synthetic) -> np.ndarray:
    """The same scan (same points, same noise) of the tower after the planted changes: segment
    TILT_SEGMENT's points turned by TILT_DEG about the horizontal line through its bottom
    centre, perpendicular to its lean; the points of wall MOVED_WALL of MOVED_SEGMENT moved
    MOVE_M along that wall's outward normal."""
    geo, spec = syn.geometry, syn.spec
    origin = np.array(spec.origin)
    loc = syn.points - origin
    out = loc.copy()
    i = TILT_SEGMENT - 1
    lo, hi = geo.bounds[i], geo.bounds[i + 1]
    inside = (loc[:, 2] >= lo) & (loc[:, 2] < hi)
    p, v = edges(geo.normals[i], geo.d[i], lo)
    centre = line_at_z(p, v, np.full(len(p), lo)).mean(axis=0)
    ta = np.radians(spec.segments[i].tilt_azimuth_deg)
    rot = _rotation(np.array([-np.sin(ta), np.cos(ta), 0.0]), np.radians(TILT_DEG))
    out[inside] = (loc[inside] - centre) @ rot.T + centre
    k = MOVED_SEGMENT - 1
    n, d = geo.normals[k], geo.d[k]
    dist = loc @ n.T + d
    on_wall = (
        (loc[:, 2] >= geo.bounds[k])
        & (loc[:, 2] < geo.bounds[k + 1])
        & (np.argmin(np.abs(dist), axis=1) == MOVED_WALL)
        & (np.abs(dist[:, MOVED_WALL]) < 0.05)
    )
    out[on_wall] += MOVE_M * n[MOVED_WALL]
    return out + origin


@pytest.fixture(scope="module")
def epochs(analysed):
    syn, _, rep = analysed("gediminas", "tls")
    a = Report.from_dict(rep)
    b = analyze(second_epoch(syn), AnalysisParams(n_sides=8, segment_bounds=tuple(syn.spec.bounds)))
    normal = syn.geometry.normals[MOVED_SEGMENT - 1][MOVED_WALL]
    eta = int(np.argmax([np.dot(w.plane[:3], normal) for w in a.segments[MOVED_SEGMENT - 1].walls]))
    return syn, a, b, eta


@pytest.fixture(scope="module")
def tls_als(analysed):
    syn_t, _, tls = analysed("gediminas", "tls")
    syn_a, truth_a, als = analysed("gediminas", "als")
    return syn_t, Report.from_dict(tls), syn_a, Report.from_dict(als), truth_a


def _tested(cmp):
    return [r for r in cmp.rows if r.significant is not None]


def test_tls_against_als_within_the_als_tolerances(tls_als):
    """Every difference within the ALS tolerance plus the TLS one: each scan is within its own
    tolerance of the truth, so that sum is what their difference can be held to (measured: the
    largest is ds_deg at 1.02 x the ALS tolerance alone, 20.4 deg; every other family 0.06-0.90)."""
    _, tls, _, als, truth = tls_als
    cmp = compare(tls, als)
    worst: dict[str, float] = {}
    true = {(s["index"], w["eta"]): w for s in truth["segments"] for w in s["walls"]}
    true_axis = {s["index"]: s["axis"] for s in truth["segments"]}
    for r in cmp.rows:
        fam = family(r.key.split("[")[0])
        if fam not in TOL or r.diff is None:
            continue
        cond = ONLY_IF.get(r.key)  # a tolerance applies where the quantity is well defined
        if cond and (true[(r.segment, r.wall)] if r.level == "wall" else true_axis[r.segment])[cond[0]] < cond[1]:
            continue
        worst[fam] = max(worst.get(fam, 0.0), abs(r.diff) / (TOL[fam][1] + TOL[fam][0]))
    assert set(worst) == set(TOL)
    assert max(worst.values()) <= 1.0, worst


def test_tls_against_als_few_flagged(tls_als):
    """Measured: 16 of 470 (3.4 %; 0.4-3.4 % over seed pairs 1-8, 1.8 % pooled). It was 16 %:
    the wall inliers' surface rule dropped the ALS slivers of the patch grid, biasing every ALS
    wall by about half a sigma (tower.Patches), and dz carried the shift of the reference line
    between what the two scans see (3.6 mm at
    the top segment's top; compare.reference_shifts)."""
    _, tls, _, als, _ = tls_als
    cmp = compare(tls, als)
    share = len(cmp.flagged()) / len(_tested(cmp))
    assert share < MAX_FLAGGED_SHARE, f"{share:.1%} of {len(_tested(cmp))} differences flagged"


def _footprint(r, eta: int) -> bool:
    """What the planted changes move: the tilted segment's lean (dv, dl and its azimuth hz)
    and the axis offsets T at its top; in the segment of the moved wall, the edges of that wall
    and its neighbours, and, since the segment's axis and reference line move with the wall,
    every wall's axis offset (dm, delta) and edge depth (dz) and the offset T at its bottom."""
    if r.level == "axis":
        return r.segment == TILT_SEGMENT and r.key in ("dv_deg", "dl_mm_per_m", "hz_deg")
    if r.level == "transition":
        return r.segment in (TILT_SEGMENT, MOVED_SEGMENT)
    if r.level == "wall" and r.segment == MOVED_SEGMENT:
        near = (r.wall - eta) % 8 in (0, 1, 7)
        return r.key.startswith(EDGE_KEYS) if near else r.key.startswith(("dm_", "delta_", "dz_"))
    return False


def test_planted_changes_are_flagged_and_nothing_else(epochs):
    _, a, b, eta = epochs
    cmp = compare(a, b)
    flagged = {(r.level, r.segment, r.wall, r.key) for r in cmp.flagged()}
    # the planted changes themselves, recovered
    dv = next(r for r in cmp.select("axis", TILT_SEGMENT) if r.key == "dv_deg")
    assert dv.significant and abs(dv.diff - TILT_DEG) < TILT_TOL_DEG
    assert ("axis", TILT_SEGMENT, None, "dl_mm_per_m") in flagged
    assert any(k[0] == "transition" and k[1] == TILT_SEGMENT for k in flagged)
    moved = {r.key: r for r in cmp.select("wall", MOVED_SEGMENT, eta)}
    for key in ("dz_bot_left_m", "dz_bot_right_m", "dz_top_left_m", "dz_top_right_m", "dl_bot_m", "dl_top_m"):
        assert moved[key].significant, key
    # the wall's depth moves out by MOVE_M less what the segment's axis and reference line take
    assert 0 < moved["dz_top_left_m"].diff < MOVE_M + MOVE_TOL_M
    # and nothing outside what they move
    outside = [r for r in cmp.flagged() if not _footprint(r, eta)]
    assert not outside, [(r.level, r.segment, r.label, r.key, round(r.z, 1)) for r in outside]
    # the other segments' walls and axes, the tilted segment's walls: unchanged, unflagged
    for r in _tested(cmp):
        if r.level == "wall" and r.segment != MOVED_SEGMENT:
            assert not r.significant


def test_sigma_and_flag_of_a_difference(epochs):
    _, a, b, _ = epochs
    cmp = compare(a, b)
    for r in cmp.rows:
        if r.level == "axis" and r.key == "dv_deg":
            sa = a.segments[r.segment - 1].axis.dv_deg_sigma
            sb = b.segments[r.segment - 1].axis.dv_deg_sigma
            assert r.sigma == pytest.approx(math.hypot(sa, sb))
            assert r.significant == (abs(r.diff) > SIGNIFICANCE * r.sigma)
        if r.key in DIAGNOSTICS:
            assert r.significant is None and r.sigma is not None


def test_json_and_csv_hold_every_difference(epochs, tmp_path):
    _, a, b, _ = epochs
    cmp = compare(a, b)
    data = cmp.to_dict()
    w = data["segments"][0]["walls"][0]
    assert {"dz_top_left_m", "dz_top_left_m_sigma", "dz_top_left_m_significant"} <= set(w)
    assert data["significant"]["count"] == len(cmp.flagged())
    rows = list(csv.DictReader(io.StringIO(cmp.to_csv())))
    assert len(rows) == len(cmp.rows)
    for row, r in zip(rows, cmp.rows):
        assert row["quantity"] == r.key and row["level"] == r.level
        if r.diff is not None:
            assert float(row["b_minus_a"]) == r.diff and float(row["a"]) == r.a and float(row["b"]) == r.b
        assert row["significant"] == ("" if r.significant is None else str(r.significant).lower())
    n = len(a.segments) * 8
    assert sum(1 for row in rows if row["level"] == "wall" and row["quantity"] == "dn_deg") == n


@pytest.fixture(scope="module")
def tls_als_clouds(tls_als):
    """The TLS/ALS pair's cloud comparison (registration, M3C2, C2C)."""
    syn_t, tls, syn_a, als, _ = tls_als
    return compare_clouds(syn_t.points.copy(), tls, syn_a.points.copy(), als)


def test_comparison_files_and_figures(tls_als, tls_als_clouds, tmp_path):
    _, tls, _, als, _ = tls_als
    clouds = tls_als_clouds
    cmp = replace(compare(tls, als), cloud_to_cloud=clouds.c2c.stats)
    paths = write_comparison(cmp, tmp_path, labels=("TLS", "ALS"), clouds=clouds, report_a=tls)
    assert COMPARISON_FILES <= set(paths)
    html = paths["comparison.html"].read_text()
    for fig_id in ("fig-15", "fig-16", "fig-17"):
        assert f'<figure id="{fig_id}"><svg' in html
    assert "<script" not in html and "default-src 'none'" in html
    data = json.loads(paths["comparison.json"].read_text())
    c2c = data["cloud_to_cloud"]
    assert c2c["from"] == "b" and c2c["points"] == C2C_MAX_POINTS and c2c["method"] == "point_to_plane"
    assert {"registration", "m3c2", "c2c_nn", "cloud_warnings"} <= set(data)
    lines = paths["c2c.csv"].read_text().splitlines()
    assert lines[0] == "x,y,z,x_pcse,y_pcse,distance_m" and len(lines) == C2C_MAX_POINTS + 1
    d = np.abs(np.array([float(x.split(",")[5]) for x in lines[1:]]))
    thr = c2c["threshold_m"]
    at_thr = np.count_nonzero(np.abs(d - thr) <= 1e-6) / len(d)  # the file prints micrometres: these may round in
    assert abs((d <= thr).mean() - c2c["fraction_within"]) <= at_thr + 1e-12


def test_fig15_draws_the_differences(tls_als):
    """Fig. 15: each wall's point is its B - A (mm or %), flagged ones red."""
    from service.export.pages.comparison import SIGNIFICANT_COLOUR, differences_figure

    _, tls, _, als, _ = tls_als
    cmp = compare(tls, als)
    fig = differences_figure(cmp, FIG15, "Edge lengths")
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.lines if ln.get_gid()}
    for r in cmp.rows:
        if r.level != "wall" or r.key not in FIG15 or r.diff is None:
            continue
        ln = lines[f"cmp-{r.key}-s{r.segment}-w{r.wall}"]
        scale = 1000.0 if r.unit == "m" else 1.0
        assert ln.get_ydata()[0] == pytest.approx(r.diff * scale)
        assert (ln.get_color() == SIGNIFICANT_COLOUR) == bool(r.significant)


def test_cli_compare_writes_the_files(analysed, tmp_path):
    _, _, tls = analysed("gediminas", "tls")
    _, _, als = analysed("gediminas", "als")
    (tmp_path / "a.json").write_text(json.dumps(tls))
    (tmp_path / "b.json").write_text(json.dumps(als))
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "service.cli",
            "compare",
            str(tmp_path / "a.json"),
            str(tmp_path / "b.json"),
            "--out",
            str(tmp_path / "cmp"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    for name in ("comparison.json", "comparison.csv", "comparison.html"):
        assert (tmp_path / "cmp" / name).is_file(), name
    data = json.loads((tmp_path / "cmp" / "comparison.json").read_text())
    assert data == json.loads(json.dumps(compare(Report.from_dict(tls), Report.from_dict(als)).to_dict()))


def test_fig17_draws_the_m3c2_distances(tls_als_clouds):
    """Fig. 17: one pixel per core cell, coloured by its M3C2 distance where significant, grey
    where within its LoD95, transparent where no core point is."""
    import base64
    import xml.etree.ElementTree as ET

    from matplotlib.colors import Normalize
    from PIL import Image

    from service.export.pages import figures
    from service.export.pages.distance_map import GREY, distance_raster, m3c2_figure

    clouds = tls_als_clouds
    dist, sig, _, scale = distance_raster(clouds)
    root = ET.fromstring(figures.svg_text(m3c2_figure(clouds, 8, 4.6)))
    image = next(e for e in root.iter() if e.get("id") == "m3c2-image")
    data = image.get("{http://www.w3.org/1999/xlink}href").split("base64,", 1)[1]
    img = np.asarray(Image.open(io.BytesIO(base64.b64decode(data))).convert("RGBA")).astype(float)
    assert img.shape[:2] == dist.shape  # one PNG pixel per cell, row 0 first (the SVG flips it to the bottom)
    norm = Normalize(-scale, scale)
    core = clouds.distances.core
    rows, cols = core.row - core.row.min(), core.col - core.col.min()
    checked = {True: 0, False: 0}
    for r, c, d, s in list(zip(rows, cols, clouds.distances.distance, clouds.distances.significant))[::7]:
        if not np.isfinite(d):  # a core point with no point of one cloud in its cylinder: not drawn
            assert img[r, c, 3] == 0
            continue
        want = np.array(figures.CMAP(norm(d * 1000)) if s else GREY) * 255
        assert np.abs(img[r, c] - want).max() <= 2.0, (r, c)
        checked[bool(s)] += 1
    assert checked[True] > 20 and checked[False] > 200
    empty = ~np.isfinite(dist)
    assert empty.any() and (img[empty][:, 3] == 0).all()


# --- a tower's history (analysis.compare.history, history.html) --------------------------------------
def test_history_follows_the_epochs(epochs, analysed):
    """Epoch 1, epoch 2 (the planted changes) and a hexagon analysis under the same name: the
    hexagon is listed as not comparable, the changes are the comparison's differences and flags,
    the trend plot draws each series' values."""
    from analysis.compare.history import trend
    from service.export.pages.history import history_html, trend_figure

    _, a, b, _ = epochs
    _, _, hexa = analysed("hexagon", "als")
    tr = trend([("e2", 2000.0, b), ("hex", 3000.0, Report.from_dict(hexa)), ("e1", 1000.0, a)])
    assert [e.name for e in tr.epochs] == ["e1", "e2", "hex"]
    assert [e.comparable for e in tr.epochs] == [True, True, False] and "N = 8 and N = 6" in tr.epochs[2].reason
    diffs = {(r.level, r.key, r.segment, r.wall): r for r in compare(a, b).rows}
    for s in tr.series:
        first, second = s.points
        assert first.change is None and first.significant is None
        d = diffs[(s.level, s.key, s.segment, s.wall)]
        assert (second.change, second.change_sigma, second.significant) == (d.diff, d.sigma, d.significant)
    flagged = {(s.level, s.key, s.segment) for s, _ in tr.flagged()}
    assert ("axis", "dv_deg", TILT_SEGMENT) in flagged and ("axis", "dv_deg", 1) not in flagged
    fig = trend_figure(tr)
    lines = {ln.get_gid(): ln for ax in fig.axes for ln in ax.lines if ln.get_gid()}
    for s in tr.series:
        if s.key == "dl_mm_per_m":  # dv in other units: in the JSON, not plotted
            continue
        gid = f"trend-{s.level}-{s.key}-s{s.segment}" + ("" if s.wall is None else f"-w{s.wall}")
        scale = 1000.0 if s.unit == "m" else 1.0
        assert list(lines[gid].get_ydata()) == pytest.approx([p.value * scale for p in s.points])
    page = history_html("8-gon", tr)
    assert 'id="fig-trend"' in page and "<script" not in page and "N = 8 and N = 6" in page


def test_a_cloud_against_itself_is_zero_whatever_the_cap(tls_als):
    """The cap samples the points distances are measured from, not the cloud they are measured
    to: the same cloud twice gives zero distance (and the statistics of the cap estimate the
    whole's)."""
    syn_t, tls, syn_a, als, _ = tls_als
    same = c2c_nn(syn_t.points, tls, syn_t.points, tls, max_points=20_000)
    assert same.stats["points"] == 20_000 and same.distances.max() == 0.0
    whole = c2c_nn(syn_t.points, tls, syn_a.points, als)
    capped = c2c_nn(syn_t.points, tls, syn_a.points, als, max_points=50_000)
    assert capped.stats["fraction_within"] == pytest.approx(whole.stats["fraction_within"], abs=0.01)
    assert capped.stats["median_m"] == pytest.approx(whole.stats["median_m"], abs=0.001)


def test_a_reference_line_shift_is_not_a_change(analysed):
    """Every edge depth of a segment at one height shifted by the same 4 mm (the reference
    line's level, as when a second scan sees other parts of the walls; dl moves with the
    reference prism's width, 2 tan(pi/N) of it): no difference flagged, the shift reported.
    One edge moved 5 mm more than the rest is still a change."""
    _, _, rep = analysed("gediminas", "tls")
    a = Report.from_dict(rep)
    shift, seg, n = 0.004, 2, rep["n_sides"]
    moved = copy.deepcopy(rep)
    for w in moved["segments"][seg - 1]["walls"]:
        for side in ("left", "right"):
            w[f"dz_top_{side}_m"] += shift
        w["dl_top_m"] += 2 * math.tan(math.pi / n) * shift
    moved["segments"][seg - 1]["walls"][3]["dz_top_left_m"] += 0.005
    cmp = compare(a, Report.from_dict(moved))
    assert cmp.shifts[(seg, "top")][0] == pytest.approx(shift, abs=1e-9)
    assert cmp.shifts[(seg, "bot")][0] == 0.0
    assert [(r.segment, r.wall, r.key) for r in cmp.flagged()] == [(seg, 3, "dz_top_left_m")]
    assert cmp.to_dict()["segments"][seg - 1]["reference_shift_m"]["top"] == pytest.approx(shift, abs=1e-9)


def test_distances_read_the_clouds_through_the_voxel_grid(tls_als, tmp_path):
    """The clouds of a comparison stream into the voxel grid (memory: the grid's): every point
    of a cloud 4 times denser than the 1 cm grid falls into a cell of it, the centroids are
    what the analysis prepares, and a file against its reordered copy is 0 apart."""
    syn, tls = tls_als[0], tls_als[1]
    rng = np.random.default_rng(3)
    dense = np.repeat(syn.points, 4, axis=0) + rng.normal(0, 0.001, (4 * len(syn.points), 3))
    a = sy.write_cloud(dense, tmp_path / "a.laz")
    b = sy.write_cloud(dense[rng.permutation(len(dense))], tmp_path / "b.laz")
    pa, pb = c2c_cloud(a), c2c_cloud(b)
    prep = prepare_file(a, C2C_VOXEL_M)
    assert len(pa) == len(prep.points) < len(dense) / 2
    assert np.allclose(pa, prep.points.astype(float) + prep.origin, rtol=0, atol=1e-9)
    c2c = c2c_nn(pa, tls, pb, tls)
    assert c2c.stats["fraction_within"] == 1.0 and c2c.stats["mean_m"] < 1e-5


def test_a_magnitude_is_tested_by_its_signed_quantity(analysed):
    """dl_pct = 100 |dl| / 2w: when dl changes sign its magnitude barely moves, and a magnitude
    near zero is not normal; it is flagged exactly where dl is."""
    _, _, rep = analysed("gediminas", "tls")
    moved = copy.deepcopy(rep)
    w = moved["segments"][0]["walls"][2]
    w["dl_top_m"] += 0.02
    w["dl_top_pct"] += 0.5  # a magnitude moved by less than its own 2 sigma would tell
    cmp = compare(Report.from_dict(rep), Report.from_dict(moved))
    flagged = {(r.segment, r.wall, r.key) for r in cmp.flagged()}
    assert flagged == {(1, 2, "dl_top_m"), (1, 2, "dl_top_pct")}


def test_an_analysis_without_sigmas_is_not_compared(analysed):
    """uncertainty off gives no sigmas: a comparison would flag nothing ("0 differences beyond
    2 sigma") and its registration would call every direction unconstrained. It is refused with
    the side and the remedy, and a tower's history lists such an epoch as not comparable."""
    from analysis.compare.history import trend

    _, _, rep = analysed("hexagon", "als")
    with_sigmas = Report.from_dict(rep)
    without = replace(with_sigmas, uncertainty_method=None)
    for a, b, side in ((without, with_sigmas, "a"), (with_sigmas, without, "b")):
        with pytest.raises(InputError, match=f"analysis {side} ran with uncertainty off.*uncertainty on"):
            compare(a, b)
    tr = trend([("e1", 1000.0, with_sigmas), ("e2", 2000.0, without)])
    assert [e.comparable for e in tr.epochs] == [True, False] and "uncertainty off" in tr.epochs[1].reason
