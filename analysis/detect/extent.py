"""Where walls end: the half-density edge of a wall's points along its height, and the
tower's bottom and top from its walls' feet and tops (spec 7). Noise, the ground and a roof
do not move a half-density edge."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EDGE_BIN_POINTS = 4  # a half-density edge's bins hold at least this many points on average inside
# a wall seen again beyond a gap in its density (a window, a patch hidden by a tree) over at
# least this much height continues there: its edge is where it ends for good (a transition)
CONTINUATION_M = 0.1
EXTENT_GROUP_M = 0.05  # walls whose foot (top) is within this of the lowest foot (highest top) fix the end


def half_density_edge(
    z: np.ndarray, inner: tuple[float, float], outer: float, bin_m: float = 0.01, through_gaps: bool = False
) -> float | None:
    """Height where the density of the heights ``z`` falls to half of its median over the
    ``inner`` interval, searching from ``inner`` towards ``outer`` (above or below it). With
    ``through_gaps``, a gap after which the density is back over CONTINUATION_M is not the
    edge: the edge is the last one before ``outer``.

    Noise blurs a surface's edge symmetrically, so its half-density height is unbiased, unlike
    an extreme value (pulled out by the noise, the roof and the ground). None when the inner
    interval holds too few points."""
    up = outer > inner[1]
    lo = min(inner[0], outer)
    hi = max(inner[1], outer)
    # sparse points (ALS walls): bins wide enough to hold a few points each inside
    n_in = np.count_nonzero((z >= inner[0]) & (z < inner[1]))
    bin_m = max(bin_m, EDGE_BIN_POINTS * (inner[1] - inner[0]) / max(n_in, 1))
    n_b = max(int(np.ceil((hi - lo) / bin_m)), 1)
    sel = (z >= lo) & (z < hi)
    hist = np.bincount(((z[sel] - lo) / bin_m).astype(np.int64).clip(0, n_b - 1), minlength=n_b).astype(float)
    smooth = np.convolve(hist, np.ones(5) / 5, mode="same")
    i0, i1 = int((inner[0] - lo) / bin_m), int(np.ceil((inner[1] - lo) / bin_m))
    ref = float(np.median(smooth[i0:i1])) if i1 > i0 else 0.0
    if ref * (i1 - i0) < 20:
        return None
    # The wall ends where its density halves, or where it doubles: a roof or the ground meeting
    # the wall adds a band of points that are not wall.
    off = (smooth < 0.5 * ref) | (smooth > 2.0 * ref)
    if through_gaps:
        off = _gaps_closed(off, i0, i1, max(1, int(round(CONTINUATION_M / bin_m))))
    if up:
        beyond = np.flatnonzero(off[i1:])
        k = i1 + (beyond[0] if beyond.size else n_b - i1)
    else:
        beyond = np.flatnonzero(off[:i0])
        k = (beyond[-1] + 1) if beyond.size else 0
    return lo + k * bin_m


def _gaps_closed(off: np.ndarray, i0: int, i1: int, run: int) -> np.ndarray:
    """``off`` with every off bin between the inner interval [i0, i1) and the farthest run of
    at least ``run`` on bins marked on: the wall continues to that run's end."""
    out = off.copy()
    on = ~off
    # the start of every run of ``run`` consecutive on bins
    full = np.flatnonzero(np.convolve(on.astype(int), np.ones(run, dtype=int), mode="valid") == run)
    above, below = full[full >= i1], full[full + run <= i0]
    if above.size:
        out[i1 : above[-1] + run] = False
    if below.size:
        out[below[0] : i0] = False
    return out


def halves(z: np.ndarray, signed: np.ndarray | None):
    """The heights of a wall's inliers outside and inside its plane (or all of them)."""
    if signed is None:
        return (z,)
    return z[signed > 0], z[signed <= 0]


def _extent(zw: np.ndarray, signed: np.ndarray | None = None) -> tuple[float, float]:
    """Bottom and top (m) of a wall from the heights (K,) of its points: half-density edges.

    A horizontal surface meeting the wall (the ground outside its foot, a roof inside its top)
    adds points on one side of the inlier band only: read with ``signed`` (the points' signed
    distances to the plane) on each half, the clean half's edge lies farther out (the lower
    foot, the higher top), and that is the wall's."""
    lo, hi = np.percentile(zw, [0.05, 99.95])
    mid_lo, mid_hi = np.percentile(zw, [5, 95])
    r = min(1.0, 0.25 * (mid_hi - mid_lo))
    ends0, ends1 = [], []
    for zh in halves(zw, signed):
        ends0.append(half_density_edge(zh, (mid_lo, mid_lo + r), lo - 0.05))
        ends1.append(half_density_edge(zh, (mid_hi - r, mid_hi), hi + 0.05))
    e0 = [e for e in ends0 if e is not None]
    e1 = [e for e in ends1 if e is not None]
    return (min(e0) if e0 else float(lo)), (max(e1) if e1 else float(hi))


def walls_extent(
    z: np.ndarray, wall: np.ndarray, n_sides: int, min_points: int = 50, signed: np.ndarray | None = None
) -> tuple[float, float]:
    """The tower's bottom and top (m): the lowest wall's foot and the highest wall's top, from
    per-wall half-density edges of the heights ``z`` (K,) of points of walls ``wall`` (K,).
    Per wall, because bushes, a neighbour or a lower roof hide the foot or top of some walls
    only; a combined histogram would put the tower's ends where most walls are hidden."""
    return walls_extent_spread(z, wall, n_sides, min_points, signed)[:2]


def walls_extent_spread(
    z: np.ndarray, wall: np.ndarray, n_sides: int, min_points: int = 50, signed: np.ndarray | None = None
) -> tuple[float, float, float, float]:
    """:func:`walls_extent` and the scatter (m) of the per-wall feet and tops that fixed them
    (0 when one wall alone did): how well the ends are known."""
    seen = [k for k in range(n_sides) if np.count_nonzero(wall == k) >= min_points]
    if not seen:
        lo, hi = _extent(z, signed)
        return lo, hi, 0.0, 0.0
    part = (lambda m: None) if signed is None else (lambda m: signed[m])  # noqa: E731
    ends = np.array([_extent(z[wall == k], part(wall == k)) for k in seen])
    # the walls that reach (nearly) the lowest foot, and the highest top, together: their
    # combined heights give a steadier edge than the lowest single wall's
    g_lo = ends[:, 0] < ends[:, 0].min() + EXTENT_GROUP_M
    g_hi = ends[:, 1] > ends[:, 1].max() - EXTENT_GROUP_M
    low = np.isin(wall, np.array(seen)[g_lo])
    high = np.isin(wall, np.array(seen)[g_hi])
    spread_lo, spread_hi = _scatter(ends[:, 0], g_lo), _scatter(-ends[:, 1], g_hi)
    return _extent(z[low], part(low))[0], _extent(z[high], part(high))[1], spread_lo, spread_hi


def _scatter(ends: np.ndarray, group: np.ndarray) -> float:
    """How well the walls' ``ends`` (the lowest is the end) in ``group`` fix it: their
    scatter; when one wall alone fixes it, half its distance to the next wall's end (the
    truth lies between: that wall's end is right and the others' are hidden, or it is
    misread, as a sparse top's edge blurred by its roof), 0 when no other wall is seen."""
    if group.sum() > 1:
        return float(np.std(ends[group], ddof=1))
    rest = ends[~group]
    return 0.5 * float(rest.min() - ends[group].min()) if rest.size else 0.0


# --- what lies beyond a found end (issue 18: a sparse, oblique top seen from the ground) -------
SLICE_M = 0.25  # beyond an end, the walls' points are counted in slices of this height
EDGE_GAP_M = 0.10  # points within this of the end are its edge's blur, not beyond it
MIN_SLICE_POINTS = 3  # a wall carries a slice with this many points of its patches
MAX_GAP_SLICES = 2  # a run of carried slices survives this many empty ones (an occluded band)
MIN_BEYOND_POINTS = 20  # fewer wall points beyond an end are noise, not a surface


@dataclass(frozen=True)
class Beyond:
    """Wall points on the polygon's continuation beyond one end of the tower (centred
    heights): ``side`` "top" or "bottom"; ``end`` the end found; ``outer`` where the run of
    carried slices stops (its half-density edge); ``walls`` the polygon directions carried;
    ``points`` in the run, ``total`` beyond the end at all, up to ``reach`` (the farthest)."""

    side: str
    end: float
    outer: float
    walls: tuple[int, ...]
    points: int
    total: int
    reach: float
    reason: str = ""  # why it was left out, when a fit refused it (an end segment with its walls unseen)

    @property
    def height_m(self) -> float:
        return abs(self.outer - self.end)

    def is_segment(self, n_sides: int, min_height_m: float) -> bool:
        """The polygon continues: at least half the walls carry it over ``min_height_m``."""
        return len(self.walls) >= (n_sides + 1) // 2 and self.height_m >= min_height_m


def beyond_end(z: np.ndarray, wall: np.ndarray, n_sides: int, end: float, side: str) -> Beyond | None:
    """The wall points (heights ``z``, polygon directions ``wall``) beyond ``end`` on ``side``:
    the run of slices outward from the end that some wall carries (gaps of MAX_GAP_SLICES
    allowed), the walls that carry it, and its outer edge; None when fewer than
    MIN_BEYOND_POINTS lie beyond."""
    up = side == "top"
    dist = (z - end) if up else (end - z)
    sel = dist > EDGE_GAP_M
    if np.count_nonzero(sel) < MIN_BEYOND_POINTS:
        return None
    s = np.floor((dist[sel] - EDGE_GAP_M) / SLICE_M).astype(np.int64)
    n_s = int(s.max()) + 1
    counts = np.zeros((n_s, n_sides), dtype=np.int64)
    np.add.at(counts, (s, wall[sel]), 1)
    carried = counts >= MIN_SLICE_POINTS
    last, gap = -1, 0
    for k in range(n_s):
        if carried[k].any():
            last, gap = k, 0
        elif (gap := gap + 1) > MAX_GAP_SLICES:
            break
    reach = float(end + (1 if up else -1) * dist[sel].max())
    if last < 0:
        return Beyond(side, end, end, (), 0, int(sel.sum()), reach)
    in_run = s <= last
    zr = z[sel][in_run]
    outer = _extent(zr)[1 if up else 0] if len(zr) >= MIN_BEYOND_POINTS else float(zr.max() if up else zr.min())
    walls = tuple(int(k) for k in np.flatnonzero(carried[: last + 1].any(axis=0)))
    return Beyond(
        side,
        end,
        float(outer),
        walls,
        int(in_run.sum()),
        int(sel.sum()),
        reach,
    )
