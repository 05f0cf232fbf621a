"""Comparison of two analyses of one object: TLS vs ALS, or two epochs (spec section 15).

Parameter differences B - A (angles wrapped to (-180, 180]) for every quantity of sections
3, 5, 12, 13 and 14, each with its standard uncertainty from the two analyses' sigmas (spec
19; the scans are independent, so sigma = sqrt(sigma_A^2 + sigma_B^2)) and a ``significant``
flag where |B - A| > ``SIGNIFICANCE`` sigma; with per segment the mean and standard deviation
of the absolute differences. The clouds' distances are :mod:`analysis.compare.c2c`.

:func:`compare` returns the typed :class:`Comparison` (one :class:`Difference` per quantity,
segment, wall and transition component); :func:`compare_reports` its JSON form.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.core.geometry import wrap_deg
from analysis.errors import InputError
from analysis.quantities import by_key, scalar_estimates
from analysis.results import Report

AXIS_QUANTITIES = tuple(q.key for q in scalar_estimates("axis"))
WALL_QUANTITIES = tuple(q.key for q in scalar_estimates("wall"))
WRAPS = {lv: {k for k, q in by_key(lv).items() if q.wraps} for lv in ("tower", "axis", "wall")}
# a difference is a change when it exceeds this many of its sigmas (2 sigma: about a
# 5 % false alarm rate per quantity when the sigmas are honest)
SIGNIFICANCE = 2.0
# quantities that describe the fit and the data rather than the tower: the scatter about a
# plane or an axis is the sensor's noise and the surface's roughness, the angle between the two
# axis methods a check of the method. Their differences are reported with their sigmas and
# never flagged: a TLS and an ALS scan differ in noise by design, and a change of scatter
# between epochs says the survey changed, not the tower.
DIAGNOSTICS = frozenset({"rms_m", "rms_pcse_m", "sections_rms_m", "sections_angle_deg"})
# dz is an edge's depth off its segment's reference line, and dl a wall's width against the
# reference prism scaled to that line (spec 14). The line is fitted to the inliers, so two scans
# that see different parts of the walls put it at different levels: by 3.6 mm at the top of the
# demo tower's top segment, TLS against ALS, where the two scans' truths differ by 3.9 mm. That
# shift is common to every edge of the segment at one height; its median over the 2N edge
# depths is taken out before dz and dl are tested, and reported as ``reference_shift_m``.
SHIFTED = ("dz_", "dl_")
# a magnitude is tested by its signed quantity: |B| - |A| is not normal where the value is near
# zero (dl_pct = 100 |dl| / 2w), so dl_pct is significant where dl is
TESTED_BY = {"dl_bot_pct": "dl_bot_m", "dl_top_pct": "dl_top_m"}
MEDIAN_EFFICIENCY = 1.2533  # sigma of a median of normal values over the sigma of their mean
CSV_COLUMNS = ("level", "segment", "wall", "label", "quantity", "unit", "a", "b", "b_minus_a", "sigma", "significant")


@dataclass(frozen=True)
class Difference:
    """B - A of one quantity: ``level`` tower, axis, wall or transition; ``key`` the report key
    (a transition's components as ``t_mm[0]``..``t_mm[2]``); ``segment`` 1-based (the lower
    one of a transition), ``wall`` eta; values in the report's ``unit``; ``sigma`` of the
    difference, None when either analysis has none."""

    level: str
    key: str
    unit: str
    segment: int | None
    wall: int | None
    label: str | None
    a: float | None
    b: float | None
    diff: float | None
    sigma: float | None
    common: float = 0.0  # the part of diff the segment's reference line carries (SHIFTED keys)
    common_sigma: float = 0.0
    tested_z: float | None = None  # the z of the signed quantity a magnitude is tested by (TESTED_BY)

    @property
    def significant(self) -> bool | None:
        """|B - A - common| > SIGNIFICANCE sigma (the common part's sigma included); None when
        the difference or its sigma is unknown, and for the fit diagnostics (DIAGNOSTICS),
        which are not tested."""
        z = self.z
        return None if z is None or self.key in DIAGNOSTICS else abs(z) > SIGNIFICANCE

    @property
    def z(self) -> float | None:
        """The difference in sigmas, its common part taken out; a magnitude's, that of its
        signed quantity (TESTED_BY)."""
        if self.diff is None or not self.sigma:
            return None
        if self.tested_z is not None:
            return self.tested_z
        return (self.diff - self.common) / math.hypot(self.sigma, self.common_sigma)


def _sigma(sa, sb) -> float | None:
    if sa is None or sb is None:
        return None
    return math.hypot(sa, sb)


def _diff(level: str, key: str, a, b):
    if a is None or b is None:
        return None
    d = b - a
    return float(wrap_deg(d)) if key in WRAPS[level] else float(d)


def _stats(values: list) -> dict:
    v = np.abs(np.array([x for x in values if x is not None], dtype=float))
    if v.size == 0:
        return {"mean_abs": None, "std_abs": None, "n": 0}
    return {"mean_abs": float(v.mean()), "std_abs": float(v.std()), "n": int(v.size)}


def no_sigmas(side: str) -> str:
    return (
        f"analysis {side} ran with uncertainty off: it has no sigmas, so no difference could be "
        "told from noise; analyse it again with uncertainty on."
    )


def check_pair(a: Report, b: Report) -> None:
    """InputError (with the reason) unless the two analyses can be compared: the same N, the
    same number of segments, and sigmas on both sides (a difference is significant against
    them, the registration is weighted by them and M3C2's level of detection holds them)."""
    for side, r in (("a", a), ("b", b)):
        if r.uncertainty_method is None:
            raise InputError(no_sigmas(side))
    if a.n_sides != b.n_sides:
        raise InputError(f"the analyses have N = {a.n_sides} and N = {b.n_sides}: compare the same polygon.")
    if len(a.segments) != len(b.segments):
        raise InputError(
            f"the analyses have {len(a.segments)} and {len(b.segments)} segments: analyse both "
            "with the same segment_bounds."
        )


def _row(level, key, obj_a, obj_b, segment=None, wall=None, label=None) -> Difference:
    q = by_key(level)[key]
    va, vb = getattr(obj_a, key), getattr(obj_b, key)
    return Difference(
        level,
        key,
        q.unit,
        segment,
        wall,
        label,
        va,
        vb,
        _diff(level, key, va, vb),
        _sigma(getattr(obj_a, q.sigma_key, None), getattr(obj_b, q.sigma_key, None)),
    )


def _transition_rows(ta, tb) -> list[Difference]:
    sa, sb = ta.t_mm_sigma or [None] * 3, tb.t_mm_sigma or [None] * 3
    return [
        Difference(
            "transition",
            f"t_mm[{k}]",
            "mm",
            ta.lower,
            None,
            None,
            float(ta.t_mm[k]),
            float(tb.t_mm[k]),
            float(tb.t_mm[k] - ta.t_mm[k]),
            _sigma(sa[k], sb[k]),
        )
        for k in range(3)
    ]


@dataclass(frozen=True)
class Comparison:
    """Two analyses compared (spec 15): every :class:`Difference`, in report order (tower,
    then per segment its axis and its walls, then the transitions), and the cloud-to-cloud
    statistics when both clouds were given."""

    n_sides: int
    segments: int
    rows: tuple[Difference, ...]
    cloud_to_cloud: dict | None = None
    tower_ids: tuple[str | None, str | None] = (None, None)
    meta: dict = field(default_factory=dict)
    shifts: dict = field(default_factory=dict)  # (segment, "bot" | "top") -> (m, sigma): see reference_shifts

    def select(self, level: str, segment: int | None = None, wall: int | None = None) -> list[Difference]:
        return [
            r
            for r in self.rows
            if r.level == level and (segment is None or r.segment == segment) and (wall is None or r.wall == wall)
        ]

    def flagged(self) -> list[Difference]:
        """The differences beyond SIGNIFICANCE sigma."""
        return [r for r in self.rows if r.significant]

    def to_dict(self) -> dict:
        """The JSON form (comparison.json): spec 15's layout, each difference followed by its
        ``<key>_sigma`` and ``<key>_significant``."""
        return _comparison_dict(self)

    def to_csv(self) -> str:
        """comparison.csv: one row per quantity, wall and segment (CSV_COLUMNS)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for r in self.rows:
            w.writerow(
                [
                    r.level,
                    "" if r.segment is None else r.segment,
                    "" if r.wall is None else r.wall,
                    r.label or "",
                    r.key,
                    r.unit,
                    *("" if v is None else repr(v) for v in (r.a, r.b, r.diff, r.sigma)),
                    "" if r.significant is None else str(r.significant).lower(),
                ]
            )
        return buf.getvalue()


def compare(a: Report, b: Report) -> Comparison:
    """B - A of two typed reports with the same N and the same number of segments, for every
    scalar estimate of the quantity table and every transition component, with sigmas."""
    check_pair(a, b)
    rows = [_row("tower", q.key, a, b) for q in scalar_estimates("tower")]
    for sa, sb in zip(a.segments, b.segments):
        rows += [_row("axis", k, sa.axis, sb.axis, sa.index) for k in AXIS_QUANTITIES]
        for wa, wb in zip(sa.walls, sb.walls):
            rows += [_row("wall", k, wa, wb, sa.index, wa.eta, wa.label) for k in WALL_QUANTITIES]
    for ta, tb in zip(a.transitions, b.transitions):
        rows += _transition_rows(ta, tb)
    shifts = reference_shifts(rows, len(a.segments))
    rows = [_shifted(r, shifts, a.n_sides) for r in rows]
    signed = {(r.segment, r.wall, r.key): r.z for r in rows if r.level == "wall" and r.key in TESTED_BY.values()}
    rows = [
        replace(r, tested_z=signed.get((r.segment, r.wall, TESTED_BY[r.key])))
        if r.level == "wall" and r.key in TESTED_BY and r.z is not None
        else r
        for r in rows
    ]
    return Comparison(a.n_sides, len(a.segments), tuple(rows), tower_ids=(a.tower_id, b.tower_id), shifts=shifts)


def reference_shifts(rows: list[Difference], segments: int) -> dict[tuple[int, str], tuple[float, float]]:
    """(segment, "bot" | "top") -> (shift, sigma) (m): the median of B - A over the segment's
    2N edge depths dz at that height, and its sigma (MEDIAN_EFFICIENCY times the median sigma
    over the square root of the count). Minus the reference line's own shift, when the edges
    did not move."""
    out = {}
    for i in range(1, segments + 1):
        for pos in ("bot", "top"):
            sel = [
                r
                for r in rows
                if r.level == "wall"
                and r.segment == i
                and r.key.startswith(f"dz_{pos}_")
                and r.diff is not None
                and r.sigma
            ]
            if sel:
                out[(i, pos)] = (
                    float(np.median([r.diff for r in sel])),
                    MEDIAN_EFFICIENCY * float(np.median([r.sigma for r in sel])) / math.sqrt(len(sel)),
                )
    return out


def _shifted(r: Difference, shifts: dict, n_sides: int) -> Difference:
    """The row with its common part: the shift itself for dz, its effect on the reference
    prism's width 2 g(y) tan(pi/N) for dl (the line moves by minus the shift)."""
    if r.level != "wall" or not r.key.startswith(SHIFTED) or r.key.endswith("_pct"):
        return r
    pos = r.key.split("_")[1]
    if (r.segment, pos) not in shifts:
        return r
    c, cs = shifts[(r.segment, pos)]
    k = 1.0 if r.key.startswith("dz_") else 2 * math.tan(math.pi / n_sides)
    return replace(r, common=k * c, common_sigma=k * cs)


def _put(out: dict, r: Difference) -> None:
    out[r.key] = r.diff
    out[r.key + "_sigma"] = r.sigma
    out[r.key + "_significant"] = r.significant


def _comparison_dict(c: Comparison) -> dict:
    out = {"n_sides": c.n_sides, "significance_sigmas": SIGNIFICANCE, "tower_ids": list(c.tower_ids)}
    for r in c.select("tower"):
        _put(out, r)
    out["segments"], out["transitions"] = [], []
    for i in range(1, c.segments + 1):
        axis: dict = {}
        for r in c.select("axis", i):
            _put(axis, r)
        walls = []
        for eta in sorted({r.wall for r in c.select("wall", i)}):
            rows = c.select("wall", i, eta)
            w = {"eta": eta, "label": rows[0].label}
            for r in rows:
                _put(w, r)
            walls.append(w)
        summary = {k: _stats([w[k] for w in walls]) for k in WALL_QUANTITIES}
        shift = {}
        for pos in ("bot", "top"):
            if (i, pos) in c.shifts:
                shift[pos], shift[f"{pos}_sigma"] = c.shifts[(i, pos)]
        out["segments"].append(
            {"index": i, "axis": axis, "walls": walls, "walls_summary": summary, "reference_shift_m": shift}
        )
    for lower in sorted({r.segment for r in c.select("transition")}):
        rows = c.select("transition", lower)
        out["transitions"].append(
            {
                "lower": lower,
                "upper": lower + 1,
                "t_mm": [r.diff for r in rows],
                "t_mm_sigma": [r.sigma for r in rows],
                "t_mm_significant": [r.significant for r in rows],
            }
        )
    flagged = c.flagged()
    out["significant"] = {
        "count": len(flagged),
        "compared": sum(r.significant is not None for r in c.rows),
        "quantities": [_where(r) for r in flagged],
    }
    if c.cloud_to_cloud is not None:
        out["cloud_to_cloud"] = c.cloud_to_cloud
    if c.meta:
        out["inputs"] = c.meta
    return out


def _where(r: Difference) -> str:
    """``axis 2 dv_deg``, ``wall 1 E dz_top_left_m``, ``transition 1-2 t_mm[0]``, ``tower cardinal_angle_deg``."""
    if r.level == "tower":
        return f"tower {r.key}"
    if r.level == "transition":
        return f"transition {r.segment}-{r.segment + 1} {r.key}"
    if r.level == "axis":
        return f"axis {r.segment} {r.key}"
    return f"wall {r.segment} {r.label} {r.key}"


def compare_reports(a: Report, b: Report) -> dict:
    """The JSON form of :func:`compare` (what comparison.json holds, without the clouds)."""
    return compare(a, b).to_dict()
