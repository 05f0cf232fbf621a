"""The truth of a synthetic tower: every quantity of the report computed from its exact planes
by the spec's definitions with the one-tower reference formulas (:mod:`analysis.reference`),
and the ideal estimate of a scan's own points (least squares on each wall's true points,
unseen walls implied by the polygon), the tests' reference limit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from analysis.core.geometry import fit_plane, rotation_to_z
from analysis.core.polygon import fit_polygon, implied_plane
from analysis.derive.geometry import section_heights
from analysis.derive.orient import cardinal_angle, cardinal_rotation, wall_labels
from analysis.derive.pcse import auto_reference_radius, reference_prism
from analysis.fit.wall_planes import MIN_INLIERS, PARTIAL, coverage
from analysis.reference.axis import planes_axis
from analysis.reference.factors import RefLine, axial_factor, edge_factors, edge_values, panel_angles
from analysis.reference.topology import topology
from analysis.reference.verticalize import verticalize
from analysis.simulate.synthetic import Synthetic, edges_at, spec_to_dict


def truth(
    syn: Synthetic,
    *,
    cardinal_shift: int = 0,
    reference_radius: float | None = None,
    section_spacing: float = 0.25,
    planes: list | None = None,
    wall_points: list | None = None,
) -> dict:
    """Ground truth in the report's layout (spec section 18), from the exact planes.

    ``planes`` (per segment (normals (N, 3), d (N,)), generator order) and ``wall_points``
    (per segment (K, 3) local) replace the exact planes and the exact positions of the sampled
    wall points: :func:`reference_estimate` passes the planes fitted to the walls' true points."""
    spec, geo = syn.spec, syn.geometry
    n, origin, s_count = spec.n_sides, np.asarray(spec.origin), len(spec.segments)
    planes = planes or list(zip(geo.normals, geo.d))
    wall_points = wall_points or syn.wall_clean
    axes, edges_pv, topo = _axes(geo, planes, section_spacing)
    rots = [rotation_to_z(ax.direction) for ax in axes]
    phi = [np.arctan2(*(planes[i][0] @ rots[i].T)[:, [1, 0]].T) for i in range(s_count)]
    theta, numbering = cardinal_angle(phi, n)
    r_card = cardinal_rotation(theta, cardinal_shift, n)
    if reference_radius is None:
        reference_radius = auto_reference_radius(*edges_pv[0], geo.bounds[0], topo.bot[0])
    a, h = reference_prism(reference_radius, n)
    segs = []
    for i in range(s_count):
        eta_of_j = np.mod(numbering[i] + cardinal_shift, n)
        walls = _truth_walls(syn, i, planes[i], wall_points[i], edges_pv[i], eta_of_j, r_card @ rots[i], topo, a, h)
        axis = {
            "bottom": (topo.bot[i] + origin).tolist(),
            "top": (topo.top[i] + origin).tolist(),
            "direction": axes[i].direction.tolist(),
            **axial_factor(r_card @ axes[i].direction),
        }
        segs.append(
            {
                "index": i + 1,
                "z_bottom_m": float(geo.bounds[i] + origin[2]),
                "z_top_m": float(geo.bounds[i + 1] + origin[2]),
                "axis": axis,
                "walls": walls,
            }
        )
    transitions = [
        {"lower": i + 1, "upper": i + 2, "t_mm": (1000 * (r_card @ t)).tolist()} for i, t in enumerate(topo.t)
    ]
    return {
        "n_sides": n,
        "reference_radius_m": reference_radius,
        "side_length_m": float(a),
        "apothem_m": float(h),
        "cardinal_angle_deg": float(np.degrees(theta)),
        "cardinal_shift": cardinal_shift,
        "segments": segs,
        "transitions": transitions,
    }


def _axes(geo, planes, section_spacing: float):
    """Per segment the planes-method axis and the edges (spec 4, 5), and the axis topology
    (spec 7) with the exact transitions, the horizontal segment limits."""
    axes, edges_pv = [], []
    for i in range(len(planes)):
        p, v = edges_at(*planes[i], geo.bounds[i])
        axes.append(planes_axis(p, v, section_heights(geo.bounds[i], geo.bounds[i + 1], section_spacing)))
        edges_pv.append((p, v))
    limits = [(np.array([0.0, 0.0, 1.0]), -float(zb)) for zb in geo.bounds[1:-1]]
    topo = topology(
        np.array([a.point for a in axes]), np.array([a.direction for a in axes]), limits, geo.bounds[0], geo.bounds[-1]
    )
    return axes, edges_pv, topo


def _truth_walls(syn: Synthetic, i: int, plane, pts: np.ndarray, edges_pv, eta_of_j, rot, topo, a: float, h: float):
    """The wall quantities of segment i: the reference line (spec 14) from the given noise-free
    wall points, edges and panels from the given planes."""
    n = syn.spec.n_sides
    origin = np.asarray(syn.spec.origin)
    normals, ds = plane
    perm = np.empty(n, dtype=int)
    perm[eta_of_j] = np.arange(n)
    nc = normals @ rot.T  # cardinal-frame normals, generator order
    q = verticalize(pts, rot, topo.bot[i], topo.heights[i])
    eta_pt = eta_of_j[syn.wall_index[i]]
    ang = 2 * np.pi * eta_pt / n
    zp = q[:, 0] * np.cos(ang) + q[:, 1] * np.sin(ang) - h
    d1, d0 = np.polyfit(q[:, 2], zp, 1)
    ref = RefLine(float(d0), float(d1))
    p, v = edges_pv
    pe = verticalize(p[perm], rot, topo.bot[i], topo.heights[i])
    ve = v[perm] @ rot.T
    fb = edge_factors(pe, ve, ref, topo.heights[i], n, a, h)
    ft = edge_factors(pe, ve, ref, topo.heights[i + 1], n, a, h)
    labels = wall_labels(n)
    walls = []
    for eta in range(n):
        nn = nc[perm[eta]]
        ae = 2 * np.pi * eta / n
        big_n = np.array([-nn[0] * np.sin(ae) + nn[1] * np.cos(ae), nn[2], nn[0] * np.cos(ae) + nn[1] * np.sin(ae)])
        dn, dsl = panel_angles(big_n)
        nf = normals[perm[eta]]
        walls.append(
            {
                "eta": eta,
                "label": labels[eta],
                "plane": [*nf.tolist(), float(ds[perm[eta]] - nf @ origin)],
                "dn_deg": dn,
                "ds_deg": dsl,
                **edge_values(fb, ft, eta),
            }
        )
    return walls


def reference_planes(syn: Synthetic) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per segment, the planes an ideal analysis of this scan would find: least squares on each
    wall's true (noise-free, deformed) points; a wall whose true points cover less than 5 % of
    its panel is imputed from the regular polygon of the others, as the analysis does."""
    geo = syn.geometry
    pts_all = syn.wall_true if syn.wall_true is not None else syn.wall_clean
    out = []
    for i in range(len(geo.d)):
        normals, d = geo.normals[i].copy(), geo.d[i].copy()
        lab = syn.wall_index[i]
        z0, z1 = geo.bounds[i], geo.bounds[i + 1]
        up = np.array([0.0, 0.0, 1.0])
        cov = coverage(pts_all[i], lab, normals, d, (up, -z0), (up, -z1), 0.5 * (z0 + z1))
        counts = np.bincount(lab, minlength=len(d))
        seen = (cov >= PARTIAL) & (counts >= MIN_INLIERS)
        for j in np.flatnonzero(seen):
            nn, dd, _ = fit_plane(pts_all[i][lab == j])
            if nn @ geo.normals[i][j] < 0:
                nn, dd = -nn, -dd
            normals[j], d[j] = nn, dd
        if not seen.all():
            model = fit_polygon(normals, d, seen, 0.5 * (z0 + z1))
            for j in np.flatnonzero(~seen):
                normals[j], d[j] = implied_plane(model, int(j), normals, seen)
        out.append((normals, d))
    return out


def reference_estimate(syn: Synthetic, reference_radius: float, **kw) -> dict:
    """What an ideal analysis of this scan would report (:func:`reference_planes`, the
    reference line on the true points): its difference from :func:`truth` is the scenario's
    own reference limit, what no estimator can do better than on these data."""
    pts = syn.wall_true if syn.wall_true is not None else syn.wall_clean
    return truth(syn, reference_radius=reference_radius, planes=reference_planes(syn), wall_points=pts, **kw)


def save_truth(syn: Synthetic, path: str | Path, **kw) -> Path:
    path = Path(path)
    data = {"truth": truth(syn, **kw), **spec_to_dict(syn.spec, syn.sampling)}
    path.write_text(json.dumps(data, indent=2) + "\n")
    return path
