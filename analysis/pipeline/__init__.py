"""The whole analysis, in the order it runs (spec sections 1-19), as one function.

read and voxelize -> find the tower and its segments -> fit the wall planes -> one pass over
every point (partition, final inliers, moments) -> the batched formulas (edges, axes,
topology, verticalization, orientation, PCSE, factors) for the estimate and its bootstrap
replicates -> the typed :class:`~analysis.results.Report` with every sigma.

:mod:`analysis.pipeline.inputs` checks what comes in, :mod:`analysis.pipeline.fits` fits the
walls and assigns every point, :mod:`analysis.pipeline.report` assembles the report.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from analysis.detect.segments import auto_segments, manual_segments
from analysis.detect.tower import find_tower
from analysis.io import Cloud
from analysis.params import AnalysisParams
from analysis.pipeline.fits import derive_fits, final_fits, fit_segments
from analysis.pipeline.inputs import fit_sample, prepared
from analysis.pipeline.report import Context, build_report, wall_notes
from analysis.pipeline.stability import unstable_bounds
from analysis.prepare.preprocess import Prepared, prepare_file
from analysis.results import Report
from analysis.uncertainty.bootstrap import REPLICATES

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

# What the stages import when they run, not at the top (scipy is 0.15-0.2 s of the CLI's start,
# before it reads): a worker loads them once for the children it forks (service.runs.runner).
STAGE_MODULES = ("scipy.ndimage", "scipy.special")
UNCERTAINTY_STREAM = 1905  # the uncertainty step's own random stream, beside the analysis seed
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


def analyze_file(
    path,
    params: AnalysisParams | None = None,
    *,
    max_points: int | None = None,
    progress: Progress | None = None,
    timings: Timings | None = None,
) -> tuple[Report, Prepared]:
    """Read ``path`` into the voxel grid as it decodes (:func:`prepare_file`), then
    :func:`analyze` it. Returns the report and the prepared cloud (for the exports' sample)."""
    params = params or AnalysisParams()
    timings = timings if timings is not None else Timings()
    kw = {} if max_points is None else {"max_points": max_points}
    prep = prepare_file(path, params.voxel_size, params.roi, **kw)
    timings.mark("read")
    return analyze(prep, params, progress=progress, timings=timings), prep


def analyze(
    cloud: Cloud | np.ndarray | Prepared,
    params: AnalysisParams | None = None,
    *,
    progress: Progress | None = None,
    timings: Timings | None = None,
) -> Report:
    """Run the symmetry analysis of one tower cloud and return its :class:`Report`."""
    params = params or AnalysisParams()
    timings = timings if timings is not None else Timings()
    say = progress or (lambda stage, frac: None)
    rng = np.random.default_rng(params.seed)
    say("preprocess", 0.02)
    prep, source = prepared(cloud, params)
    timings.mark("preprocess")
    say("find_tower", 0.06)
    sample = fit_sample(prep.points, rng)
    tower = find_tower(sample, params.n_sides, rng)
    points = sample[tower.inside(sample)]
    wall_dir = tower.wall_direction(points)
    timings.mark("find_tower")
    say("segment", 0.10)
    if params.segment_bounds is not None:
        seg = manual_segments(points, np.asarray(params.segment_bounds) - prep.origin[2])
    else:
        seg = auto_segments(
            points, params.n_sides, rng, wall_dir=wall_dir, tower=tower, threshold=params.ransac_threshold
        )
    timings.mark("segment")
    fitted = fit_segments(points, wall_dir, tower, seg, params, prep.origin, rng, say, timings)
    say("factors", 0.55)
    fin = final_fits(fitted, params, tower, prep.points)
    timings.mark("inliers")
    values, geo, count = _derive(fitted, fin, params, prep.origin)
    timings.mark("factors_uncertainty")
    say("cross_check", 0.9)
    unstable = unstable_bounds(fitted, values, count, params, tower, points, prep.origin)
    timings.mark("cross_check")
    say("done", 1.0)
    ctx = Context(
        n=params.n_sides,
        origin=prep.origin,
        seg=fitted.seg,
        walls=fitted.walls,
        fin=fin,
        geo=geo,
        values=values,
        count=count,
        params=params,
        prep=prep,
        source=source,
        tower=tower,
        kept=len(points),
        z_ends=(fitted.z_min, fitted.z_max),
        notes=wall_notes(fitted.walls),
        unstable=unstable,
    )
    return build_report(ctx)


def _derive(fitted, fin, params: AnalysisParams, origin: np.ndarray):
    """Every quantity for the estimate and its bootstrap replicates (spec 4-14, 19): (values,
    the estimate's geometry, the replicate count)."""
    count = REPLICATES if params.uncertainty == "on" else 0
    rng = np.random.default_rng([params.seed, UNCERTAINTY_STREAM])
    values, geo = derive_fits(fitted, fin, count, rng, origin)
    return values, geo, count
