"""The Report of an analysis (spec 18, 19, 20): the derived values of the estimate with the
spread of their replicates as sigmas, per tower, segment, axis, wall and transition, and the
warnings of what was left out, imputed or seen in part."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from analysis.core.geometry import compass16
from analysis.derive.factors import eta_order
from analysis.derive.orient import wall_labels
from analysis.detect.extent import EDGE_GAP_M
from analysis.detect.segments import MIN_SEGMENT_M
from analysis.detect.stray import stray_planes
from analysis.params import AnalysisParams, default_tower_id
from analysis.pipeline.fits import Final
from analysis.pipeline.stability import LISTED
from analysis.quantities import at
from analysis.results import (
    AnalysisWarning,
    AxisResult,
    EdgeResult,
    Report,
    SegmentResult,
    TransitionResult,
    WallResult,
)
from analysis.uncertainty.bootstrap import REPLICATES, SIGMA_FLOOR, magnitude_sigmas, plane_covariance, spread
from analysis.version import __version__

END_WARN_M = 0.02  # an end known to worse than this is warned about (a clean foot or top: 3-5 mm)
UNCERTAINTY_METHOD = (
    f"block bootstrap ({REPLICATES} replicates of the walls' 0.25 m cells), imputed walls and transitions drawn from "
    "their models"
)


def _stray_warnings(tower, origin) -> list[AnalysisWarning]:
    """One warning per plane surface near the tower that is not one of its walls."""
    return [
        AnalysisWarning(
            code="stray_plane",
            message=(
                f"a vertical plane of {p.area_m2:.0f} m^2 facing {p.azimuth_deg:.0f} deg (math azimuth), "
                f"{p.distance_m:.1f} m outside the tower's walls, from {p.z_lo + origin[2]:.2f} to "
                f"{p.z_hi + origin[2]:.2f} m, is not part of the tower's regular polygon (a neighbouring facade, a "
                "fence, a buttress?): left out"
            ),
        )
        for p in stray_planes(tower)
    ]


def wall_notes(walls) -> list[tuple]:
    """(code, message, segment, azimuth-order wall) of every wall that is not fully measured."""
    out = []
    for i, wp in enumerate(walls):
        for k, (st, cov) in enumerate(zip(wp.status, wp.coverage)):
            if st == "imputed":
                out.append(
                    (
                        "wall_imputed",
                        f"unseen (inliers on {100 * cov:.0f} % of its panel): its plane is the one "
                        "the regular polygon of the segment's measured walls implies",
                        i,
                        k,
                    )
                )
            elif st == "partial":
                out.append(
                    (
                        "wall_partial",
                        f"partly seen (inliers on {100 * cov:.0f} % of its panel): fitted from what "
                        "is there; its sigmas say how well",
                        i,
                        k,
                    )
                )
    return out


@dataclass
class Context:
    """What the report is assembled from: the values of the estimate and its replicates
    (``count`` of them), the fits they came from, and what the analysis read and kept."""

    n: int
    origin: np.ndarray
    seg: object
    walls: list
    fin: Final
    geo: object
    values: dict
    count: int
    params: AnalysisParams
    prep: object
    source: dict
    tower: object
    kept: int
    z_ends: tuple
    notes: list
    unstable: tuple = ([], [])  # analysis.pipeline.stability.unstable_bounds: (moved, failed)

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


def _tower_fields(ctx: Context) -> dict:
    f = ctx.fin.frame
    return {
        "n_sides": ctx.n,
        "reference_radius_m": f.radius,
        "side_length_m": f.a,
        "apothem_m": f.h,
        **_fields("tower", ctx.values["tower"], None, ctx.count),
    }


def _plane_extras(w: dict, e: int, inliers: int) -> dict:
    """A measured wall's ``plane_point`` (its inliers' centroid, F0) and ``plane_cov`` (the
    covariance of its plane there, :func:`plane_covariance`): what a comparison registers two
    analyses on. Null for a wall without inliers of its own."""
    if not inliers:
        return {"plane_point": None, "plane_cov": None}
    point = w["plane_point"][0, e]
    rms = w["rms_m"][0, e]
    cov = plane_covariance(
        w["plane"][:, e], point, w["plane_scatter"][0, e], inliers, float(rms) if np.isfinite(rms) else None
    )
    return {"plane_point": point.tolist(), "plane_cov": cov}


def _segment_result(ctx: Context, i: int) -> SegmentResult:
    n, origin, fin = ctx.n, ctx.origin, ctx.fin
    w, ax, wp = ctx.values["walls"][i], ctx.values["axes"][i], ctx.walls[i]
    eta, perm = eta_order(fin.frame, i)
    labels = wall_labels(n)
    counts = fin.moments[i].per_wall()[0][:, 0].astype(int)
    wres = []
    for e in range(n):
        k = perm[e]
        own = bool(wp.fitted[k])
        wres.append(
            WallResult(
                eta=e,
                label=labels[e],
                status=wp.status[k],
                coverage=float(wp.coverage[k]),
                inliers=int(counts[k]) if own else 0,
                pcse_inliers=int(counts[k]) if own else 0,
                points=int(fin.points[i][k]),
                **_fields("wall", w, e, ctx.count),
                **_plane_extras(w, e, int(counts[k]) if own else 0),
            )
        )
    heights = fin.frame.heights[i]
    fields = {**_fields("axis", ax, None, ctx.count), **magnitude_sigmas(ax, ctx.count)}
    axis = AxisResult(**fields, sections_skipped=int(len(heights) - ax["sections_used"][0]))
    edges = [
        EdgeResult(
            walls=[e, (e + 1) % n],
            point=(w["edge_point"][0, e] + origin).tolist(),
            direction=w["edge_dir"][0, e].tolist(),
        )
        for e in range(n)
    ]
    return SegmentResult(
        index=i + 1,
        z_bottom_m=float(ctx.seg.bounds[i] + origin[2]),
        z_top_m=float(ctx.seg.bounds[i + 1] + origin[2]),
        axis=axis,
        walls=wres,
        edges=edges,
        h_bottom_m=float(ctx.geo.heights[0, i]),
        h_top_m=float(ctx.geo.heights[0, i + 1]),
        reference_line=w["reference_line"][0].tolist(),
        points=int(ctx.fin.points[i].sum()),
    )


def _transition_results(ctx: Context) -> list:
    out = []
    for i, (nrm, d) in enumerate(ctx.seg.planes):
        f = _fields("transition", {"t_mm": ctx.values["t_mm"][:, i]}, None, ctx.count)
        out.append(TransitionResult(lower=i + 1, upper=i + 2, plane=[*nrm.tolist(), float(d - nrm @ ctx.origin)], **f))
    return out


def build_report(ctx: Context) -> Report:
    """The :class:`Report` (spec 18): the tower's quantities, every segment with its axis and
    walls, the transitions, the warnings, and the documented extras."""
    origin = ctx.origin
    return Report(
        **_tower_fields(ctx),
        point_count=int(ctx.prep.input_count),
        cardinal_shift=ctx.params.cardinal_shift,
        tower_id=ctx.params.tower_id or default_tower_id(ctx.n, ctx.geo.bot[0, 0, :2] + origin[:2]),
        segments=[_segment_result(ctx, i) for i in range(len(ctx.walls))],
        transitions=_transition_results(ctx),
        warnings=_warnings(ctx),
        uncertainty_method=UNCERTAINTY_METHOD if ctx.count else None,
        segmentation=_segmentation(ctx),
        preprocessing=_preprocessing(ctx),
        input=ctx.source,
        parameters={k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(ctx.params).items()},
        software={"name": "hbim-symmetry", "version": __version__},
    )


def _warnings(ctx: Context) -> list[AnalysisWarning]:
    walls = [
        AnalysisWarning(
            code=code, message=f"segment {i + 1}, wall {ctx.label(i, k)}: {msg}", segment=i + 1, wall=ctx.eta(i, k)
        )
        for code, msg, i, k in ctx.notes
    ]
    return [
        *_stray_warnings(ctx.tower, ctx.origin),
        *_beyond_warnings(ctx),
        *_end_warnings(ctx),
        *_unstable_warnings(ctx),
        *walls,
    ]


def _unstable_warnings(ctx: Context) -> list[AnalysisWarning]:
    """``unstable_bounds``: per auto transition whose move by its own sigma moves a quantity
    beyond its sigma (or makes the fit fail), what moved, the largest first."""
    moved, failed = ctx.unstable
    out = []
    for i in sorted({m.transition for m in moved} | {f[0] for f in failed}):
        z = float(ctx.seg.bounds[i + 1] + ctx.origin[2])
        worst = {}  # per quantity its larger move of the two (up, down)
        for m in moved:
            if m.transition == i and (m.name not in worst or m.ratio > worst[m.name].ratio):
                worst[m.name] = m
        mine = sorted(worst.values(), key=lambda m: -m.ratio)
        parts = [f"{m.name} by {m.change:+.3g} (sigma {m.sigma:.2g}, bound {1000 * m.shift_m:+.1f} mm)" for m in mine]
        parts = parts[:LISTED] + ([f"{len(parts) - LISTED} more"] if len(parts) > LISTED else [])
        parts += [f"the fit fails with the bound {1000 * s:+.1f} mm: {why}" for j, s, why in failed if j == i]
        out.append(
            AnalysisWarning(
                code="unstable_bounds",
                message=(
                    f"transition {i + 1}-{i + 2} (auto, at {z:.3f} m): moved by its own sigma it moves "
                    + "; ".join(parts)
                    + ". These numbers depend on where auto put the bound more than their sigmas say; give "
                    "segment_bounds if the transition is known."
                ),
                segment=i + 1,
            )
        )
    return out


def _end_warnings(ctx: Context) -> list[AnalysisWarning]:
    """``uncertain_end``: the tower's bottom or top is known to no better than END_WARN_M (the
    walls' feet or tops scatter: ground clutter, a roof, a ledge hiding them). The bootstrap
    carries that uncertainty into the sigmas of every quantity read at the end (spec 19)."""
    out = []
    for name, z, sig in (("bottom", ctx.z_ends[0], ctx.fin.end_sigma[0]), ("top", ctx.z_ends[1], ctx.fin.end_sigma[1])):
        if sig > END_WARN_M:
            out.append(
                AnalysisWarning(
                    code="uncertain_end",
                    message=(
                        f"the tower's {name} ({z + ctx.origin[2]:.2f} m) is known to +-{100 * sig:.1f} cm only: its "
                        "walls' ends scatter (ground clutter, a roof, a ledge hiding them); the quantities read at "
                        "that end carry it in their sigmas. Give segment_bounds if the end is known."
                    ),
                )
            )
    return out


def _beyond_warnings(ctx: Context) -> list[AnalysisWarning]:
    """``unanalysed_wall``: wall points on the polygon's continuation beyond an end that auto
    did not take as a segment (fewer than half the walls, or shorter than a segment)."""
    out = []
    step = 2 * np.pi / ctx.n
    for b, extended in ctx.seg.beyond:
        final = ctx.z_ends[1] if b.side == "top" else ctx.z_ends[0]  # the walls' fits may reach further
        if extended or (b.reach - final) * (1 if b.side == "top" else -1) <= EDGE_GAP_M:
            continue
        names = ", ".join(compass16(np.degrees(ctx.tower.theta0 + k * step) % 360) for k in b.walls) or "none"
        why = b.reason or (
            f"only {len(b.walls)} of the {ctx.n} walls carry them"
            if len(b.walls) < (ctx.n + 1) // 2
            else f"they span {b.height_m:.2f} m, less than a segment's {MIN_SEGMENT_M:g} m"
        )
        names = "" if b.reason else f" on the walls facing {names}"
        where = "above the analysed top" if b.side == "top" else "below the analysed bottom"
        end, reach = final + ctx.origin[2], b.reach + ctx.origin[2]
        out.append(
            AnalysisWarning(
                code="unanalysed_wall",
                message=(
                    f"{b.total} wall points {where} ({end:.2f} m) reach {reach:.2f} m{names}; {why}"
                    + ("" if b.reason else " (a parapet, scaffolding, a top seen too obliquely?)")
                    + ": not analysed. Give segment_bounds to include them."
                ),
            )
        )
    return out


def _segmentation(ctx: Context) -> dict:
    """The segmentation found: its mode, the bounds (F0), and what auto found per wall."""
    seg, z0 = ctx.seg, ctx.origin[2]
    out = {
        "mode": seg.mode,
        "bounds_m": (np.asarray(seg.bounds) + z0).tolist(),
        **{k: v for k, v in seg.info.items() if k not in ("step_heights_per_wall", "breaks_left_out")},
    }
    if "step_heights_per_wall" in seg.info:
        out["step_heights_per_wall_m"] = [[z + z0 for z in w] for w in seg.info["step_heights_per_wall"]]
    if "breaks_left_out" in seg.info:  # confirmed breaks that would have made a segment under 1 m
        out["breaks_left_out_m"] = [z + z0 for z in seg.info["breaks_left_out"]]
    return out


def _preprocessing(ctx: Context) -> dict:
    prep, tower = ctx.prep, ctx.tower
    return {
        "origin": ctx.origin.tolist(),
        "points_after_voxel": prep.after_voxel,
        "outliers_removed": prep.outliers_removed,
        "points_used": ctx.fin.used,
        "ransac_threshold_m": [w.threshold_m for w in ctx.walls],
        "noise_m": [w.noise_m for w in ctx.walls],
        "z_min_m": ctx.z_ends[0] + ctx.origin[2],
        "z_max_m": ctx.z_ends[1] + ctx.origin[2],
        "tower": {
            "share_of_points": tower.share_points,
            "share_of_wall_surfaces": tower.share_walls,
            "points_kept": int(ctx.kept),
        },
    }
