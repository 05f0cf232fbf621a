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
from analysis._geometry import division_planes
from analysis._polygon import fit_polygon, implied_plane
from analysis.assign import assign
from analysis.assign import plan as assign_plan
from analysis.derive import Batch, Frame, _eta_order, derive, geometry
from analysis.errors import InputError, NotATowerError, ParameterError, TooFewPointsError
from analysis.moments import planes_from_moments
from analysis.orient import cardinal_angle, wall_labels
from analysis.params import AnalysisParams, default_tower_id
from analysis.pcse import auto_reference_radius, reference_prism
from analysis.preprocess import Prepared, prepare, prepare_file
from analysis.quantities import at
from analysis.readers import Cloud
from analysis.results import (AnalysisWarning, AxisResult, EdgeResult, Report, SegmentResult, TransitionResult,
                              WallResult)
from analysis.segment import auto_segments, manual_segments, walls_extent_spread
from analysis.tower import find_tower, stray_planes
from analysis.uncertainty import REPLICATES, magnitude_sigmas, replicate_batch, spread
from analysis.verticalize import segment_rotation
from analysis.wall_planes import fit_wall_planes, restrict

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

MIN_POINTS = 200
# The fits run on at most this many prepared points. The planes' least squares at the end use
# every point, so this bounds only how well the tower's outline, the segment limits, the
# planes' first guesses and the coverage are found: at 10^6 points a wall of 30 m^2 keeps
# ~15 points per 0.25 m cell (the coverage grid and the patches need 5). The test scans
# (0.2-0.9 M points) are their own sample.
FIT_POINTS = 1_000_000
SAMPLE_CHUNK = 1 << 20
AUTO_MARGIN_M = 1.0
UNCERTAINTY_METHOD = f"block bootstrap ({REPLICATES} replicates of the walls' 0.25 m cells), imputed walls and transitions drawn from their models"
UNCERTAINTY_STREAM = 1905  # the uncertainty step's own random stream, beside the analysis seed
END_SIGMA_FLOOR_M = 0.003  # a half-density end (the tower's bottom, its top) is known to no better than this
SIGMA_FLOOR = 1e-12  # a sigma is never written as exactly 0 (spec 19): exact-by-construction values get this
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


def fit_sample(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The prepared points the tower, the segments and the wall planes are found on, float64:
    all of them up to FIT_POINTS, else each kept with probability FIT_POINTS / M (drawn in
    chunks: no index array of the whole cloud), in their order. The final least squares and
    the uncertainty use every point (:mod:`analysis.assign`)."""
    m = len(points)
    if m <= FIT_POINTS:
        return np.asarray(points, dtype=np.float64)
    share = FIT_POINTS / m
    keep = [start + np.flatnonzero(rng.random(min(SAMPLE_CHUNK, m - start), dtype=np.float32) < share)
            for start in range(0, m, SAMPLE_CHUNK)]
    return np.asarray(points[np.concatenate(keep)], dtype=np.float64)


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


def _fit_segments(points, wall_dir, patches, tower, seg, params, origin, rng, say, timings):
    """Wall planes of every segment (spec 3, 20), and the tower's bottom and top (spec 7) from
    the end segments' own wall inliers. With auto bounds the end segments take points a little
    beyond the found extent: their own wall planes then say where the walls end (roof and
    ground are not wall inliers)."""
    n, s_count = params.n_sides, len(seg.bounds) - 1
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
        walls.append(fit_wall_planes(sp, n, rng, wall_dir=wall_dir[sel], theta0=tower.theta0, bottom=bottom, top=top,
                                     patches=patches, threshold=params.ransac_threshold, what=what))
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
    return walls, seg_points, seg, z_min, z_max, end_spread


def _wall_ends(wp, points, n_sides: int) -> tuple[float, float, float, float]:
    """The lowest foot and highest top (m) of a segment's walls (spec 7), from the points within
    the threshold of each wall's plane, read on each side of it, and their scatter over the
    walls (:func:`walls_extent_spread`)."""
    has = wp.reach >= 0
    lab = wp.reach[has]
    pts = points[has]
    signed = np.einsum("ij,ij->i", pts, wp.normals[lab]) + wp.d[lab]
    return walls_extent_spread(pts[:, 2], lab, n_sides, signed=signed)


def _stray_warnings(tower, origin) -> list[AnalysisWarning]:
    """One warning per plane surface near the tower that is not one of its walls (issue 5)."""
    return [AnalysisWarning(
        code="stray_plane",
        message=(f"a vertical plane of {p.area_m2:.0f} m^2 facing {p.azimuth_deg:.0f} deg (math azimuth), "
                 f"{p.distance_m:.1f} m outside the tower's walls, from {p.z_lo + origin[2]:.2f} to "
                 f"{p.z_hi + origin[2]:.2f} m, is not part of the tower's regular polygon (a neighbouring facade, a "
                 "fence, a buttress?): left out"))
        for p in stray_planes(tower)]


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


@dataclass
class _Final:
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
    return Batch(normals=[nn[None] for nn in normals], d=[dd[None] for dd in d],
                 trans_n=[n[None] for n, _ in planes], trans_d=[np.array([dd]) for _, dd in planes],
                 z_min=np.array([z_min]), z_max=np.array([z_max]))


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
    """The tables of the pass over every point (:mod:`analysis.assign`): per segment the
    division planes through the fitted walls' edges, the planes and their inlier rules, and
    the moments' origin (the sample's inliers' centroid, for precision)."""
    segments = []
    for i, (wp, sp) in enumerate(zip(walls, seg_points)):
        m, e = division_planes(geo0.p[i][0], geo0.v[i][0], geo0.po[0, i])
        has = wp.labels >= 0
        bottom, top = _limits(seg, i)
        segments.append({"divm": m, "dive": e, "normals": wp.normals, "d": wp.d, "fitted": wp.fitted,
                         "threshold": wp.threshold_m, "bottom": bottom, "top": top, "heights": heights[i],
                         "shift": (sp[has] if has.any() else sp).mean(axis=0),
                         "z_mid": 0.5 * float(seg.bounds[i] + seg.bounds[i + 1])})
    return assign_plan(tower, seg.bounds, seg.planes, segments, thickness)


def _final_fits(walls, seg_points, seg, z_min: float, z_max: float, end_spread, params, tower, cloud) -> _Final:
    """The final fits from every point of ``cloud`` (prepared, centred): one pass assigns them
    (partition, inliers, cell moments), the planes are the least squares of those moments."""
    n, s_count = params.n_sides, len(walls)
    heights = [axis_mod.section_heights(seg.bounds[i], seg.bounds[i + 1], params.section_spacing) for i in range(s_count)]
    fitted = [wp.fitted for wp in walls]
    frame = Frame(n_sides=n, heights=heights, z_edges=[float(b) for b in seg.bounds[:-1]], fitted=fitted,
                  numbering=[np.arange(n)] * s_count, shift=0, radius=1.0, a=1.0, h=1.0,
                  thickness=params.section_thickness)
    geo0 = geometry(_batch_of([wp.normals for wp in walls], [wp.d for wp in walls], seg.planes, z_min, z_max), frame)
    done = assign(cloud, _assign_plan(tower, walls, seg_points, seg, geo0, heights, params.section_thickness))
    moments, normals, ds, z_mids = done.moments, [], [], []
    for i, wp in enumerate(walls):
        z_mid = 0.5 * float(seg.bounds[i] + seg.bounds[i + 1])
        nn, dd = _final_planes(moments[i], wp, z_mid)
        normals.append(nn), ds.append(dd), z_mids.append(z_mid)
    points = list(done.part)
    geo1 = geometry(_batch_of(normals, ds, seg.planes, z_min, z_max), frame)
    rots = [segment_rotation(dirs[0]) for dirs in geo1.axis_dir]
    phi = [np.arctan2(*(nn @ r.T)[:, [1, 0]].T) for nn, r in zip(normals, rots)]
    try:
        _, numbering = cardinal_angle(phi, n)
    except ValueError as exc:
        raise NotATowerError(f"the wall planes do not form a regular {n}-gon in every segment; check n_sides.") from exc
    radius = (float(params.reference_radius) if params.reference_radius is not None
              else auto_reference_radius(geo1.p[0][0], geo1.v[0][0], z_min, geo1.bot[0, 0]))
    a_side, h_apo = reference_prism(radius, n)
    frame = replace(frame, numbering=numbering, shift=params.cardinal_shift, radius=radius, a=float(a_side),
                    h=float(h_apo))
    floor = max(END_SIGMA_FLOOR_M, 0.5 * float(np.nanmedian([walls[0].noise_m, walls[-1].noise_m])))
    end_sigma = (max(floor, end_spread[0]), max(floor, end_spread[1]))
    return _Final(moments=moments, normals=normals, d=ds, fitted=fitted, z_mids=z_mids, points=points, frame=frame,
                  end_sigma=end_sigma, used=int(done.used.sum()))


@dataclass
class _Context:
    """What the report is assembled from: the values of the estimate and its replicates."""

    n: int
    origin: np.ndarray
    seg: object
    walls: list
    fin: _Final
    geo: object
    values: dict
    count: int

    def eta(self, i: int, k: int) -> int:
        return int(np.mod(self.fin.frame.numbering[i][k] + self.fin.frame.shift, self.n))

    def label(self, i: int, k: int) -> str:
        return wall_labels(self.n)[self.eta(i, k)]


def _fields(level: str, arrays: dict, column, count: int) -> dict:
    """Report fields of one element from replicate arrays: every table quantity of ``level``
    present in ``arrays`` (indexed by ``column`` after the replicate axis), with its sigma."""
    out = {}
    for q in at(level):
        if q.key not in arrays:
            continue
        arr = arrays[q.key] if column is None else arrays[q.key][:, column]
        est = arr[0]
        out[q.key] = int(est) if q.kind == "int" else _plain(est)
        if q.sigma:
            sig = spread(np.asarray(arr, dtype=float), q.wraps) if count else np.full(np.shape(est), np.nan)
            sig = np.where(np.isfinite(sig), np.maximum(sig, SIGMA_FLOOR), np.nan)  # never an exact 0 (spec 19)
            out[q.sigma_key] = _plain(sig)
    return out


def _plain(v):
    """A float, or a list of floats, with not-a-number as None (a quantity not measured)."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return float(a) if np.isfinite(a) else None
    return [float(x) if np.isfinite(x) else None for x in a]


def _tower_fields(ctx: _Context) -> dict:
    f = ctx.fin.frame
    return {"n_sides": ctx.n, "reference_radius_m": f.radius, "side_length_m": f.a, "apothem_m": f.h,
            **_fields("tower", ctx.values["tower"], None, ctx.count)}


def _segment_result(ctx: _Context, i: int) -> SegmentResult:
    n, origin, fin = ctx.n, ctx.origin, ctx.fin
    w, ax, wp = ctx.values["walls"][i], ctx.values["axes"][i], ctx.walls[i]
    eta, perm = _eta_order(fin.frame, i)
    labels = wall_labels(n)
    counts = fin.moments[i].per_wall()[0][:, 0].astype(int)
    wres = []
    for e in range(n):
        k = perm[e]
        own = bool(wp.fitted[k])
        wres.append(WallResult(eta=e, label=labels[e], status=wp.status[k], coverage=float(wp.coverage[k]),
                               inliers=int(counts[k]) if own else 0, pcse_inliers=int(counts[k]) if own else 0,
                               points=int(fin.points[i][k]), **_fields("wall", w, e, ctx.count)))
    heights = fin.frame.heights[i]
    fields = {**_fields("axis", ax, None, ctx.count), **magnitude_sigmas(ax, ctx.count)}
    axis = AxisResult(**fields, sections_skipped=int(len(heights) - ax["sections_used"][0]))
    edges = [EdgeResult(walls=[e, (e + 1) % n], point=(w["edge_point"][0, e] + origin).tolist(),
                        direction=w["edge_dir"][0, e].tolist()) for e in range(n)]
    return SegmentResult(index=i + 1, z_bottom_m=float(ctx.seg.bounds[i] + origin[2]),
                         z_top_m=float(ctx.seg.bounds[i + 1] + origin[2]), axis=axis, walls=wres, edges=edges,
                         h_bottom_m=float(ctx.geo.heights[0, i]), h_top_m=float(ctx.geo.heights[0, i + 1]),
                         reference_line=w["reference_line"][0].tolist(), points=int(ctx.fin.points[i].sum()))


def _transition_results(ctx: _Context) -> list:
    out = []
    for i, (nrm, d) in enumerate(ctx.seg.planes):
        f = _fields("transition", {"t_mm": ctx.values["t_mm"][:, i]}, None, ctx.count)
        out.append(TransitionResult(lower=i + 1, upper=i + 2, plane=[*nrm.tolist(), float(d - nrm @ ctx.origin)], **f))
    return out


def _check_units(meta) -> None:
    if meta is not None and meta.horizontal_unit in ("degree", "foot", "US survey foot"):
        raise InputError(
            f"the cloud's coordinates are in {meta.horizontal_unit}s ({meta.crs or 'CRS in the file'}); the analysis "
            "needs metres: reproject it to a projected CRS in metres first."
        )


def _prepared(cloud, params: AnalysisParams) -> tuple[Prepared, dict]:
    """Spec 2 for an array, a read Cloud, or a cloud already gridded while reading
    (:func:`analysis.preprocess.prepare_file`, with these parameters' voxel size and roi); and
    the report's ``input`` block."""
    if isinstance(cloud, Prepared):
        if cloud.voxel_size != params.voxel_size or cloud.roi != params.roi:
            raise ParameterError(f"the cloud was gridded with voxel_size {cloud.voxel_size} and roi {cloud.roi}, "
                                 f"not the parameters' {params.voxel_size} and {params.roi}: grid it again.")
        prep = cloud
        _check_units(prep.metadata)
        if prep.input_count < MIN_POINTS and params.roi is None:
            raise TooFewPointsError(f"the cloud has {prep.input_count} finite points; an analysis needs at least "
                                    f"{MIN_POINTS}.")
    else:
        meta = cloud.metadata if isinstance(cloud, Cloud) else None
        _check_units(meta)
        pts = check_points(cloud.points if isinstance(cloud, Cloud) else cloud, finite=isinstance(cloud, Cloud))
        prep = prepare(pts, params.voxel_size, params.roi, meta)
    source = (prep.metadata.to_dict() if prep.metadata is not None else
              {"source_format": "array", "point_count": int(len(cloud.points if isinstance(cloud, Cloud) else cloud))})
    if params.roi is not None and prep.input_count < MIN_POINTS:
        raise TooFewPointsError(f"only {prep.input_count} points lie inside roi; check its centre, radius and heights "
                                "against the cloud's own coordinates.")
    if len(prep.points) < MIN_POINTS:
        raise TooFewPointsError(
            f"only {len(prep.points)} of {prep.input_count} points remain after the voxel subsampling "
            f"({params.voxel_size} m) and the removal of isolated points: the cloud is too sparse for an analysis (a "
            "tower's walls need points a few centimetres apart); lower voxel_size if it is the subsampling.")
    return prep, source


def analyze_file(path, params: AnalysisParams | None = None, *, max_points: int | None = None,
                 progress: Progress | None = None, timings: Timings | None = None) -> tuple[Report, Prepared]:
    """Read ``path`` into the voxel grid as it decodes (:func:`prepare_file`), then
    :func:`analyze` it. Returns the report and the prepared cloud (for the exports' sample)."""
    params = params or AnalysisParams()
    timings = timings if timings is not None else Timings()
    kw = {} if max_points is None else {"max_points": max_points}
    prep = prepare_file(path, params.voxel_size, params.roi, **kw)
    timings.mark("read")
    return analyze(prep, params, progress=progress, timings=timings), prep


def analyze(cloud: Cloud | np.ndarray | Prepared, params: AnalysisParams | None = None, *,
            progress: Progress | None = None, timings: Timings | None = None) -> Report:
    """Run the symmetry analysis of one tower cloud and return its :class:`Report`."""
    params = params or AnalysisParams()
    timings = timings if timings is not None else Timings()
    say = progress or (lambda stage, frac: None)
    n = params.n_sides
    rng = np.random.default_rng(params.seed)
    say("preprocess", 0.02)
    prep, source = _prepared(cloud, params)
    timings.mark("preprocess")
    origin = prep.origin
    say("find_tower", 0.06)
    sample = fit_sample(prep.points, rng)
    tower = find_tower(sample, n, rng)
    points = sample[tower.inside(sample)]
    wall_dir = tower.wall_direction(points)
    patches = tower.patches
    timings.mark("find_tower")

    say("segment", 0.10)
    if params.segment_bounds is not None:
        seg = manual_segments(points, np.asarray(params.segment_bounds) - origin[2])
    else:
        seg = auto_segments(points, n, rng, wall_dir=wall_dir, tower=tower, threshold=params.ransac_threshold)
    timings.mark("segment")
    s_count = len(seg.bounds) - 1
    walls, seg_points, seg, z_min, z_max, end_spread = _fit_segments(points, wall_dir, patches, tower, seg,
                                                                      params, origin, rng, say, timings)
    notes = _wall_warnings(walls, origin, seg)

    say("factors", 0.55)
    fin = _final_fits(walls, seg_points, seg, z_min, z_max, end_spread, params, tower, prep.points)
    timings.mark("inliers")
    count = REPLICATES if params.uncertainty == "on" else 0
    batch, weights = replicate_batch(fin.moments, fin.normals, fin.d, fin.fitted, fin.z_mids, seg.planes,
                                     seg.steps or [None] * len(seg.planes), (z_min, z_max), fin.end_sigma, count,
                                     np.random.default_rng([params.seed, UNCERTAINTY_STREAM]))
    values, geo = derive(batch, fin.frame, fin.moments, weights, origin)
    timings.mark("factors_uncertainty")
    say("done", 1.0)
    ctx = _Context(n=n, origin=origin, seg=seg, walls=walls, fin=fin, geo=geo, values=values, count=count)
    return Report(
        **_tower_fields(ctx), point_count=int(prep.input_count), cardinal_shift=params.cardinal_shift,
        tower_id=params.tower_id or default_tower_id(n, geo.bot[0, 0, :2] + origin[:2]),
        segments=[_segment_result(ctx, i) for i in range(s_count)], transitions=_transition_results(ctx),
        warnings=[*_stray_warnings(tower, origin),
                  *(AnalysisWarning(code=code, message=f"segment {i + 1}, wall {ctx.label(i, k)}: {msg}",
                                    segment=i + 1, wall=ctx.eta(i, k)) for code, msg, i, k in notes)],
        uncertainty_method=UNCERTAINTY_METHOD if count else None,
        segmentation={"mode": seg.mode, "bounds_m": (np.asarray(seg.bounds) + origin[2]).tolist(),
                      **{k: v for k, v in seg.info.items() if k != "step_heights_per_wall"},
                      **({"step_heights_per_wall_m": [[z + origin[2] for z in w] for w in seg.info["step_heights_per_wall"]]}
                         if "step_heights_per_wall" in seg.info else {})},
        preprocessing={"origin": origin.tolist(), "points_after_voxel": prep.after_voxel,
                       "outliers_removed": prep.outliers_removed, "points_used": fin.used,
                       "ransac_threshold_m": [w.threshold_m for w in walls], "noise_m": [w.noise_m for w in walls],
                       "z_min_m": z_min + origin[2], "z_max_m": z_max + origin[2],
                       "tower": {"share_of_points": tower.share_points, "share_of_wall_surfaces": tower.share_walls,
                                 "points_kept": int(len(points))}},
        input=source,
        parameters={k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(params).items()},
        software={"name": "hbim-symmetry", "version": __version__},
    )
