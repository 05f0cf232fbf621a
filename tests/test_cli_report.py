"""The console script end to end, and the report's fixed field names (spec section 18)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from contract import SPEC_FIELDS

EXE = Path(sys.executable).with_name("hbim-symmetry")

TOP = SPEC_FIELDS["tower"] | {"segments", "transitions"}
SEG = {"index", "z_bottom_m", "z_top_m", "axis", "walls"}
AXIS, WALL = SPEC_FIELDS["axis"], SPEC_FIELDS["wall"]
TRANS = SPEC_FIELDS["transition"] | {"lower", "upper"}


def run(*args, cwd=None):
    cmd = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "service.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def test_report_fields(analysed):
    syn, _, rep = analysed("gediminas")
    assert TOP <= rep.keys()
    assert [s["index"] for s in rep["segments"]] == [1, 2, 3, 4]
    for s in rep["segments"]:
        assert SEG <= s.keys() and AXIS <= s["axis"].keys()
        assert [w["eta"] for w in s["walls"]] == list(range(8))
        for w in s["walls"]:
            assert WALL <= w.keys()
            assert len(w["plane"]) == 4
        assert len(s["axis"]["bottom"]) == 3 and s["axis"]["direction"][2] > 0
        # points are in F0: near the georeferenced origin
        assert abs(s["axis"]["bottom"][0] - 582000) < 50 and abs(s["axis"]["bottom"][1] - 6061000) < 50
        # the walls' planes in F0 hold the edge points
        for w in s["walls"]:
            a, b, c, d = w["plane"]
            e = s["edges"][w["eta"]]["point"]
            assert abs(a * e[0] + b * e[1] + c * e[2] + d) < 1e-6
    for t in rep["transitions"]:
        assert TRANS <= t.keys() and t["upper"] == t["lower"] + 1 and len(t["t_mm"]) == 3
    json.dumps(rep, allow_nan=False)


def test_synth_then_analyze(tmp_path):
    r = run("synth", "--preset", "hexagon", "--sensor", "als", "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "s" / "truth.json").read_text())
    r0 = [l for l in r.stdout.splitlines() if l.startswith("segment bounds:")][0]
    bounds = r0.split(":", 1)[1].strip()
    r = run(
        "analyze",
        str(tmp_path / "s" / "tower.laz"),
        "--out",
        str(tmp_path / "o"),
        "--n-sides",
        "6",
        "--segment-bounds",
        bounds,
    )
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["n_sides"] == 6 and len(rep["segments"]) == 2
    assert abs(rep["cardinal_angle_deg"] - truth["truth"]["cardinal_angle_deg"]) < 0.05
    assert "%" in r.stderr  # the progress bar went to stderr


def test_bad_input_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "x.las"
    bad.write_bytes(b"\x00\x01garbage" * 100)
    r = run("analyze", str(bad), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "not a point cloud format" in r.stderr
    r = run("analyze", str(tmp_path / "missing.laz"), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 2 and "No such file" in r.stderr


def test_not_a_tower_exits_2(tmp_path):

    p = tmp_path / "plane.xyz"
    rng = np.random.default_rng(0)
    np.savetxt(p, np.column_stack([rng.uniform(0, 10, (3000, 2)), np.zeros(3000)]))
    r = run("analyze", str(p), "--out", str(tmp_path / "o"), "-q")
    assert r.returncode == 2 and "tower" in r.stderr


def test_bad_parameter_exits_2(tmp_path):
    r = run("analyze", "whatever.laz", "--out", str(tmp_path), "--n-sides", "99", "-q")
    assert r.returncode == 2 and "n_sides" in r.stderr
