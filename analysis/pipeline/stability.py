"""The cross-check of ``auto`` bounds (issue 18): the final fits again with each transition
that auto found moved up by its own sigma. A quantity that moves beyond its sigma
gets an ``unstable_bounds`` warning naming the transition and what moved: the numbers then
depend on where auto put the bound more than their sigmas say.

The refits run on the fit sample (at most FIT_POINTS of the tower's points), the moved and the
unmoved alike, so the difference is the bound's effect alone, not the sample's; the sigmas
compared against are the report's (the whole cloud's bootstrap). A transition's sigma is its
per-wall step points' scatter about its plane over the square root of their count (the model
the bootstrap draws the transition from, :func:`analysis.uncertainty.bootstrap.step_scatter`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis.derive.orient import wall_labels
from analysis.errors import NotATowerError
from analysis.pipeline.fits import Fitted, derive_fits, final_fits
from analysis.quantities import at
from analysis.uncertainty.bootstrap import SIGMA_FLOOR, STEP_SIGMA_FLOOR_M, spread, step_scatter

# the move is the transition's own sigma (the rule), up: a bound's effect on a least
# squares quantity is linear at this scale (measured on the 16 scenarios and the forced 0.4,
# 0.05 and 0.02 m sigmas: the down move found the same quantities, with the opposite sign), and
# the down move doubles the check's cost
SIGNS = (1.0,)
# a quantity "moves beyond its sigma" at this ratio; 1 is the rule
MOVE_RATIO = 1.0
# the warning lists at most this many of the quantities that moved, the largest first
LISTED = 4
# the refits' points: a fixed subset of the tower's fit sample, the same for every refit. The
# compiled pass costs ~0.8 us a point (0.25 s at 310k), and a check of S segments makes S
# refits; at 100k the ~50 points a 3 mm move takes across a transition still measure its effect
# (to ~15 %), and a refit costs ~0.2 s (0.08 s of it the pass)
CHECK_POINTS = 100_000
CHECK_STREAM = 1806  # the subset's own random stream, beside the analysis seed
# the axis ends' heights are the bounds themselves (they move with them by construction): only
# their horizontal position is checked
HORIZONTAL_ONLY = frozenset({("axis", "bottom"), ("axis", "top")})


@dataclass(frozen=True)
class Moved:
    """One quantity that moved beyond its sigma with a transition moved by its sigma."""

    transition: int  # 0-based: between segments transition + 1 and transition + 2
    shift_m: float
    name: str  # e.g. "segment 2 hz_deg", "wall N dl_mm", "transition 1-2 t_mm"
    change: float
    sigma: float

    @property
    def ratio(self) -> float:
        return abs(self.change) / self.sigma


def transition_sigma(plane, pts) -> float:
    """How well a transition's height is known (m): its step points' scatter over sqrt(count)."""
    if pts is None or len(pts) < 3:
        return STEP_SIGMA_FLOOR_M
    n0, d0 = plane
    return step_scatter(pts, n0, d0) / np.sqrt(len(pts))


def _moved_by(fitted: Fitted, i: int, shift: float) -> Fitted:
    """``fitted`` with transition ``i``'s plane moved ``shift`` m up (along its normal): the
    points within it change segment. Its bound at the centre stays, and with it the segments'
    cross-section heights (spaced from the bounds): moved with it, every section would take
    other points, and the section fits (sections_rms_m, sections_angle_deg) would change by
    their sampling noise, which is not the bound's effect."""
    seg = fitted.seg
    planes = list(seg.planes)
    n0, d0 = planes[i]
    planes[i] = (n0, float(d0) - shift)
    return replace(fitted, seg=replace(seg, planes=planes))


def _estimate(fitted: Fitted, params, tower, points, origin) -> dict:
    """Every quantity's estimate (no replicates) from the final fits on ``points``."""
    fin = final_fits(fitted, params, tower, points)
    values, _ = derive_fits(fitted, fin, 0, np.random.default_rng(0), origin)
    return values


def _elements(values: dict, n: int):
    """(level, arrays, the name of one entry given its index past the replicate axis and the
    quantity's key) of every element with quantities: the tower, each segment's axis and its
    walls (by label), the transitions."""
    yield "tower", values["tower"], lambda idx, key: f"tower {key}"
    labels = wall_labels(n)
    for i, (ax, walls) in enumerate(zip(values["axes"], values["walls"])):
        yield "axis", ax, lambda idx, key, i=i: f"segment {i + 1} {key}" + (f" ({'xyz'[idx[0]]})" if idx else "")
        yield "wall", walls, lambda idx, key, i=i: f"segment {i + 1} wall {labels[idx[0]]} {key}"
    step = lambda idx, key: f"transition {idx[0] + 1}-{idx[0] + 2} {key}[{idx[1]}]"  # noqa: E731
    yield "transition", {"t_mm": values["t_mm"]}, step


def _changes(base: dict, moved: dict, full: dict, n: int) -> list[tuple[str, float, float]]:
    """(name, change, sigma) of every quantity whose estimate moved beyond MOVE_RATIO times its
    sigma (the report's: the replicates' spread in ``full``)."""
    out = []
    for (level, b, name), (_, m, _), (_, f, _) in zip(_elements(base, n), _elements(moved, n), _elements(full, n)):
        for q in at(level):
            if not q.sigma or q.key not in b or q.key not in m or q.key not in f:
                continue
            change = np.asarray(m[q.key][0], dtype=float) - np.asarray(b[q.key][0], dtype=float)
            if q.wraps:
                change = (change + 180.0) % 360.0 - 180.0
            sigma = np.maximum(spread(np.asarray(f[q.key], dtype=float), q.wraps), SIGMA_FLOOR)
            beyond = np.isfinite(change) & np.isfinite(sigma) & (np.abs(change) > MOVE_RATIO * sigma)
            if (level, q.key) in HORIZONTAL_ONLY:
                beyond[..., 2:] = False
            for idx in zip(*np.nonzero(beyond)) if np.ndim(beyond) else ([()] if beyond else []):
                out.append((name(idx, q.key), float(change[idx]), float(sigma[idx])))
    return out


def unstable_bounds(fitted: Fitted, values: dict, count: int, params, tower, points, origin) -> list:
    """Every quantity that moves beyond its sigma when an auto transition moves by its own
    (:class:`Moved`), and the transitions whose move makes the final fits fail ((i, shift,
    message)). Nothing for manual bounds or without the bootstrap (no sigmas to compare)."""
    seg = fitted.seg
    if seg.mode != "auto" or not seg.planes or not count:
        return [], []
    if len(points) > CHECK_POINTS:
        rng = np.random.default_rng([params.seed, CHECK_STREAM])
        points = points[np.sort(rng.choice(len(points), CHECK_POINTS, replace=False))]
    base = _estimate(fitted, params, tower, points, origin)
    moved, failed = [], []
    for i, (plane, pts) in enumerate(zip(seg.planes, seg.steps or [None] * len(seg.planes))):
        sig = transition_sigma(plane, pts)
        for sign in SIGNS:
            try:
                shifted = _estimate(_moved_by(fitted, i, sign * sig), params, tower, points, origin)
            except NotATowerError as exc:
                failed.append((i, sign * sig, exc.message))
                continue
            moved += [Moved(i, sign * sig, *c) for c in _changes(base, shifted, values, params.n_sides)]
    return moved, failed
