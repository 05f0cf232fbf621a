"""Compile the analysis's kernels once: ``python -m analysis.warm`` (``make setup`` runs it).

numba caches compiled code next to the sources; without this the first analysis on a
machine (or the first job after an install) spends several seconds compiling. One small
synthetic tower is analysed from an array (float64 points) and from a LAZ file (scaled
integers), with given and with automatic bounds: every kernel and each of its signatures.
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from analysis.io import read_cloud
from analysis.params import AnalysisParams
from analysis.pipeline import analyze, analyze_file
from analysis.prepare.voxel import VoxelGrid
from analysis.simulate import sensors
from analysis.simulate import synthetic as sy

# a sparse tower (~15k points): enough for every step, a second or two once compiled
WARM_DENSITY = 40.0


def main() -> int:
    t = time.perf_counter()
    spec, sampling = sy.preset("hexagon")
    syn = sy.generate(spec, replace(sampling, density=WARM_DENSITY))
    given = AnalysisParams(n_sides=spec.n_sides, segment_bounds=tuple(spec.bounds))
    analyze(syn.points, given)
    with tempfile.TemporaryDirectory() as tmp:
        path = sy.write_cloud(syn.points, Path(tmp) / "warm.laz")
        analyze_file(path, AnalysisParams(n_sides=spec.n_sides))
        analyze_file(path, replace(given, voxel_size=0.0))
        text = Path(tmp) / "warm.xyz"  # the text readers' compiled rows
        np.savetxt(text, syn.points[:1000], fmt="%.3f")
        read_cloud(text)
    grid = VoxelGrid(0.01)  # an E57 scan's contiguous float64 columns
    grid.add_columns(*np.ascontiguousarray(syn.points.T))
    grid.points()
    sensors.compile_kernels()  # the scan simulator's (the tests' oracle)
    print(f"analysis kernels compiled and cached ({time.perf_counter() - t:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
