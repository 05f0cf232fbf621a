"""The wall panels' faces and mitred solids (spec sections 16 and 17).

A wall panel's outer face lies on its fitted plane between its two actual edges and the
segment's bottom and top transition planes. Its solid goes a nominal thickness t inward:
the inner face lies on the fitted plane moved t along the inward normal, and the two end
faces lie in the bisector planes of the corners (the plane through the actual edge that
halves the dihedral angle of the two walls: the points at equal signed distance from both
planes). Neighbouring walls' inner planes meet on that bisector too, so the walls of a
segment share their end faces exactly and form a closed ring with no shared volume.

Every function works in local coordinates (F0 minus the export origin, metres).
"""

from __future__ import annotations

import numpy as np

from analysis.errors import ParameterError

# faces of the wall hexahedron (1-based, outward orientation): outer, inner, bottom, top,
# left, right; vertices 1-4 outer (left-bottom, right-bottom, right-top, left-top, counter-
# clockwise seen from outside), 5-8 the same corners on the inner face
FACES = ((1, 2, 3, 4), (5, 8, 7, 6), (1, 5, 6, 2), (4, 3, 7, 8), (1, 4, 8, 5), (2, 6, 7, 3))


def _plane_hit(p: np.ndarray, v: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Point where line (p, v) meets plane (a, b, c, d)."""
    n, d = plane[:3], plane[3]
    return p + (-(n @ p + d) / (n @ v)) * v


def _to_local(plane, origin: np.ndarray) -> np.ndarray:
    """Plane (a, b, c, d) of F0 in local coordinates: n.(q + o) + d = 0."""
    pl = np.asarray(plane, dtype=float)
    return np.array([*pl[:3], pl[3] + pl[:3] @ origin])


def _meet(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line (point, unit direction with v_z >= 0) where planes a and b meet."""
    v = np.cross(a[:3], b[:3])
    v /= np.linalg.norm(v)
    if v[2] < 0:
        v = -v
    # the point of the line nearest the origin: n_a.p = -d_a, n_b.p = -d_b, v.p = 0
    p = np.linalg.solve(np.array([a[:3], b[:3], v]), np.array([-a[3], -b[3], 0.0]))
    return p, v


def bounding_planes(report, seg, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local bottom and top planes of a segment: its transition planes, horizontal at the
    tower's bottom and top."""
    i, trans = seg.index, report.transitions
    bottom = trans[i - 2].plane if i > 1 else [0.0, 0.0, 1.0, -seg.z_bottom_m]
    top = trans[i - 1].plane if i <= len(trans) else [0.0, 0.0, 1.0, -seg.z_top_m]
    return _to_local(bottom, origin), _to_local(top, origin)


def outer_faces(report, seg, origin: np.ndarray) -> list[np.ndarray]:
    """Per wall (eta order) its outer face (4, 3) local: left-bottom, right-bottom, right-top,
    left-top, on its actual edges (edge eta-1 left, edge eta right) between the planes."""
    bottom, top = bounding_planes(report, seg, origin)
    n = report.n_sides
    corners = []
    for e in seg.edges:
        p, v = np.asarray(e.point, dtype=float) - origin, np.asarray(e.direction, dtype=float)
        corners.append((_plane_hit(p, v, bottom), _plane_hit(p, v, top)))
    return [
        np.array([corners[(k - 1) % n][0], corners[k][0], corners[k][1], corners[(k - 1) % n][1]]) for k in range(n)
    ]


def segment_solids(report, seg, origin: np.ndarray, thickness_m: float) -> list[np.ndarray]:
    """Per wall (eta order) the mitred solid's 8 vertices (8, 3) local, in :data:`FACES` order.

    Raises ParameterError when the thickness is so large that a wall's inner face vanishes."""
    n = report.n_sides
    walls = sorted(seg.walls, key=lambda w: w.eta)
    bottom, top = bounding_planes(report, seg, origin)
    inner = [_to_local(w.plane, origin) + np.array([0.0, 0.0, 0.0, thickness_m]) for w in walls]
    corners = []
    for k in range(n):  # inner edge k: walls k and k+1, as the actual edge k
        p, v = _meet(inner[k], inner[(k + 1) % n])
        corners.append((_plane_hit(p, v, bottom), _plane_hit(p, v, top)))
    out = []
    for k, face in enumerate(outer_faces(report, seg, origin)):
        lb, lt = corners[(k - 1) % n]
        rb, rt = corners[k]
        along = face[1] - face[0]
        if (rb - lb) @ along <= 0 or (rt - lt) @ (face[2] - face[3]) <= 0:
            raise ParameterError(
                f"wall_thickness {thickness_m} m is more than the walls of segment {seg.index} can "
                "take (their inner faces would vanish); give a smaller wall_thickness."
            )
        out.append(np.vstack([face, [lb, rb, rt, lt]]))
    return out


def volume(vertices: np.ndarray) -> float:
    """Volume (m^3) of the closed hexahedron ``vertices`` (8, 3) with :data:`FACES`
    (divergence theorem over the faces, each planar quad split in two triangles)."""
    vol = 0.0
    for f in FACES:
        a, b, c, d = (vertices[i - 1] for i in f)
        vol += a @ np.cross(b, c) + a @ np.cross(c, d)
    return float(vol / 6.0)


def quad_area(q: np.ndarray) -> float:
    """Area (m^2) of a planar quadrilateral (4, 3): half the cross product of its diagonals."""
    return 0.5 * float(np.linalg.norm(np.cross(q[2] - q[0], q[3] - q[1])))
