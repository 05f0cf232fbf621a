"""From wall planes and inlier moments to every number of the report (spec sections 4-14),
for a batch of R plane sets at once: the only production path of the formulas.

Replicate 0 is the estimate; the others are the uncertainty step's replicates (spec 19):
the same chain of formulas on resampled moments, so the spread of the replicates is the
spread of the estimate. :mod:`analysis.derive.geometry` (edges, axes, topology),
:mod:`analysis.derive.orient` (verticalization, cardinal orientation, labels),
:mod:`analysis.derive.factors` (spec 12-14) and :mod:`analysis.derive.pcse` hold the steps;
:mod:`analysis.reference` keeps the plain one-tower versions, which the synthetic truth uses
and the tests compare this path with.
"""

from __future__ import annotations

import numpy as np

from analysis.derive.factors import axial, segment_walls
from analysis.derive.geometry import Batch, Frame, Geometry, geometry, sections_axis
from analysis.derive.orient import cardinal
from analysis.fit.moments import SegmentMoments


def derive(
    batch: Batch, frame: Frame, moments: list[SegmentMoments], weights: list | None, origin: np.ndarray
) -> tuple[dict, Geometry]:
    """Every quantity of the report for R replicates (``weights``: per segment the cells'
    weights, :class:`~analysis.uncertainty.bootstrap.CellWeights`; None: the estimate only):
    {"tower": {key: (R,)}, "axes": [per segment {key: (R,) or (R, 3)}], "walls": [per segment
    {key: (R, N)}], "t_mm": (R, S-1, 3)}."""
    geo = geometry(batch, frame)
    theta, rots, r_card = cardinal(batch, geo, frame)
    axes, walls = [], []
    for i, mom in enumerate(moments):
        w, ws = (None, None) if weights is None else (weights[i].cells(), weights[i].slabs())
        rot = np.einsum("rij,rjk->rik", r_card, rots[i])
        walls.append(segment_walls(i, batch, geo, rot, frame, mom, w, origin))
        ax = axial(geo.axis_dir[i], r_card)
        _, sdir, srms, used = sections_axis(mom.per_slab(ws), frame.heights[i], mom.shift)
        cross = np.linalg.norm(np.cross(sdir, geo.axis_dir[i]), axis=1)
        ax.update(
            rms_m=geo.axis_rms[i],
            sections_rms_m=srms,
            sections_angle_deg=np.degrees(np.arctan2(cross, np.abs(np.einsum("ri,ri->r", sdir, geo.axis_dir[i])))),
            sections_used=used,
            bottom=geo.bot[:, i] + origin,
            top=geo.top[:, i] + origin,
            direction=geo.axis_dir[i],
            # the two axes' difference as a small horizontal angle vector (rad): the angle's sigma
            # is read on it (see uncertainty.magnitude_sigma)
            sections_tilt=sdir[:, :2] / sdir[:, 2:3] - geo.axis_dir[i][:, :2] / geo.axis_dir[i][:, 2:3],
        )
        axes.append(ax)
    t_mm = 1000 * np.einsum("rij,rsj->rsi", r_card, geo.t)
    return {"tower": {"cardinal_angle_deg": np.degrees(theta)}, "axes": axes, "walls": walls, "t_mm": t_mm}, geo
