"""Planted changes between two epochs of a simulated tower: the oracle of the comparisons.

A second epoch is a fresh scan of the tower (its own noise, its own sampling) whose points
are then moved as the changed tower would have them: a wall standing further out, a bulge, a
segment tilted about its bottom. :func:`displaced` moves the points; :func:`displacement`
is the truth, the motion at any point of the first epoch's surface, which the tests set
against M3C2's distances and patches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.core.geometry import line_at_z
from analysis.simulate.synthetic import edges_at

WALL_BAND_M = 0.05  # a point belongs to a wall's surface within this distance of its plane
BULGE_RAMP_M = 0.10  # a bulge's plateau falls to nothing over this width around it


@dataclass(frozen=True)
class WallMove:
    """Wall ``wall`` (the geometry's index j) of segment ``segment`` (1-based) stands
    ``offset_m`` further out (negative: in)."""

    segment: int
    wall: int
    offset_m: float


@dataclass(frozen=True)
class Bulge:
    """A plateau ``depth_m`` outward (negative: a hollow) of ``width_m`` x ``height_m`` on wall
    ``wall`` of segment ``segment``, centred ``u`` of the way along the wall (0-1, from its
    left edge) and ``z_m`` above the segment's bottom; its rim falls off over BULGE_RAMP_M."""

    segment: int
    wall: int
    u: float
    z_m: float
    width_m: float
    height_m: float
    depth_m: float


@dataclass(frozen=True)
class SegmentTilt:
    """Segment ``segment`` turned ``angle_deg`` about the horizontal line through its bottom
    centre, its top moving towards math azimuth ``azimuth_deg``."""

    segment: int
    angle_deg: float
    azimuth_deg: float


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _in_segment(geo, i: int, loc: np.ndarray) -> np.ndarray:
    return (loc[:, 2] >= geo.bounds[i]) & (loc[:, 2] < geo.bounds[i + 1])


def _on_wall(geo, i: int, j: int, loc: np.ndarray) -> np.ndarray:
    dist = loc @ geo.normals[i].T + geo.d[i]
    near = np.argmin(np.abs(dist), axis=1) == j
    return _in_segment(geo, i, loc) & near & (np.abs(dist[:, j]) < WALL_BAND_M)


def _bulge_profile(geo, b: Bulge, loc: np.ndarray) -> np.ndarray:
    """(M,) the bulge's share (0-1) at each point: 1 on the plateau, falling linearly to 0
    over BULGE_RAMP_M around it (along the wall and up it)."""
    i, j = b.segment - 1, b.wall
    z0 = geo.bounds[i]
    p, v = edges_at(geo.normals[i], geo.d[i], z0)
    left, right = line_at_z(p[j - 1], v[j - 1], loc[:, 2]), line_at_z(p[j], v[j], loc[:, 2])  # edges (j-1, j), (j, j+1)
    along = right - left
    width = np.linalg.norm(along, axis=1)
    s = np.einsum("ij,ij->i", loc - left, along) / width  # m along the wall from its left edge
    du = np.abs(s - b.u * width) - b.width_m / 2
    dz = np.abs(loc[:, 2] - z0 - b.z_m) - b.height_m / 2
    return np.clip(1 - np.maximum(du, 0) / BULGE_RAMP_M, 0, 1) * np.clip(1 - np.maximum(dz, 0) / BULGE_RAMP_M, 0, 1)


def _tilt(geo, t: SegmentTilt) -> tuple[np.ndarray, np.ndarray]:
    """(R, centre) of a segment's tilt, in the tower's local frame."""
    i = t.segment - 1
    lo = geo.bounds[i]
    p, v = edges_at(geo.normals[i], geo.d[i], lo)
    centre = line_at_z(p, v, np.full(len(p), lo)).mean(axis=0)
    az = np.radians(t.azimuth_deg)
    return _rotation(np.array([-np.sin(az), np.cos(az), 0.0]), np.radians(t.angle_deg)), centre


def _motion(geo, change, loc: np.ndarray) -> np.ndarray:
    """(M, 3) the motion of each point (tower-local) by one change: the points of its wall's
    surface (a move, a bulge) or of its segment (a tilt); the others stay."""
    i = change.segment - 1
    if isinstance(change, SegmentTilt):
        rot, centre = _tilt(geo, change)
        return ((loc - centre) @ rot.T + centre - loc) * _in_segment(geo, i, loc)[:, None]
    n = geo.normals[i][change.wall]
    share = np.ones(len(loc)) if isinstance(change, WallMove) else _bulge_profile(geo, change, loc)
    size = change.offset_m if isinstance(change, WallMove) else change.depth_m
    return (size * share * _on_wall(geo, i, change.wall, loc))[:, None] * n


def displaced(syn, points: np.ndarray, changes) -> np.ndarray:
    """The points (M, 3) F0 of a scan of ``syn``'s tower, moved by ``changes``: each point of a
    moved wall's surface, of a bulge, of a tilted segment, where the changed tower has it."""
    origin = np.asarray(syn.spec.origin, dtype=float)
    loc = np.asarray(points, dtype=float) - origin
    motion = sum((_motion(syn.geometry, c, loc) for c in changes), np.zeros_like(loc))
    return loc + motion + origin


def displacement(syn, xyz: np.ndarray, normal: np.ndarray, changes) -> np.ndarray:
    """The truth at points ``xyz`` (K, 3) F0 on the first epoch's walls: the changes' motion
    along ``normal`` (K, 3), outward positive (what M3C2 measures B - A)."""
    origin = np.asarray(syn.spec.origin, dtype=float)
    loc = np.asarray(xyz, dtype=float) - origin
    motion = sum((_motion(syn.geometry, c, loc) for c in changes), np.zeros_like(loc))
    return np.einsum("ij,ij->i", motion, normal)
