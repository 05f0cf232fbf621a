"""The whole analysis, in the paper's order (spec sections 1-14), as one function.

read cloud -> pre-process -> segment -> wall planes -> edges -> axis -> topology ->
partition -> verticalize -> orient -> PCSE -> factors -> Report
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable

import numpy as np

from analysis import axis as axis_mod
from analysis import __version__
from analysis._geometry import angle_between_deg
from analysis.edges import edges as edge_lines
from analysis._ransac import PlaneFit
from analysis.errors import InputError, NotATowerError, TooFewPointsError
from analysis.factors import axial_factor, edge_factors, edge_values, panel_angles, reference_line, wall_panel_fit
from analysis.orient import cardinal_angle, cardinal_rotation, wall_labels
from analysis.params import AnalysisParams, default_tower_id
from analysis.partition import partition
from analysis.pcse import auto_reference_radius, pcse, reference_prism
from analysis.preprocess import prepare
from analysis.readers import Cloud
from analysis.results import (AnalysisWarning, AxisResult, EdgeResult, Report, SegmentResult, TransitionResult,
                              WallResult)
from analysis.segment import auto_segments, manual_segments, walls_extent
from analysis.tower import find_tower
from analysis.topology import topology
from analysis.verticalize import segment_rotation, verticalize
from analysis.wall_planes import away_from_ends, fit_wall_planes, restrict, surface_agrees

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

MIN_POINTS = 200
AUTO_MARGIN_M = 1.0
Progress = Callable[[str, float], None]


@dataclass
class Timings:
    """Seconds per stage (kept out of the report so that it stays byte-for-byte stable)."""

    stages: dict[str, float] = field(default_factory=dict)
    _t: float = field(default_factory=time.perf_counter)

    def mark(self, name: str) -> None:
        now = time.perf_counter()
        self.stages[name] = self.stages.get(name, 0.0) + now - self._t
        self._t = now


def check_points(points: np.ndarray, finite: bool = False) -> np.ndarray:
    """The one input check: (N, 3) finite float64, C-contiguous. ``finite``: the caller
    (a reader's Cloud) already dropped the non-finite rows, so that pass is not repeated."""
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points must be an (N, 3) array, got shape {pts.shape}.")
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    if not finite:
        ok = np.isfinite(pts).all(axis=1)
        if not ok.all():
            pts = pts[ok]
    if len(pts) < MIN_POINTS:
        raise TooFewPointsError(f"the cloud has {len(pts)} finite points; an analysis needs at least {MIN_POINTS}.")
    return pts


def _limits(seg, i: int):
    """(bottom, top) planes (n (3,), d) of segment i: its transition planes, horizontal at the
    tower's ends."""
    s_count = len(seg.bounds) - 1
    up = np.array([0.0, 0.0, 1.0])
    bottom = seg.planes[i - 1] if i > 0 else (up, -float(seg.bounds[0]))
    top = seg.planes[i] if i < s_count - 1 else (up, -float(seg.bounds[-1]))
    return bottom, top


def _fit_segments(points, wall_dir, patch_normals, tower, seg, params, origin, rng, say, timings):
    """Wall planes of every segment (spec 3, 20), and the tower's bottom and top (spec 7) from
    the end segments' own wall inliers. With auto bounds the end segments take points a little
    beyond the found extent: their own wall planes then say where the walls end (roof and
    ground are not wall inliers)."""
    n, s_count = params.n_sides, len(seg.bounds) - 1
    auto = seg.mode == "auto"
    seg_idx = seg.assign(points, margin=AUTO_MARGIN_M if auto else 0.0)
    walls, seg_points, seg_normals = [], [], []
    for i in range(s_count):
        say("wall_planes", 0.15 + 0.35 * i / s_count)
        sel = seg_idx == i
        sp = points[sel]
        seg_normals.append(patch_normals[sel])
        what = f"segment {i + 1} ({seg.bounds[i] + origin[2]:.2f}-{seg.bounds[i + 1] + origin[2]:.2f} m)"
        if len(sp) < 20 * n:
            raise TooFewPointsError(f"{what} holds {len(sp)} points; check segment_bounds against the cloud's heights.")
        bottom, top = _limits(seg, i)
        walls.append(fit_wall_planes(sp, n, rng, wall_dir=wall_dir[sel], theta0=tower.theta0, bottom=bottom, top=top,
                                     patch_normals=patch_normals[sel], threshold=params.ransac_threshold, what=what))
        seg_points.append(sp)
        timings.mark("wall_planes")
    z_min = _wall_ends(walls[0], seg_points[0], n)[0]
    z_max = _wall_ends(walls[-1], seg_points[-1], n)[1]
    if auto:
        bounds = seg.bounds.copy()
        bounds[0], bounds[-1] = z_min, z_max
        seg = replace(seg, bounds=bounds)
        for k in sorted({0, s_count - 1}):
            keep = (seg_points[k][:, 2] >= z_min) & (seg_points[k][:, 2] <= z_max)
            walls[k] = restrict(walls[k], seg_points[k], keep)
            seg_points[k] = seg_points[k][keep]
            seg_normals[k] = seg_normals[k][keep]
    return walls, seg_points, seg_normals, seg, z_min, z_max


def _wall_ends(wp, points, n_sides: int) -> tuple[float, float]:
    """The lowest foot and highest top (m) of a segment's walls (spec 7), from the points within
    the threshold of each wall's plane, read on each side of it (:func:`walls_extent`)."""
    has = wp.reach >= 0
    lab = wp.reach[has]
    pts = points[has]
    signed = np.einsum("ij,ij->i", pts, wp.normals[lab]) + wp.d[lab]
    return walls_extent(pts[:, 2], lab, n_sides, signed=signed)


def _wall_warnings(walls, origin, seg) -> list[tuple]:
    """(code, message, segment, azimuth-order wall) of every wall that is not fully measured."""
    out = []
    for i, wp in enumerate(walls):
        for k, (st, cov) in enumerate(zip(wp.status, wp.coverage)):
            if st == "imputed":
                out.append(("wall_imputed", f"unseen (inliers on {100 * cov:.0f} % of its panel): its plane is the one "
                            "the regular polygon of the segment's measured walls implies", i, k))
            elif st == "partial":
                out.append(("wall_partial", f"partly seen (inliers on {100 * cov:.0f} % of its panel): fitted from what "
                            "is there; its sigmas say how well", i, k))
    return out


def _implied_panel(normal: np.ndarray, rot: np.ndarray, eta: int, n_sides: int) -> PlaneFit:
    """The PCSE plane of an imputed wall: its implied plane's normal turned into the wall's
    PCSE frame (x along the unrolled perimeter, y up, z the depth; spec 11)."""
    nc = rot @ normal
    ang = 2 * np.pi * eta / n_sides
    big_n = np.array([-nc[0] * np.sin(ang) + nc[1] * np.cos(ang), nc[2], nc[0] * np.cos(ang) + nc[1] * np.sin(ang)])
    return PlaneFit(normal=big_n if big_n[2] > 0 else -big_n, d=0.0, inliers=np.zeros(0, dtype=bool))


def analyze(cloud: Cloud | np.ndarray, params: AnalysisParams | None = None, *,
            progress: Progress | None = None, timings: Timings | None = None) -> Report:
    """Run the symmetry analysis of one tower cloud and return its :class:`Report`."""
    params = params or AnalysisParams()
    timings = timings if timings is not None else Timings()
    say = progress or (lambda stage, frac: None)
    meta = cloud.metadata if isinstance(cloud, Cloud) else None
    if meta is not None and meta.horizontal_unit in ("degree", "foot", "US survey foot"):
        raise InputError(
            f"the cloud's coordinates are in {meta.horizontal_unit}s ({meta.crs or 'CRS in the file'}); the analysis "
            "needs metres: reproject it to a projected CRS in metres first."
        )
    raw = cloud.points if isinstance(cloud, Cloud) else cloud
    pts = check_points(raw, finite=isinstance(cloud, Cloud))
    n = params.n_sides
    rng = np.random.default_rng(params.seed)

    say("preprocess", 0.02)
    if params.roi is not None:
        pts = pts[params.roi.mask(pts)]
        if len(pts) < MIN_POINTS:
            raise TooFewPointsError(f"only {len(pts)} points lie inside roi; check its centre, radius and heights "
                                    "against the cloud's own coordinates.")
    prep = prepare(pts, params.voxel_size)
    timings.mark("preprocess")
    origin = prep.origin
    if len(prep.points) < MIN_POINTS:
        raise TooFewPointsError(f"only {len(prep.points)} points remain after subsampling; lower voxel_size.")
    say("find_tower", 0.06)
    tower = find_tower(prep.points, n, rng)
    points = prep.points[tower.inside(prep.points)]
    wall_dir = tower.wall_direction(points)
    patch_normals = tower.point_normals(points)
    timings.mark("find_tower")

    say("segment", 0.10)
    if params.segment_bounds is not None:
        seg = manual_segments(points, np.asarray(params.segment_bounds) - origin[2])
    else:
        seg = auto_segments(points, n, rng, wall_dir=wall_dir, tower=tower, threshold=params.ransac_threshold)
    timings.mark("segment")
    s_count = len(seg.bounds) - 1
    walls, seg_points, seg_normals, seg, z_min, z_max = _fit_segments(points, wall_dir, patch_normals, tower, seg, params, origin,
                                                         rng, say, timings)
    notes = _wall_warnings(walls, origin, seg)

    # --- edges and axes (spec 4-5) ---
    edges_pv, axes, sec_axes, heights_k = [], [], [], []
    for i in range(s_count):
        wp, sp = walls[i], seg_points[i]
        z_lo, z_hi = seg.bounds[i], seg.bounds[i + 1]
        p, v = edge_lines(wp.normals, wp.d, z_lo)
        hk = axis_mod.section_heights(z_lo, z_hi, params.section_spacing)
        axes.append(axis_mod.planes_axis(p, v, hk))
        sec_axes.append(axis_mod.sections_axis(sp, wp.labels, n, hk, params.section_thickness))
        edges_pv.append((p, v))
        heights_k.append(hk)
        timings.mark("axis")

    # --- topology (spec 7) ---
    topo = topology(np.array([a.point for a in axes]), np.array([a.direction for a in axes]), seg.planes, z_min, z_max)

    # --- orientation (spec 9-10): verticalized wall normals -> theta, numbering ---
    rots = [segment_rotation(a.direction) for a in axes]
    phi = []
    for wp, r in zip(walls, rots):
        nv = wp.normals @ r.T
        phi.append(np.arctan2(nv[:, 1], nv[:, 0]))
    try:
        theta, numbering = cardinal_angle(phi, n, use=[wp.fitted for wp in walls])
    except ValueError as exc:
        raise NotATowerError(f"the wall planes do not form a regular {n}-gon in every segment; check n_sides.") from exc
    c = params.cardinal_shift
    r_card = cardinal_rotation(theta, c, n)
    etas = [np.mod(j + c, n) for j in numbering]

    # --- reference prism (spec 1, 11) ---
    if params.reference_radius is not None:
        radius = float(params.reference_radius)
    else:
        radius = auto_reference_radius(*edges_pv[0], z_min, topo.bot[0])
    a_side, h_apo = reference_prism(radius, n)
    labels = wall_labels(n)
    timings.mark("topology")

    seg_results, trans_results = [], []
    for i in range(s_count):
        say("factors", 0.55 + 0.4 * i / s_count)
        wp, (p, v), ax, sp = walls[i], edges_pv[i], axes[i], seg_points[i]
        perm = np.empty(n, dtype=int)
        perm[etas[i]] = np.arange(n)  # perm[eta] = azimuth-order index of wall eta
        normals, dplanes = wp.normals[perm], wp.d[perm]
        p_e, v_e = p[perm], v[perm]  # edge eta = (eta, eta+1)
        # partition (spec 8) in azimuth order, then relabel to eta
        lab = partition(sp, p, v, topo.po[i], wp.normals, wp.d)
        timings.mark("partition")
        eta_pt = etas[i][lab]
        agrees = surface_agrees(seg_normals[i], wp.normals, lab) & away_from_ends(sp, *_limits(seg, i), wp.threshold_m)
        # verticalize + cardinal in one rigid map (spec 9-10)
        rot = r_card @ rots[i]
        pp = pcse(verticalize(sp, rot, topo.bot[i], topo.heights[i]), eta_pt, n, a_side, h_apo)
        timings.mark("verticalize_pcse")
        # wall panels (spec 13); an imputed wall has no plane of its own points: its panel is
        # its implied plane, seen in the PCSE frame
        order = np.argsort(eta_pt, kind="stable")
        starts = np.searchsorted(eta_pt[order], np.arange(n + 1))
        panel, sums = [], np.zeros(5)
        for eta in range(n):
            rows = order[starts[eta] : starts[eta + 1]]
            wall_pts = pp[rows[agrees[rows]]]
            if not wp.fitted[perm[eta]]:
                panel.append((_implied_panel(normals[eta], rot, eta, n), len(wall_pts)))
                continue
            fit = wall_panel_fit(wall_pts, wp.threshold_m, rng)
            if not fit:
                raise TooFewPointsError(f"segment {i + 1}, wall {labels[eta]}: no plane in its PCSE points ({fit.reason}).")
            q = wall_pts[fit.inliers]
            y, z = q[:, 1], q[:, 2]
            sums += [len(q), y.sum(), z.sum(), (y * y).sum(), (y * z).sum()]
            panel.append((fit, len(wall_pts)))
        ref = reference_line(*sums)
        timings.mark("wall_panels")
        # wall edges (spec 14) in the cardinal frame
        pe_c = verticalize(p_e, rot, topo.bot[i], topo.heights[i])
        ve_c = v_e @ rot.T
        y_bot, y_top = topo.heights[i], topo.heights[i + 1]
        fb = edge_factors(pe_c, ve_c, ref, y_bot, n, a_side, h_apo)
        ft = edge_factors(pe_c, ve_c, ref, y_top, n, a_side, h_apo)
        wres = []
        for eta in range(n):
            fit, npts = panel[eta]
            dn, ds = panel_angles(fit.normal)
            k = perm[eta]
            nf = normals[eta]
            dd = dplanes[eta] - nf @ origin
            own = bool(wp.fitted[k])
            wres.append(WallResult(
                eta=eta, label=labels[eta], status=wp.status[k], coverage=float(wp.coverage[k]),
                plane=[*nf.tolist(), float(dd)], rms_m=float(wp.rms_m[k]) if own else None,
                inliers=int(wp.inliers[k]), rms_pcse_m=float(fit.rms_m) if own else None, dn_deg=dn, ds_deg=ds,
                **edge_values(fb, ft, eta), pcse_inliers=int(fit.inliers.sum()) if own else 0, points=int(npts),
            ))
        # axial factor (spec 12)
        vr = r_card @ ax.direction
        af = axial_factor(vr)
        sax = sec_axes[i]
        axis_res = AxisResult(
            bottom=(topo.bot[i] + origin).tolist(), top=(topo.top[i] + origin).tolist(),
            direction=ax.direction.tolist(), hz_deg=af["hz_deg"], dv_deg=af["dv_deg"],
            dl_mm_per_m=af["dl_mm_per_m"], rms_m=ax.rms_m,
            sections_rms_m=None if sax is None else sax.rms_m,
            sections_angle_deg=None if sax is None else angle_between_deg(sax.direction, ax.direction),
            sections_used=0 if sax is None else sax.used,
            sections_skipped=len(heights_k[i]) if sax is None else sax.skipped,
        )
        edges_res = [EdgeResult(walls=[eta, (eta + 1) % n], point=(p_e[eta] + origin).tolist(), direction=v_e[eta].tolist())
                     for eta in range(n)]
        seg_results.append(SegmentResult(
            index=i + 1, z_bottom_m=float(seg.bounds[i] + origin[2]), z_top_m=float(seg.bounds[i + 1] + origin[2]),
            axis=axis_res, walls=wres, edges=edges_res, h_bottom_m=float(y_bot), h_top_m=float(y_top),
            reference_line=[ref.d0, ref.d1], points=int(len(sp)),
        ))
        timings.mark("factors")
    for i, (nrm, d) in enumerate(seg.planes):
        t = 1000 * (r_card @ topo.t[i])
        trans_results.append(TransitionResult(lower=i + 1, upper=i + 2, t_mm=t.tolist(),
                                              plane=[*nrm.tolist(), float(d - nrm @ origin)]))
    say("done", 1.0)
    return Report(
        n_sides=n, reference_radius_m=radius, side_length_m=float(a_side), apothem_m=float(h_apo),
        cardinal_angle_deg=float(np.degrees(theta)), cardinal_shift=c, point_count=int(len(pts)),
        tower_id=params.tower_id or default_tower_id(n, topo.bot[0][:2] + origin[:2]),
        segments=seg_results, transitions=trans_results,
        warnings=[AnalysisWarning(code=code, message=f"segment {i + 1}, wall {labels[int(etas[i][k])]}: {msg}",
                                  segment=i + 1, wall=int(etas[i][k])) for code, msg, i, k in notes],
        segmentation={"mode": seg.mode, "bounds_m": (np.asarray(seg.bounds) + origin[2]).tolist(),
                      **{k: v for k, v in seg.info.items() if k != "step_heights_per_wall"},
                      **({"step_heights_per_wall_m": [[z + origin[2] for z in w] for w in seg.info["step_heights_per_wall"]]}
                         if "step_heights_per_wall" in seg.info else {})},
        preprocessing={"origin": origin.tolist(), "points_after_voxel": prep.after_voxel,
                       "outliers_removed": prep.outliers_removed, "points_used": int(sum(len(s) for s in seg_points)),
                       "ransac_threshold_m": [w.threshold_m for w in walls], "noise_m": [w.noise_m for w in walls],
                       "z_min_m": z_min + origin[2], "z_max_m": z_max + origin[2],
                       "tower": {"share_of_points": tower.share_points, "share_of_wall_surfaces": tower.share_walls,
                                 "points_kept": int(len(points))}},
        input=meta.to_dict() if meta is not None else {"source_format": "array", "point_count": int(len(raw))},
        parameters={k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(params).items()},
        software={"name": "hbim-symmetry", "version": __version__},
    )
