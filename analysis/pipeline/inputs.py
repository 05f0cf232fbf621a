"""What an analysis starts from (spec 2): the cloud as an array, a read Cloud or a grid filled
while reading, checked once, its units refused when they are not metres, and the bounded
sample the tower, the segments and the wall planes are found on."""

from __future__ import annotations

import numpy as np

from analysis.errors import InputError, ParameterError, TooFewPointsError
from analysis.io import Cloud
from analysis.params import AnalysisParams
from analysis.prepare.preprocess import Prepared, prepare

MIN_POINTS = 200
# The fits run on at most this many prepared points. The planes' least squares at the end use
# every point, so this bounds only how well the tower's outline, the segment limits, the
# planes' first guesses and the coverage are found: at 10^6 points a wall of 30 m^2 keeps
# ~15 points per 0.25 m cell (the coverage grid and the patches need 5). The test scans
# (0.2-0.9 M points) are their own sample.
FIT_POINTS = 1_000_000
SAMPLE_CHUNK = 1 << 20


def fit_sample(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The prepared points the tower, the segments and the wall planes are found on, float64:
    all of them up to FIT_POINTS, else each kept with probability FIT_POINTS / M (drawn in
    chunks: no index array of the whole cloud), in their order. The final least squares and
    the uncertainty use every point (:mod:`analysis.fit.assign`)."""
    m = len(points)
    if m <= FIT_POINTS:
        return np.asarray(points, dtype=np.float64)
    share = FIT_POINTS / m
    keep = [
        start + np.flatnonzero(rng.random(min(SAMPLE_CHUNK, m - start), dtype=np.float32) < share)
        for start in range(0, m, SAMPLE_CHUNK)
    ]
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


def _check_units(meta) -> None:
    if meta is not None and meta.horizontal_unit in ("degree", "foot", "US survey foot"):
        raise InputError(
            f"the cloud's coordinates are in {meta.horizontal_unit}s ({meta.crs or 'CRS in the file'}); the analysis "
            "needs metres: reproject it to a projected CRS in metres first."
        )


def prepared(cloud, params: AnalysisParams) -> tuple[Prepared, dict]:
    """Spec 2 for an array, a read Cloud, or a cloud already gridded while reading
    (:func:`analysis.prepare.preprocess.prepare_file`, with these parameters' voxel size and roi); and
    the report's ``input`` block."""
    if isinstance(cloud, Prepared):
        if cloud.voxel_size != params.voxel_size or cloud.roi != params.roi:
            raise ParameterError(
                f"the cloud was gridded with voxel_size {cloud.voxel_size} and roi {cloud.roi}, "
                f"not the parameters' {params.voxel_size} and {params.roi}: grid it again."
            )
        prep = cloud
        _check_units(prep.metadata)
        if prep.input_count < MIN_POINTS and params.roi is None:
            raise TooFewPointsError(
                f"the cloud has {prep.input_count} finite points; an analysis needs at least {MIN_POINTS}."
            )
    else:
        meta = cloud.metadata if isinstance(cloud, Cloud) else None
        _check_units(meta)
        pts = check_points(cloud.points if isinstance(cloud, Cloud) else cloud, finite=isinstance(cloud, Cloud))
        prep = prepare(pts, params.voxel_size, params.roi, meta)
    source = (
        prep.metadata.to_dict()
        if prep.metadata is not None
        else {"source_format": "array", "point_count": int(len(cloud.points if isinstance(cloud, Cloud) else cloud))}
    )
    if params.roi is not None and prep.input_count < MIN_POINTS:
        raise TooFewPointsError(
            f"only {prep.input_count} points lie inside roi; check its centre, radius and heights "
            "against the cloud's own coordinates."
        )
    if len(prep.points) < MIN_POINTS:
        raise TooFewPointsError(
            f"only {len(prep.points)} of {prep.input_count} points remain after the voxel subsampling "
            f"({params.voxel_size} m) and the removal of isolated points: the cloud is too sparse for an analysis (a "
            "tower's walls need points a few centimetres apart); lower voxel_size if it is the subsampling."
        )
    return prep, source
