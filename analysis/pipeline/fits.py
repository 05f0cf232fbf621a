"""The wall planes of every segment (spec 3, 20) and the final fits from every point (spec 3,
8, 13): the tower's ends from the end segments' own wall inliers, one compiled pass that
assigns every point (partition, inliers, cell moments), and the planes as the least squares
of those moments, imputed walls implied by the polygon."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis.core.geometry import division_planes, rotation_to_z
from analysis.core.polygon import fit_polygon, implied_plane
from analysis.derive import derive
from analysis.derive.geometry import Batch, Frame, geometry, section_heights
from analysis.derive.orient import cardinal_angle
from analysis.derive.pcse import auto_reference_radius, reference_prism
from analysis.detect.extent import Beyond, walls_extent_spread
from analysis.errors import HiddenWallsError, NotATowerError, TooFewPointsError
from analysis.fit.assign import assign
from analysis.fit.assign import plan as assign_plan
from analysis.fit.moments import planes_from_moments
from analysis.fit.wall_planes import fit_wall_planes, restrict
from analysis.uncertainty.bootstrap import replicate_batch

AUTO_MARGIN_M = 1.0  # with auto bounds the end segments' walls are fitted this far beyond the found extent
END_SIGMA_FLOOR_M = 0.003  # a half-density end (the tower's bottom, its top) is known to no better than this


def _limits(seg, i: int):
    """(bottom, top) planes (n (3,), d) of segment i: its transition planes, horizontal at the
    tower's ends."""
    s_count = len(seg.bounds) - 1
    up = np.array([0.0, 0.0, 1.0])
    bottom = seg.planes[i - 1] if i > 0 else (up, -float(seg.bounds[0]))
    top = seg.planes[i] if i < s_count - 1 else (up, -float(seg.bounds[-1]))
    return bottom, top


@dataclass
class Fitted:
    """The wall planes of every segment (:class:`analysis.fit.wall_planes.WallPlanes`) and the
    sample points each was fitted to, the segmentation with the tower's ends found from
    them (centred heights, m), and the scatter of those ends over the walls (m)."""

    walls: list
    seg_points: list
    seg: object
    z_min: float
    z_max: float
    end_spread: tuple


def fit_segments(points, wall_dir, tower, seg, params, origin, rng, say, timings) -> Fitted:
    """Wall planes of every segment (spec 3, 20), and the tower's bottom and top (spec 7) from
    the end segments' own wall inliers. With auto bounds the end segments take points a little
    beyond the found extent: their own wall planes then say where the walls end (roof and
    ground are not wall inliers)."""
    n, s_count, patches = params.n_sides, len(seg.bounds) - 1, tower.patches
    auto = seg.mode == "auto"
    seg_idx = seg.assign(points, margin=AUTO_MARGIN_M if auto else 0.0)
    walls, seg_points = [], []
    for i in range(s_count):
        say("wall_planes", 0.15 + 0.35 * i / s_count)
        sel = seg_idx == i
        sp = points[sel]
        what = f"segment {i + 1} ({seg.bounds[i] + origin[2]:.2f}-{seg.bounds[i + 1] + origin[2]:.2f} m)"
        if len(sp) < 20 * n:
            raise TooFewPointsError(f"{what} holds {len(sp)} points; check segment_bounds against the cloud's heights.")
        bottom, top = _limits(seg, i)
        try:
            walls.append(
                fit_wall_planes(
                    sp,
                    n,
                    rng,
                    wall_dir=wall_dir[sel],
                    theta0=tower.theta0,
                    bottom=bottom,
                    top=top,
                    patches=patches,
                    threshold=params.ransac_threshold,
                    what=what,
                )
            )
        except HiddenWallsError as exc:
            if not auto or s_count == 1 or i not in (0, s_count - 1):
                raise
            dropped = _without_end(seg, i, len(sp), exc.message)
            return fit_segments(points, wall_dir, tower, dropped, params, origin, rng, say, timings)
        seg_points.append(sp)
        timings.mark("wall_planes")
    lo_end, hi_end = _wall_ends(walls[0], seg_points[0], n), _wall_ends(walls[-1], seg_points[-1], n)
    z_min, z_max = lo_end[0], hi_end[1]
    end_spread = (lo_end[2], hi_end[3])
    if auto:
        bounds = seg.bounds.copy()
        bounds[0], bounds[-1] = z_min, z_max
        seg = replace(seg, bounds=bounds)
        for k in sorted({0, s_count - 1}):
            keep = (seg_points[k][:, 2] >= z_min) & (seg_points[k][:, 2] <= z_max)
            walls[k] = restrict(walls[k], seg_points[k], keep)
            seg_points[k] = seg_points[k][keep]
    return Fitted(walls, seg_points, seg, z_min, z_max, end_spread)


def _without_end(seg, i: int, points: int, reason: str):
    """``seg`` without its end segment ``i`` (auto only), whose walls are too hidden to
    analyse: what was left out is kept in ``seg.beyond`` for the report's warning."""
    top = i > 0
    cut = seg.bounds[-2] if top else seg.bounds[1]
    far = seg.bounds[-1] if top else seg.bounds[0]
    left = Beyond("top" if top else "bottom", float(cut), float(far), (), points, points, float(far), reason=reason)
    bounds = seg.bounds[:-1] if top else seg.bounds[1:]
    planes = seg.planes[:-1] if top else seg.planes[1:]
    steps = seg.steps[:-1] if top else seg.steps[1:]
    return replace(seg, bounds=bounds, planes=planes, steps=steps, beyond=[*seg.beyond, (left, False)])


def _wall_ends(wp, points, n_sides: int) -> tuple[float, float, float, float]:
    """The lowest foot and highest top (m) of a segment's walls (spec 7), from the points within
    the threshold of each wall's plane, read on each side of it, and their scatter over the
    walls (:func:`walls_extent_spread`)."""
    has = wp.reach >= 0
    lab = wp.reach[has]
    pts = points[has]
    signed = np.einsum("ij,ij->i", pts, wp.normals[lab]) + wp.d[lab]
    return walls_extent_spread(pts[:, 2], lab, n_sides, signed=signed)


@dataclass
class Final:
    """The final fits (spec 3, 8, 13): per segment the inliers' cell moments, the planes
    (azimuth order: least squares on those moments, imputed walls implied by the polygon),
    which walls were fitted, the mid height, the points the partition gives each wall; the
    frame every replicate shares, and the uncertainty (m) of the tower's bottom and top."""

    moments: list
    normals: list
    d: list
    fitted: list
    z_mids: list
    points: list
    frame: Frame
    end_sigma: tuple
    used: int


def _batch_of(normals, d, planes, z_min: float, z_max: float) -> Batch:
    return Batch(
        normals=[nn[None] for nn in normals],
        d=[dd[None] for dd in d],
        trans_n=[n[None] for n, _ in planes],
        trans_d=[np.array([dd]) for _, dd in planes],
        z_min=np.array([z_min]),
        z_max=np.array([z_max]),
    )


def _final_planes(mom, wp, z_mid: float):
    """Least squares on the inliers' moments for the fitted walls; the polygon's implied plane
    for the others (spec 20)."""
    normals, d = wp.normals.copy(), wp.d.copy()
    m = mom.per_wall()[0]
    nn, dd, _ = planes_from_moments(m, mom.shift)
    good = wp.fitted & (m[:, 0] >= 3)
    flip = np.einsum("ij,ij->i", nn, normals) < 0
    nn[flip], dd[flip] = -nn[flip], -dd[flip]
    normals[good], d[good] = nn[good], dd[good]
    if (~wp.fitted).any():
        model = fit_polygon(normals, d, wp.fitted, z_mid)
        for k in np.flatnonzero(~wp.fitted):
            normals[k], d[k] = implied_plane(model, int(k), normals, wp.fitted)
    return normals, d


def _assign_plan(tower, walls, seg_points, seg, geo0, heights, thickness: float):
    """The tables of the pass over every point (:mod:`analysis.fit.assign`): per segment the
    division planes through the fitted walls' edges, the planes and their inlier rules, and
    the moments' origin (the sample's inliers' centroid, for precision)."""
    segments = []
    for i, (wp, sp) in enumerate(zip(walls, seg_points)):
        m, e = division_planes(geo0.p[i][0], geo0.v[i][0], geo0.po[0, i])
        has = wp.labels >= 0
        bottom, top = _limits(seg, i)
        segments.append(
            {
                "divm": m,
                "dive": e,
                "normals": wp.normals,
                "d": wp.d,
                "fitted": wp.fitted,
                "threshold": wp.threshold_m,
                "bottom": bottom,
                "top": top,
                "heights": heights[i],
                "shift": (sp[has] if has.any() else sp).mean(axis=0),
                "z_mid": 0.5 * float(seg.bounds[i] + seg.bounds[i + 1]),
            }
        )
    return assign_plan(tower, seg.bounds, seg.planes, segments, thickness)


def final_fits(fitted: Fitted, params, tower, cloud) -> Final:
    """The final fits from every point of ``cloud`` (prepared, centred): one pass assigns them
    (partition, inliers, cell moments), the planes are the least squares of those moments."""
    walls, seg = fitted.walls, fitted.seg
    heights = [section_heights(seg.bounds[i], seg.bounds[i + 1], params.section_spacing) for i in range(len(walls))]
    frame = Frame(
        n_sides=params.n_sides,
        heights=heights,
        z_edges=[float(b) for b in seg.bounds[:-1]],
        fitted=[wp.fitted for wp in walls],
        numbering=[np.arange(params.n_sides)] * len(walls),
        shift=0,
        radius=1.0,
        a=1.0,
        h=1.0,
        thickness=params.section_thickness,
    )
    batch0 = _batch_of([wp.normals for wp in walls], [wp.d for wp in walls], seg.planes, fitted.z_min, fitted.z_max)
    geo0 = geometry(batch0, frame)
    done = assign(cloud, _assign_plan(tower, walls, fitted.seg_points, seg, geo0, heights, params.section_thickness))
    z_mids = [0.5 * float(seg.bounds[i] + seg.bounds[i + 1]) for i in range(len(walls))]
    planes = [_final_planes(done.moments[i], wp, z_mid) for i, (wp, z_mid) in enumerate(zip(walls, z_mids))]
    normals, ds = [nn for nn, _ in planes], [dd for _, dd in planes]
    frame = _cardinal_frame(frame, normals, ds, fitted, params)
    floor = max(END_SIGMA_FLOOR_M, 0.5 * float(np.nanmedian([walls[0].noise_m, walls[-1].noise_m])))
    end_sigma = (max(floor, fitted.end_spread[0]), max(floor, fitted.end_spread[1]))
    return Final(
        moments=done.moments,
        normals=normals,
        d=ds,
        fitted=frame.fitted,
        z_mids=z_mids,
        points=list(done.part),
        frame=frame,
        end_sigma=end_sigma,
        used=int(done.used.sum()),
    )


def _cardinal_frame(frame: Frame, normals, ds, fitted: Fitted, params) -> Frame:
    """The frame with the cardinal numbering of every segment's walls (spec 10) and the
    reference prism (spec 1, 11), from the final planes."""
    n = params.n_sides
    geo = geometry(_batch_of(normals, ds, fitted.seg.planes, fitted.z_min, fitted.z_max), frame)
    rots = [rotation_to_z(dirs[0]) for dirs in geo.axis_dir]
    phi = [np.arctan2(*(nn @ r.T)[:, [1, 0]].T) for nn, r in zip(normals, rots)]
    try:
        _, numbering = cardinal_angle(phi, n)
    except ValueError as exc:
        raise NotATowerError(f"the wall planes do not form a regular {n}-gon in every segment; check n_sides.") from exc
    if params.reference_radius is not None:
        radius = float(params.reference_radius)
    else:
        radius = auto_reference_radius(geo.p[0][0], geo.v[0][0], fitted.z_min, geo.bot[0, 0])
    a_side, h_apo = reference_prism(radius, n)
    return replace(
        frame, numbering=numbering, shift=params.cardinal_shift, radius=radius, a=float(a_side), h=float(h_apo)
    )


def derive_fits(fitted: Fitted, fin: Final, count: int, rng, origin: np.ndarray):
    """Every quantity from the final fits, for the estimate and ``count`` bootstrap
    replicates drawn with ``rng`` (spec 4-14, 19): (values, the estimate's geometry)."""
    seg = fitted.seg
    batch, weights = replicate_batch(
        fin.moments,
        fin.normals,
        fin.d,
        fin.fitted,
        fin.z_mids,
        seg.planes,
        seg.steps or [None] * len(seg.planes),
        (fitted.z_min, fitted.z_max),
        fin.end_sigma,
        count,
        rng,
    )
    return derive(batch, fin.frame, fin.moments, weights, origin)
