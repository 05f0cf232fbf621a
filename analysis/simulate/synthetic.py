"""Synthetic towers with known geometry: the test oracle and the demo.

A tower is a stack of segments; each segment is a regular N-gon prism built from exact
planes: its own axis (bottom point, lean), per-wall azimuth, apothem and inclination
(taper) with optional per-wall perturbations. Points are sampled on the exact wall panels
(bounded by the neighbouring planes and the horizontal segment limits), with sensor-like
density, noise and occlusion, plus clutter: ledges at the steps, window recesses, ground,
a roof and outliers.

The ground truth of every spec quantity is computed from the exact planes by the spec's own
definitions (:func:`truth`); only the reference line of section 14 depends on which parts of
the walls are seen, so it is fitted on the noise-free positions of the sampled wall points.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from analysis.core.geometry import line_at_z, rotation_to_z
from analysis.reference.edges import edges


@dataclass(frozen=True)
class SegmentSpec:
    """One vertical module. Lengths in metres, angles in degrees.

    apothem_m: horizontal distance from the segment axis to the walls at its bottom;
    taper_deg: inward inclination of every wall (0 = plumb); tilt_deg / tilt_azimuth_deg:
    lean of the segment axis and its direction (math angle from +X); offset_m: horizontal
    shift (dx, dy) of this segment's axis from the top of the one below (its transition)."""

    height_m: float
    apothem_m: float
    taper_deg: float = 0.0
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    offset_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class TowerSpec:
    """A whole tower. ``rotation_deg`` is the azimuth of wall 0's normal (math angle);
    ``origin`` the F0 position of the tower's base centre; ``jitter_*`` the standard
    deviations of per-wall perturbations (azimuth deg, apothem m, taper deg)."""

    n_sides: int = 8
    segments: tuple[SegmentSpec, ...] = (SegmentSpec(6.0, 5.0, 0.5), SegmentSpec(5.0, 4.6, 0.8))
    rotation_deg: float = 12.0
    origin: tuple[float, float, float] = (582000.0, 6061000.0, 120.0)
    jitter_azimuth_deg: float = 0.0
    jitter_apothem_m: float = 0.0
    jitter_taper_deg: float = 0.0
    seed: int = 1

    @property
    def bounds(self) -> np.ndarray:
        """Segment limits z_0..z_S in F0 (m)."""
        return self.origin[2] + np.concatenate([[0.0], np.cumsum([s.height_m for s in self.segments])])


@dataclass(frozen=True)
class Sampling:
    """How the tower is 'scanned'. density in points per m^2 of wall, noise_m the standard
    deviation of isotropic Gaussian noise."""

    sensor: str = "tls"
    density: float = 2000.0
    noise_m: float = 0.003
    occlusion: bool = True
    ledges: bool = True
    windows: bool = True
    ground: bool = True
    roof: bool = True
    outlier_fraction: float = 0.002
    seed: int = 7

    @classmethod
    def tls(cls, **kw) -> "Sampling":
        return replace(cls(), **kw)

    @classmethod
    def als(cls, **kw) -> "Sampling":
        return replace(cls(sensor="als", density=400.0, noise_m=0.02, occlusion=False), **kw)


@dataclass
class Geometry:
    """Exact planes in the tower's local frame (F0 minus origin): per segment normals (N, 3)
    outward, d (N,), wall order j = 0..N-1 counter-clockwise from wall 0."""

    normals: list[np.ndarray]
    d: list[np.ndarray]
    bounds: np.ndarray  # local z of the segment limits (S+1,)


@dataclass
class Synthetic:
    """Points (M, 3) F0, the exact geometry, and the clean wall samples used for the truth."""

    points: np.ndarray
    spec: TowerSpec
    sampling: Sampling
    geometry: Geometry
    wall_clean: list[np.ndarray] = field(default_factory=list)  # per segment (K, 3) local, on the exact planes
    wall_index: list[np.ndarray] = field(default_factory=list)  # per segment (K,) wall j
    wall_true: list[np.ndarray] | None = None  # per segment (K, 3) local, noise-free as deformed (the scan simulator)
    scene: object = None  # analysis.simulate.Scene of a realistic scan
    sensor: object = None  # analysis.simulate.TLS or ALS
    stations: np.ndarray | None = None  # TLS station positions (K, 3) local


def geometry(spec: TowerSpec) -> Geometry:
    """The exact wall planes of every segment."""
    n = spec.n_sides
    rng = np.random.default_rng(spec.seed)
    step = 2 * np.pi / n
    bounds = np.concatenate([[0.0], np.cumsum([s.height_m for s in spec.segments])])
    normals, ds = [], []
    base = np.zeros(3)
    for i, seg in enumerate(spec.segments):
        t, ta = np.radians(seg.tilt_deg), np.radians(seg.tilt_azimuth_deg)
        u = np.array([np.sin(t) * np.cos(ta), np.sin(t) * np.sin(ta), np.cos(t)])
        q = rotation_to_z(u).T  # takes +Z to u
        j = np.arange(n)
        alpha = np.radians(spec.rotation_deg) + j * step + np.radians(rng.normal(0, 1, n) * spec.jitter_azimuth_deg)
        beta = np.radians(seg.taper_deg + rng.normal(0, 1, n) * spec.jitter_taper_deg)
        h = seg.apothem_m + rng.normal(0, 1, n) * spec.jitter_apothem_m
        b = base + np.array([seg.offset_m[0], seg.offset_m[1], 0.0]) if i else base.copy()
        b[2] = bounds[i]
        n_loc = np.stack([np.cos(alpha) * np.cos(beta), np.sin(alpha) * np.cos(beta), np.sin(beta)], axis=1)
        p_loc = np.stack([h * np.cos(alpha), h * np.sin(alpha), np.zeros(n)], axis=1)
        nn = n_loc @ q.T
        pp = b + p_loc @ q.T
        normals.append(nn)
        ds.append(-np.einsum("ij,ij->i", nn, pp))
        base = b + u * (seg.height_m / u[2])  # axis top, bottom of the next
    return Geometry(normals=normals, d=ds, bounds=bounds)


def edges_at(nrm: np.ndarray, d: np.ndarray, z: float):
    return edges(nrm, d, z)


def _inside(p: np.ndarray, nrm: np.ndarray, d: np.ndarray, margin: float = 0.0) -> np.ndarray:
    return (p @ nrm.T + d < -margin).all(axis=1)


# The simple generator's scan model (the realistic one is analysis.simulate.scenarios):
STATION_RANGE = 3.0  # four TLS stations at this many times the widest apothem from the axis
STATION_HEIGHT_M = 1.6  # a tripod's height
FACING_COS = 0.15  # a station sees a wall point when its direction is at least ~9 deg off the wall
# density falls with range as (RANGE_REF / range)^2, RANGE_REF = this many bottom apothems (>= 1 m)
RANGE_REF_APOTHEMS = 2.0
# a window in every third panel of a segment taller than WINDOW_MIN_H_M: 1.2 m high, 0.3 m deep,
# 0.7 m wide but at most 40 % of the panel
WINDOW_MIN_H_M, WINDOW_HALF_H_M, WINDOW_DEPTH_M, WINDOW_HALF_W_M, WINDOW_MAX_HALF_SHARE = 2.5, 0.6, 0.3, 0.35, 0.2
GROUND_RING_M = 4.0  # the ground is sampled this far out from the tower's foot
GROUND_SLOPE = 0.03  # m/m: terrain falling gently away from the tower
ROOF_RISE = 0.6  # the pyramid roof's height over the top segment's apothem
ROOF_DENSITY_SHARE = 0.5  # a roof is seen at half the walls' density
OUTLIER_PAD_M = 2.0  # uniform outliers fill the points' box grown by this


def _stations(spec: TowerSpec, sampling: Sampling) -> np.ndarray | None:
    """The four TLS stations (local), or None without occlusion."""
    if not sampling.occlusion:
        return None
    r_st = STATION_RANGE * max(s.apothem_m for s in spec.segments)
    ang = np.radians(45.0 + 90.0 * np.arange(4) + spec.rotation_deg)
    return np.stack([r_st * np.cos(ang), r_st * np.sin(ang), np.full(4, STATION_HEIGHT_M)], axis=1)


def _seen(pts, u, z, normal, stations, spec: TowerSpec, i: int, j: int, z0: float, z1: float, rng) -> np.ndarray:
    """(K,) the panel points some station sees, thinned with range; on the top segment a patch
    of every third wall hidden behind an obstacle."""
    to_st = stations[None, :, :] - pts[:, None, :]
    dist = np.linalg.norm(to_st, axis=2)
    facing = np.einsum("kij,j->ki", to_st, normal) > FACING_COS * dist
    dmin = np.where(facing, dist, np.inf).min(axis=1)
    keep = np.isfinite(dmin)
    ref = RANGE_REF_APOTHEMS * max(spec.segments[0].apothem_m, 1.0)
    keep &= rng.uniform(0, 1, len(pts)) < np.minimum(1.0, (ref / np.maximum(dmin, 1e-9)) ** 2)
    if i == len(spec.segments) - 1 and j % 3 == 1:
        keep &= ~((u[:, 0] > 0.55) & (z > z0 + 0.5 * (z1 - z0)))
    return keep


def _window(pts, u1, z, edges_lr, normal, z0: float, z1: float, density: float, rng, parts: list) -> np.ndarray:
    """The window of a panel: its reveals and its recessed pane into ``parts``; returns the
    panel points (K,) that fall in it."""
    (lp, lv), (rp, rv) = edges_lr
    zc = z0 + 0.5 * (z1 - z0)
    width_here = np.linalg.norm(line_at_z(rp, rv, zc) - line_at_z(lp, lv, zc))
    hw, hh, depth = min(WINDOW_HALF_W_M, WINDOW_MAX_HALF_SHARE * width_here), WINDOW_HALF_H_M, WINDOW_DEPTH_M
    uc, uh = 0.5, hw / max(width_here, 1e-6)
    win = (np.abs(u1 - uc) < uh) & (np.abs(z - zc) < hh)
    reveal_k = rng.poisson(density * 2 * 2 * hh * depth)
    rz_ = rng.uniform(zc - hh, zc + hh, reveal_k)
    side = rng.choice([-1.0, 1.0], reveal_k)
    l2, r2 = line_at_z(lp, lv, rz_), line_at_z(rp, rv, rz_)
    edge_pt = l2 + (uc + side * uh)[:, None] * (r2 - l2)
    parts.append(edge_pt - rng.uniform(0, depth, reveal_k)[:, None] * normal)
    parts.append(pts[win] - depth * normal)
    return win


def _panel(spec, sampling, geo, i: int, j: int, stations, rng, parts: list) -> np.ndarray:
    """Wall panel (i, j)'s points on the exact plane, windows cut out (their reveals and
    panes go to ``parts``)."""
    nrm, d = geo.normals[i], geo.d[i]
    z0, z1 = geo.bounds[i], geo.bounds[i + 1]
    p, v = edges_at(nrm, d, z0)
    lp, lv = p[j - 1], v[j - 1]  # left edge (j-1, j)
    rp, rv = p[j], v[j]  # right edge (j, j+1)
    wb = np.linalg.norm(line_at_z(rp, rv, z0) - line_at_z(lp, lv, z0))
    wt = np.linalg.norm(line_at_z(rp, rv, z1) - line_at_z(lp, lv, z1))
    area = 0.5 * (wb + wt) * (z1 - z0) / max(np.hypot(nrm[j, 0], nrm[j, 1]), 1e-6)
    k = rng.poisson(sampling.density * area)
    z = rng.uniform(z0, z1, k)
    u = rng.uniform(0, 1, k)[:, None]
    left, right = line_at_z(lp, lv, z), line_at_z(rp, rv, z)
    pts = left + u * (right - left)
    if stations is not None:
        keep = _seen(pts, u, z, nrm[j], stations, spec, i, j, z0, z1, rng)
        pts, u, z = pts[keep], u[keep], z[keep]
    u1 = u[:, 0]
    if sampling.windows and (j + i) % 3 == 0 and (z1 - z0) > WINDOW_MIN_H_M:
        win = _window(pts, u1, z, ((lp, lv), (rp, rv)), nrm[j], z0, z1, sampling.density, rng, parts)
        return pts[~win]
    return pts


def _ledge(geo, i: int, density: float, rng) -> np.ndarray:
    """The horizontal ledge between segment i's top and segment i+1's set-back bottom."""
    nrm, d, z1 = geo.normals[i], geo.d[i], geo.bounds[i + 1]
    pt, _ = edges_at(nrm, d, z1)
    r_out = np.linalg.norm(pt[:, :2] - pt[:, :2].mean(axis=0), axis=1).max()
    c = pt[:, :2].mean(axis=0)
    kk = rng.poisson(density * 4 * r_out**2)
    xy = c + rng.uniform(-r_out, r_out, (kk, 2))
    cand = np.column_stack([xy, np.full(kk, z1)])
    return cand[_inside(cand, nrm, d) & ~_inside(cand, geo.normals[i + 1], geo.d[i + 1])]


def _ground(geo, density: float, rng) -> np.ndarray:
    """A ring of terrain around the foot, falling gently away, none under the tower."""
    p0, _ = edges_at(geo.normals[0], geo.d[0], 0.0)
    c = p0[:, :2].mean(axis=0)
    r_in = np.linalg.norm(p0[:, :2] - c, axis=1).max()
    r_out = r_in + GROUND_RING_M
    kk = rng.poisson(density * 0.5 * np.pi * (r_out**2 - r_in**2))
    rr = np.sqrt(rng.uniform(0, 1, kk) * (r_out**2))
    aa = rng.uniform(0, 2 * np.pi, kk)
    xy = c + np.column_stack([rr * np.cos(aa), rr * np.sin(aa)])
    g = np.column_stack([xy, -GROUND_SLOPE * np.maximum(rr - r_in, 0)])
    return g[~_inside(g + [0, 0, 0.01], geo.normals[0], geo.d[0])]


def _roof(spec: TowerSpec, geo, density: float, rng) -> list[np.ndarray]:
    """The pyramid roof's triangles on the top segment, one array per wall."""
    total_h = geo.bounds[-1]
    pt, _ = edges_at(geo.normals[-1], geo.d[-1], total_h)
    apex = np.r_[pt[:, :2].mean(axis=0), total_h + ROOF_RISE * spec.segments[-1].apothem_m]
    out = []
    for j in range(spec.n_sides):
        a_, b_ = pt[j - 1], pt[j]
        area = 0.5 * np.linalg.norm(np.cross(b_ - a_, apex - a_))
        kk = rng.poisson(ROOF_DENSITY_SHARE * density * area)
        r1, r2 = rng.uniform(0, 1, kk), rng.uniform(0, 1, kk)
        flip = r1 + r2 > 1
        r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
        out.append(a_ + r1[:, None] * (b_ - a_) + r2[:, None] * (apex - a_))
    return out


def _noisy(parts: list, sampling: Sampling, rng) -> np.ndarray:
    """Every part with the sensor's noise, the outliers added, in random order (local)."""
    pts = np.concatenate(parts)
    pts = pts + rng.normal(0, sampling.noise_m, pts.shape)
    if sampling.outlier_fraction > 0:
        lo, hi = pts.min(axis=0) - OUTLIER_PAD_M, pts.max(axis=0) + OUTLIER_PAD_M
        k = int(sampling.outlier_fraction * len(pts))
        pts = np.concatenate([pts, rng.uniform(lo, hi, (k, 3))])
    return pts[rng.permutation(len(pts))]


def generate(spec: TowerSpec | None = None, sampling: Sampling | None = None) -> Synthetic:
    """Sample a synthetic tower. Deterministic for given specs (seeds inside them)."""
    spec = spec or TowerSpec()
    sampling = sampling or Sampling()
    rng = np.random.default_rng(sampling.seed)
    geo = geometry(spec)
    stations = _stations(spec, sampling)
    parts, clean_all, idx_all = [], [], []
    for i in range(len(spec.segments)):
        walls = [_panel(spec, sampling, geo, i, j, stations, rng, parts) for j in range(spec.n_sides)]
        clean_all.append(np.concatenate(walls))
        idx_all.append(np.concatenate([np.full(len(w), j) for j, w in enumerate(walls)]))
        parts.append(clean_all[-1])
        if sampling.ledges and i + 1 < len(spec.segments):
            parts.append(_ledge(geo, i, sampling.density, rng))
    if sampling.ground:
        parts.append(_ground(geo, sampling.density, rng))
    if sampling.roof:
        parts.extend(_roof(spec, geo, sampling.density, rng))
    pts = _noisy(parts, sampling, rng) + np.asarray(spec.origin)
    return Synthetic(points=pts, spec=spec, sampling=sampling, geometry=geo, wall_clean=clean_all, wall_index=idx_all)


def write_cloud(points: np.ndarray, path: str | Path) -> Path:
    """Write (M, 3) F0 points as LAS/LAZ (by suffix, mm resolution) or binary PLY."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".las", ".laz"):
        import laspy  # optional heavy dependency, loaded for a LAS/LAZ file only

        header = laspy.LasHeader(point_format=3, version="1.2")
        header.scales = np.array([0.001, 0.001, 0.001])
        header.offsets = np.floor(points.min(axis=0))
        with laspy.open(str(path), mode="w", header=header) as writer:
            step = 2_000_000
            for s in range(0, len(points), step):
                rec = laspy.ScaleAwarePointRecord.zeros(min(step, len(points) - s), header=header)
                rec.x, rec.y, rec.z = points[s : s + step, 0], points[s : s + step, 1], points[s : s + step, 2]
                writer.write_points(rec)
        return path
    if suffix == ".ply":
        head = (
            f"ply\nformat binary_little_endian 1.0\ncomment hbim-symmetry synthetic tower\n"
            f"element vertex {len(points)}\nproperty double x\nproperty double y\nproperty double z\nend_header\n"
        )
        with open(path, "wb") as fh:
            fh.write(head.encode("ascii"))
            fh.write(np.ascontiguousarray(points, dtype="<f8").tobytes())
        return path
    raise ValueError(f"unknown cloud suffix {suffix!r}: use .las, .laz or .ply")


def spec_to_dict(spec: TowerSpec, sampling: Sampling) -> dict:
    return {"tower": asdict(spec), "sampling": asdict(sampling)}


def _presets() -> dict[str, TowerSpec]:
    """The named demo towers (each sampled TLS-like by default)."""
    gediminas = (
        SegmentSpec(5.0, 5.2, 0.6, 0.15, 30.0),
        SegmentSpec(4.5, 4.85, 0.4, 0.25, 75.0, (0.02, -0.01)),
        SegmentSpec(4.0, 4.6, 0.9, 0.1, 200.0, (-0.015, 0.01)),
        SegmentSpec(3.5, 4.3, 0.3, 0.3, 300.0, (0.01, 0.02)),
    )
    hexagon = (SegmentSpec(6.0, 3.8, 0.3, 0.2, 120.0), SegmentSpec(5.0, 3.4, 0.6, 0.1, 10.0))
    dodecagon = (SegmentSpec(5.0, 6.1, 0.4), SegmentSpec(4.0, 5.7, 0.7, 0.2, 250.0), SegmentSpec(3.5, 5.4, 0.2))
    jitter = {"jitter_azimuth_deg": 0.3}
    return {
        "gediminas": TowerSpec(
            n_sides=8, segments=gediminas, rotation_deg=17.0, jitter_apothem_m=0.02, jitter_taper_deg=0.2, **jitter
        ),
        "hexagon": TowerSpec(n_sides=6, segments=hexagon, rotation_deg=-8.0, jitter_apothem_m=0.015, **jitter),
        "dodecagon": TowerSpec(n_sides=12, segments=dodecagon, rotation_deg=5.0),
    }


def preset(name: str) -> tuple[TowerSpec, Sampling]:
    """Named demo towers: 'gediminas' (octagon, 4 segments), 'hexagon', 'dodecagon'."""
    towers = _presets()
    if name not in towers:
        raise ValueError(f"unknown preset {name!r}: {', '.join(towers)}")
    return towers[name], Sampling.tls()
