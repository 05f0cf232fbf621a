"""The distances of a comparison as tables (spec 15): ``m3c2.csv``, one row per core point,
and ``c2c.csv``, one row per point of the sparser cloud's sample. Coordinates are in A's input
frame F0; PCSE coordinates those of the analysis the points were unrolled with (the sparser
one's for the core points, A's for the C2C points); segment and wall are 1-based, as in the
report's labels (wall = eta + 1). Missing values are empty fields."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from analysis.compare.c2c import CloudDistances
from analysis.compare.m3c2 import Distances
from analysis.derive.orient import wall_labels
from analysis.derive.unroll import unroll
from analysis.results import Report

M3C2_COLUMNS = (
    "x",
    "y",
    "z",
    "x_pcse",
    "y_pcse",
    "segment",
    "wall",
    "distance_m",
    "lod95_m",
    "significant",
    "label",
    "nx",
    "ny",
    "nz",
    "sigma_registration_m",
    "on_wall",
)
C2C_COLUMNS = ("x", "y", "z", "x_pcse", "y_pcse", "distance_m")


def _csv(columns, table: np.ndarray, fmt) -> str:
    buf = io.StringIO()
    np.savetxt(buf, table, delimiter=",", fmt=fmt)
    # numpy writes NaN as "nan"; CSV readers take an empty field for a missing value
    return ",".join(columns) + "\n" + buf.getvalue().replace("nan", "")


def write_m3c2_csv(dist: Distances, n_sides: int, path: Path) -> Path:
    """m3c2.csv (see the module): distance B - A along the outward normal and its LoD95."""
    core = dist.core
    labels = np.array(wall_labels(n_sides), dtype=object)
    rows = [
        ",".join(
            [f"{v:.6f}" for v in p]
            + [f"{xp:.3f}", f"{yp:.3f}", str(s), str(e + 1)]
            + [
                "" if not np.isfinite(d) else f"{d:.6f}",
                "" if not np.isfinite(lo) else f"{lo:.6f}",
                "true" if sg else "false",
                labels[e],
            ]
            + [f"{v:.6f}" for v in n]
            + [f"{sr:.6f}", "true" if ow else "false"]
        )
        for p, xp, yp, s, e, d, lo, sg, n, sr, ow in zip(
            core.xyz,
            core.x_pcse,
            core.y_pcse,
            core.segment,
            core.eta,
            dist.distance,
            dist.lod95,
            dist.significant,
            core.normal,
            dist.registration,
            core.on_wall,
        )
    ]
    path.write_text(",".join(M3C2_COLUMNS) + "\n" + "".join(r + "\n" for r in rows), encoding="utf-8")
    return path


def write_c2c_csv(c2c: CloudDistances, report: Report, path: Path) -> Path:
    """c2c.csv: per point of the sparser cloud's sample, x, y, z, x_pcse, y_pcse (unrolled
    with ``report``, A's) and the distance (m, not truncated; signed B - A for spec 15's
    point-to-plane C2C); points outside every segment have empty PCSE columns."""
    u = unroll(c2c.points, report)
    xp = np.full(len(c2c.points), np.nan)
    yp = np.full(len(c2c.points), np.nan)
    xp[u.source], yp[u.source] = u.xyz[:, 0], u.xyz[:, 1]
    table = np.column_stack([c2c.points, xp, yp, c2c.distances])
    path.write_text(_csv(C2C_COLUMNS, table, "%.6f"), encoding="utf-8")
    return path
