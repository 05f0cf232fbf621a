"""Epoch monitoring: the analyses of one tower in time order, the trend of its
axes' lean (dv, hz, dl), of the transition offsets T and of the walls' edge depth deviations
dz, each epoch's change from the one before with its sigma, flagged where the change exceeds
``SIGNIFICANCE`` sigma (spec 15's comparison of consecutive epochs, spec 19's sigmas).

Only epochs with the first epoch's structure (the same N and number of segments) can be
compared; the others are listed with the reason and left out of the series.
"""

from __future__ import annotations

from dataclasses import dataclass

from analysis.compare.differences import SIGNIFICANCE, Difference, check_pair, compare
from analysis.errors import InputError
from analysis.quantities import by_key
from analysis.results import Report

AXIS_KEYS = ("dv_deg", "hz_deg", "dl_mm_per_m")
WALL_KEYS = ("dz_bot_left_m", "dz_bot_right_m", "dz_top_left_m", "dz_top_right_m")
__all__ = ["SIGNIFICANCE", "Epoch", "Point", "Series", "Trend", "trend"]


@dataclass(frozen=True)
class Epoch:
    """One analysis: ``name`` (the caller's id of it), ``date_s`` (epoch seconds), whether it
    could be compared with the first epoch, and why not."""

    name: str
    date_s: float
    comparable: bool
    reason: str | None = None


@dataclass(frozen=True)
class Point:
    """A quantity at one epoch: value and sigma, and the change from the previous comparable
    epoch with its sigma and flag (None at the first)."""

    epoch: str
    value: float | None
    sigma: float | None
    change: float | None = None
    change_sigma: float | None = None
    significant: bool | None = None


@dataclass(frozen=True)
class Series:
    """One quantity of one segment (or wall, or transition component) through the epochs."""

    level: str
    key: str
    unit: str
    segment: int
    wall: int | None
    label: str | None
    points: tuple[Point, ...]


@dataclass(frozen=True)
class Trend:
    epochs: tuple[Epoch, ...]
    series: tuple[Series, ...]

    def flagged(self) -> list[tuple[Series, Point]]:
        return [(s, p) for s in self.series for p in s.points if p.significant]


def _tracked(rep: Report) -> dict[tuple, tuple]:
    """{(level, key, segment, wall): (value, sigma, unit, label)} of what the trend follows."""
    out = {}
    for s in rep.segments:
        for k in AXIS_KEYS:
            q = by_key("axis")[k]
            out[("axis", k, s.index, None)] = (getattr(s.axis, k), getattr(s.axis, q.sigma_key), q.unit, None)
        for w in s.walls:
            for k in WALL_KEYS:
                q = by_key("wall")[k]
                out[("wall", k, s.index, w.eta)] = (getattr(w, k), getattr(w, q.sigma_key), q.unit, w.label)
    for t in rep.transitions:
        sig = t.t_mm_sigma or [None] * 3
        for c in range(3):
            out[("transition", f"t_mm[{c}]", t.lower, None)] = (t.t_mm[c], sig[c], "mm", None)
    return out


def _changes(prev: Report, cur: Report) -> dict[tuple, Difference]:
    return {(r.level, r.key, r.segment, r.wall): r for r in compare(prev, cur).rows}


def trend(epochs: list[tuple[str, float, Report]]) -> Trend:
    """The trend of ``epochs`` [(name, date_s, report)], sorted by date here."""
    ordered = sorted(epochs, key=lambda e: (e[1], e[0]))
    marks, kept = [], []
    for name, date, rep in ordered:
        try:
            if kept:
                check_pair(kept[0][2], rep)
            marks.append(Epoch(name, date, True))
            kept.append((name, date, rep))
        except InputError as exc:
            marks.append(Epoch(name, date, False, exc.message))
    if not kept:
        return Trend(tuple(marks), ())
    values = [_tracked(rep) for _, _, rep in kept]
    changes = [None] + [_changes(kept[i - 1][2], kept[i][2]) for i in range(1, len(kept))]
    series = []
    for key, (_, _, unit, label) in values[0].items():
        pts = []
        for (name, _, _), vals, ch in zip(kept, values, changes):
            v, s, _, _ = vals.get(key, (None, None, unit, label))
            d = ch.get(key) if ch else None
            pts.append(Point(name, v, s, *((d.diff, d.sigma, d.significant) if d else (None, None, None))))
        series.append(Series(key[0], key[1], unit, key[2], key[3], label, tuple(pts)))
    return Trend(tuple(marks), tuple(series))
