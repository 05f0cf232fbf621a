"""Axis topology (spec section 7, Eq. 7, 8, 10, 11)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import line_at_z, line_plane


@dataclass(frozen=True)
class Topology:
    """Centred-frame points (m). bot/top/po: (S, 3); t: (S-1, 3) = Pb_{i+1} - Pb_i;
    heights H (S+1,) of the verticalized frame (H_1 = 0)."""

    bot: np.ndarray
    top: np.ndarray
    po: np.ndarray
    t: np.ndarray
    heights: np.ndarray


def topology(
    axis_points: np.ndarray, axis_dirs: np.ndarray, planes: list[tuple[np.ndarray, float]], z_min: float, z_max: float
) -> Topology:
    """axis_points, axis_dirs (S, 3); planes: the S-1 transition planes (n, d); z_min, z_max:
    heights of the lowest and highest tower point (centred frame)."""
    s = len(axis_points)
    bot = np.empty((s, 3))
    top = np.empty((s, 3))
    t = np.empty((max(s - 1, 0), 3))
    bot[0] = line_at_z(axis_points[0], axis_dirs[0], z_min)  # P'_min (Eq. 7)
    top[-1] = line_at_z(axis_points[-1], axis_dirs[-1], z_max)  # P'_max (Eq. 8)
    for i, (n, d) in enumerate(planes):
        lower = line_plane(axis_points[i], axis_dirs[i], n, d)  # Pb_i^{i,i+1}
        upper = line_plane(axis_points[i + 1], axis_dirs[i + 1], n, d)  # Pb_{i+1}^{i,i+1}
        top[i] = lower
        bot[i + 1] = upper
        t[i] = upper - lower  # Eq. 11
    po = (bot + top) / 2
    heights = np.concatenate([[0.0], np.cumsum(np.linalg.norm(top - bot, axis=1))])
    return Topology(bot=bot, top=top, po=po, t=t, heights=heights)
