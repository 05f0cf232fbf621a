"""PCSE coordinates of any points of the input frame, from a finished analysis (spec 8-11).

The pipeline computes the prismatic PCSE of the points it analyses and keeps only the
factors; a picture of the unrolled walls (the datasheet's Fig. 8/9 image) or a map of
cloud-to-cloud distances on it needs the PCSE coordinates of a point sample again. This
module rebuilds them from the typed report alone, by the same definitions: each point of a
segment's height range is given the wall of its wedge between the division planes of the
actual edges (spec 8), moved by the segment's verticalization (spec 9) and the cardinal
R_Z (spec 10), and projected by Eq. 18 (spec 11).

Segments are cut at their bottom and top heights ``z_bottom_m``/``z_top_m`` (horizontal
planes): a tilted transition plane moves a few centimetres of points to the neighbouring
segment, which a picture does not show and which no reported number depends on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import rotation_to_z, wedge_labels
from analysis.derive.orient import cardinal_rotation
from analysis.derive.pcse import pcse
from analysis.results import Report


@dataclass(frozen=True)
class Unrolled:
    """PCSE coordinates of points: ``xyz`` (K, 3) = (x_pcse, y_pcse, z_pcse) in metres,
    ``eta`` (K,) the wall, ``segment`` (K,) the 1-based segment, ``source`` (K,) the index of
    each point in the input array (points outside every segment are left out)."""

    xyz: np.ndarray
    eta: np.ndarray
    segment: np.ndarray
    source: np.ndarray


def segment_frame(report: Report, i: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(R (3, 3), bot (3,) F0, H_i): segment ``i`` (0-based)'s map p -> R (p - bot) + (0, 0, H)
    to the cardinal frame, R = R_Z(2 c pi/N - theta) R_i (spec 9, 10)."""
    seg = report.segments[i]
    card = cardinal_rotation(np.radians(report.cardinal_angle_deg), report.cardinal_shift, report.n_sides)
    rot = card @ rotation_to_z(np.asarray(seg.axis.direction, dtype=float))
    return rot, np.asarray(seg.axis.bottom, dtype=float), float(seg.h_bottom_m)


def _labels(report: Report, i: int, pts: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Wall index eta (M,) of the points (M, 3) F0 of segment ``i`` by the actual edges."""
    seg = report.segments[i]
    edges = sorted(seg.edges, key=lambda e: e.walls[0])
    p = np.array([e.point for e in edges], dtype=float) - origin
    v = np.array([e.direction for e in edges], dtype=float)
    po = (np.asarray(seg.axis.bottom, dtype=float) + np.asarray(seg.axis.top, dtype=float)) / 2 - origin
    planes = np.array([w.plane for w in seg.walls], dtype=float)
    normals, d = planes[:, :3], planes[:, 3] + planes[:, :3] @ origin
    return wedge_labels(pts - origin, p, v, po, normals, d)


def unroll(points: np.ndarray, report: Report) -> Unrolled:
    """PCSE coordinates of ``points`` (M, 3) F0, metres, by the report's segments, edges,
    axes and cardinal orientation. Needs the report's edges (every report of the pipeline
    has them)."""
    pts = np.ascontiguousarray(points, dtype=float)
    origin = np.asarray(report.segments[0].axis.bottom, dtype=float)  # large coordinates: centre first
    n = report.n_sides
    out_xyz, out_eta, out_seg, out_src = [], [], [], []
    last = len(report.segments) - 1
    for i, seg in enumerate(report.segments):
        z = pts[:, 2]
        inside = (z >= seg.z_bottom_m) & ((z < seg.z_top_m) if i < last else (z <= seg.z_top_m))
        src = np.flatnonzero(inside)
        if src.size == 0:
            continue
        eta = _labels(report, i, pts[src], origin)
        rot, bot, height = segment_frame(report, i)
        card = (pts[src] - bot) @ rot.T
        card[:, 2] += height
        out_xyz.append(pcse(card, eta, n, report.side_length_m, report.apothem_m))
        out_eta.append(eta)
        out_seg.append(np.full(src.size, seg.index, dtype=np.int32))
        out_src.append(src)
    if not out_xyz:
        empty = np.zeros(0, dtype=np.int64)
        return Unrolled(np.zeros((0, 3)), empty.astype(np.int32), empty.astype(np.int32), empty)
    return Unrolled(np.concatenate(out_xyz), np.concatenate(out_eta), np.concatenate(out_seg), np.concatenate(out_src))
