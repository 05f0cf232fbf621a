"""Realistic scans of the synthetic towers: the test oracle and the demo (issue 5).

A scene is the tower (its exact planes from :func:`analysis.synthetic.geometry`, with smooth
bulges of a few millimetres, chamfered or broken corners and window recesses) and what stands
around it: the ground, ledges and a roof, a neighbouring building, bushes and trees, parts the
surveyor could not reach. It is turned into *candidate points*, drawn uniformly on every
surface at a known density, each with its surface normal and the convex occluder it lies on.

A sensor then keeps each candidate with the probability that it returns a point: a Poisson
thinning by the expected density of returns summed over the TLS stations (or UAV flight
lines), which falls with range and incidence and is zero where the line of sight is blocked
by a convex occluder (a segment of the tower: the ledge shadow on the foot of the wall above
it; the neighbouring building; a bush or a crown, partly see-through). Each kept point is
given to one station or line in proportion to its share of that density, and noise is added
along that beam (range noise growing with range and incidence) and across it (angular noise).

The truth stays the exact planes; the noise-free positions of the sampled wall points are
kept (on the exact planes, and as deformed) for the reference line of spec section 14 and for
the tests' reference limit (least squares on each wall's true points).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from analysis import synthetic as sy
from analysis._geometry import line_at_z
from analysis.edges import edges

# candidate kinds
WALL, WINDOW, DAMAGE, LEDGE, ROOF, GROUND, BUILDING, VEGETATION = range(8)
EPS_T = 1e-4  # a ray's ends (station, surface point) never count as blocking it
CHUNK = 200_000
MAX_INCIDENCE_DEG = 85.0  # no return beyond this incidence angle
ROW_M = 1.0  # wall candidates are drawn row by row (1 m), each at its own upper-bound density
MIN_BEAM_SHARE = 0.03  # a beam giving a candidate less than this share of its density is left out


@dataclass(frozen=True)
class Neighbour:
    """A building beside the tower: its nearest facade ``gap_m`` from wall ``wall`` of the
    first segment, turned ``turn_deg`` from parallel, ``width_m`` wide, ``depth_m`` deep and
    ``height_m`` high, with a pitched roof of ``roof_m``."""

    wall: int = 2
    gap_m: float = 1.0
    width_m: float = 12.0
    depth_m: float = 8.0
    height_m: float = 7.0
    roof_m: float = 2.0
    turn_deg: float = 0.0
    along_m: float = 0.0  # shift of its centre along the tower wall


@dataclass(frozen=True)
class Hidden:
    """A part of a wall panel that no sensor records (scaffolding, a sheet, a part the
    surveyor cleaned away): segment i (0-based), wall j (generator order), the panel fractions
    u (across, left to right) and v (height, bottom to top) it covers."""

    segment: int
    wall: int
    u: tuple[float, float] = (0.0, 1.0)
    v: tuple[float, float] = (0.0, 1.0)


@dataclass(frozen=True)
class Scene:
    """What stands on and around the tower. Lengths in metres.

    bulge_m: amplitude of a smooth bulge (or hollow) of every wall panel (a random fraction,
    0.3-1, of it per panel); chamfers/broken: (segment, edge j between walls j and j+1,
    width) of cut or broken corners; bushes/trees: how many; hidden: unseen wall parts."""

    ground_radius_m: float = 8.0
    ground_slope: float = 0.03
    roof: bool = True
    ledges: bool = True
    windows: bool = True
    bulge_m: float = 0.0
    chamfers: tuple[tuple[int, int, float], ...] = ()
    broken: tuple[tuple[int, int, float], ...] = ()
    neighbour: Neighbour | None = None
    bushes: int = 0
    trees: int = 0
    hidden: tuple[Hidden, ...] = ()
    outlier_fraction: float = 0.001
    seed: int = 11
    draw: int = 0  # the random draw of the points and their noise (the layout stays: a re-scan)


@dataclass(frozen=True)
class TLS:
    """Terrestrial laser scanner stations on the ground around the tower.

    density_10m: points per m^2 on a surface facing a station at 10 m (density falls with
    cos(incidence) / range^2); noise: range noise ``range_noise_m + ppm * range`` along the
    beam, grown by 1 / sqrt(cos(incidence)), and ``angular_rad`` * range across it."""

    stations: int = 5
    distance_m: tuple[float, float] = (9.0, 22.0)
    height_m: float = 1.6
    density_10m: float = 1500.0
    max_density: float = 5000.0
    range_noise_m: float = 0.002
    ppm: float = 2e-5
    angular_rad: float = 4e-5
    seed: int = 5
    name: str = "tls"


@dataclass(frozen=True)
class ALS:
    """UAV LiDAR: parallel flight lines at ``altitude_m`` above the ground, ``spacing_m``
    apart, scan angles up to ``max_scan_deg`` from nadir; ``density`` points per m^2 of
    horizontal ground per line at nadir; noise ``noise_m`` along the beam and
    ``horizontal_m`` across."""

    altitude_m: float = 40.0
    spacing_m: float = 20.0
    max_scan_deg: float = 35.0
    heading_deg: float = 20.0
    cross: bool = True  # a second set of lines across the first (a double grid, as UAV surveys of towers fly)
    density: float = 60.0  # per line: ~400 pts/m^2 of ground over the double grid (the paper's ~400 at the roof)
    # an orbit around the tower with the sensor tilted at it, as surveys of a tower's facades fly
    # (the paper: ~400 pts/m^2 on the upper walls): positions, radius beyond the walls, height
    orbit_positions: int = 16
    orbit_m: float = 18.0
    orbit_height_m: float = 28.0
    orbit_density_10m: float = 1100.0  # per m^2 on a wall facing an orbit position 10 m away: ~400 on the walls
    noise_m: float = 0.02
    horizontal_m: float = 0.01
    seed: int = 5
    name: str = "als"


@dataclass
class Candidates:
    """Candidate points of a scene: positions (K, 3) noise-free (deformed) in the tower's local
    frame, unit outward normals (K, 3), the density (1/m^2) each was drawn at, kind codes,
    tower segment and wall (generator order, -1 elsewhere), their exact-plane positions (walls;
    elsewhere equal to ``pos``), ``clean`` (a point of the wall surface itself) and the index
    of the occluder each lies on (-1: none)."""

    pos: np.ndarray
    normal: np.ndarray
    density: np.ndarray
    kind: np.ndarray
    seg: np.ndarray
    wall: np.ndarray
    exact: np.ndarray
    clean: np.ndarray
    owner: np.ndarray

    @classmethod
    def of(cls, pos, normal, density, kind, *, seg=-1, wall=-1, exact=None, clean=False, owner=-1) -> "Candidates":
        k = len(pos)
        full = lambda v, dt: np.broadcast_to(np.asarray(v, dtype=dt), (k,)).copy()  # noqa: E731
        return cls(pos=np.asarray(pos, float).reshape(k, 3), normal=np.broadcast_to(normal, (k, 3)).astype(float),
                   density=full(density, float), kind=full(kind, np.int8), seg=full(seg, np.int16),
                   wall=full(wall, np.int16), exact=(np.asarray(pos, float) if exact is None else exact).reshape(k, 3),
                   clean=full(clean, bool), owner=full(owner, np.int16))

    @classmethod
    def concat(cls, parts: list["Candidates"]) -> "Candidates":
        parts = [p for p in parts if len(p.pos)]
        return cls(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__})

    def take(self, mask) -> "Candidates":
        return Candidates(**{f: getattr(self, f)[mask] for f in self.__dataclass_fields__})


@dataclass(frozen=True)
class Convex:
    """A convex occluder: inside where n.p + d < 0 for every face (F, 3), (F,); ``opacity``
    the chance that it blocks a ray through it (1 for masonry)."""

    normals: np.ndarray
    d: np.ndarray
    opacity: float = 1.0


@dataclass(frozen=True)
class Blob:
    """An ellipsoidal occluder (a bush, a crown): centre (3,), radii (3,), opacity."""

    centre: np.ndarray
    radii: np.ndarray
    opacity: float = 0.7


@dataclass
class SceneModel:
    candidates: Candidates
    occluders: list = field(default_factory=list)
    stations_keepout: list = field(default_factory=list)  # (centre (2,), radius) where no station stands
    ground_z: callable = None
    centre: np.ndarray = field(default_factory=lambda: np.zeros(2))
    radius: float = 5.0


# --- the tower's surfaces ---------------------------------------------------------------------
def segment_prism(geo, i: int) -> Convex:
    """Segment i's solid: inside its N wall planes and between its bottom and top heights."""
    z0, z1 = geo.bounds[i], geo.bounds[i + 1]
    normals = np.vstack([geo.normals[i], [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]]])
    return Convex(normals, np.concatenate([geo.d[i], [z0, -z1]]))


def _panel_edges(geo, i: int, j: int):
    p, v = edges(geo.normals[i], geo.d[i], geo.bounds[i])
    return p[j - 1], v[j - 1], p[j], v[j]  # left edge (j-1, j), right edge (j, j+1)


def _damage_depth(scene: Scene, i: int, j: int, s_left, s_right, z, n_sides: int, rng) -> np.ndarray:
    """Inward depth (m) of the corner damage at wall j's points: ``s_left``/``s_right`` their
    horizontal distance to the left/right edge. A chamfer of width c cuts the corner flat
    (depth (c - s) tan(pi/N)); a broken corner's width varies with height and is rough."""
    depth = np.zeros(len(z))
    t = np.tan(np.pi / n_sides)
    for (si, edge, c), broken in [(x, False) for x in scene.chamfers] + [(x, True) for x in scene.broken]:
        if si != i or edge not in (j, (j - 1) % n_sides):
            continue
        s = s_right if edge == j else s_left
        width = c * (0.5 + 0.5 * np.sin(2.1 * z + 1.3 * edge)) if broken else np.full(len(z), c)
        d = np.where(s < width, (width - s) * (3 * t if broken else t), 0.0)
        if broken:
            d = np.where(d > 0, d + np.abs(rng.normal(0, 0.01, len(z))), 0.0)
        depth = np.maximum(depth, d)
    return depth


def _bulge(rng, scene: Scene, n_seg: int, n_sides: int) -> np.ndarray:
    """Signed bulge amplitude (m) of every panel (S, N): 0.3-1 of ``bulge_m``, either sign."""
    a = scene.bulge_m * rng.uniform(0.3, 1.0, (n_seg, n_sides))
    return a * rng.choice([-1.0, 1.0], (n_seg, n_sides))


def _hidden(scene: Scene, i: int, j: int, u, v) -> np.ndarray:
    out = np.zeros(len(u), dtype=bool)
    for h in scene.hidden:
        if h.segment == i and h.wall == j:
            out |= (u >= h.u[0]) & (u <= h.u[1]) & (v >= h.v[0]) & (v <= h.v[1])
    return out


def wall_candidates(geo, i: int, j: int, scene: Scene, bulge: float, bound, rng) -> list[Candidates]:
    """Candidates on wall panel (i, j), row by row at each row's upper-bound density, with its
    bulge, corner damage and window (a 1.2 m high recess, 0.3 m deep, with its reveals)."""
    n_sides = len(geo.d[i])
    nrm = geo.normals[i][j]
    z0, z1 = geo.bounds[i], geo.bounds[i + 1]
    lp, lv, rp, rv = _panel_edges(geo, i, j)
    out = []
    window = scene.windows and (j + i) % 3 == 0 and (z1 - z0) > 2.5
    for r0 in np.arange(z0, z1 - 1e-9, ROW_M):
        r1 = min(r0 + ROW_M, z1)
        zm = 0.5 * (r0 + r1)
        a, b = line_at_z(lp, lv, zm), line_at_z(rp, rv, zm)
        width = float(np.linalg.norm(b - a))
        dens = bound(0.5 * (a + b), 0.5 * np.hypot(width, r1 - r0), nrm)
        k = rng.poisson(dens * width * (r1 - r0) / max(np.hypot(nrm[0], nrm[1]), 1e-6))
        z, u = rng.uniform(r0, r1, k), rng.uniform(0.0, 1.0, k)
        left, right = line_at_z(lp, lv, z), line_at_z(rp, rv, z)
        exact = left + u[:, None] * (right - left)
        v = (z - z0) / (z1 - z0)
        keep = ~_hidden(scene, i, j, u, v)
        w_here = np.linalg.norm(right - left, axis=1)
        depth = _damage_depth(scene, i, j, u * w_here, (1 - u) * w_here, z, n_sides, rng)
        kind = np.where(depth > 0, DAMAGE, WALL)
        pos = exact + (bulge * np.sin(np.pi * u) * np.sin(np.pi * v) - depth)[:, None] * nrm
        if window:
            zc, uh = z0 + 0.5 * (z1 - z0), min(0.35, 0.2 * w_here.mean()) / max(w_here.mean(), 1e-6)
            win = (np.abs(u - 0.5) < uh) & (np.abs(z - zc) < 0.6)
            pos[win] -= 0.3 * nrm
            kind = np.where(win, WINDOW, kind)
        c = Candidates.of(pos, nrm, dens, kind, seg=i, wall=j, exact=exact, clean=kind == WALL, owner=i)
        out.append(c.take(keep))
    if window:
        out.append(_reveals(geo, i, j, bound, rng))
    return out


def _reveals(geo, i: int, j: int, bound, rng) -> Candidates:
    """The two vertical jambs of wall (i, j)'s window recess (0.3 m deep, 1.2 m high)."""
    nrm = geo.normals[i][j]
    z0, z1 = geo.bounds[i], geo.bounds[i + 1]
    lp, lv, rp, rv = _panel_edges(geo, i, j)
    zc = z0 + 0.5 * (z1 - z0)
    a, b = line_at_z(lp, lv, zc), line_at_z(rp, rv, zc)
    width = float(np.linalg.norm(b - a))
    uh = min(0.35, 0.2 * width) / width
    dens = bound(0.5 * (a + b), 1.0, nrm)
    k = rng.poisson(dens * 2 * 1.2 * 0.3)
    z = rng.uniform(zc - 0.6, zc + 0.6, k)
    side = rng.choice([-1.0, 1.0], k)
    l2, r2 = line_at_z(lp, lv, z), line_at_z(rp, rv, z)
    edge = l2 + (0.5 + side * uh)[:, None] * (r2 - l2)
    pos = edge - rng.uniform(0, 0.3, k)[:, None] * nrm
    tang = (b - a) / width
    return Candidates.of(pos, -side[:, None] * tang[None, :], dens, WINDOW, seg=i, wall=j, owner=i)


def _inside_prism(xy, z, geo, i: int) -> np.ndarray:
    p = np.column_stack([xy, np.full(len(xy), z) if np.ndim(z) == 0 else z])
    return (p @ geo.normals[i].T + geo.d[i] < 0).all(axis=1)


def ledge_candidates(geo, i: int, bound, rng) -> Candidates:
    """The horizontal ledge on top of segment i where segment i+1 is set back."""
    z1 = geo.bounds[i + 1]
    pt, _ = edges(geo.normals[i], geo.d[i], z1)
    c = pt[:, :2].mean(axis=0)
    r = float(np.linalg.norm(pt[:, :2] - c, axis=1).max())
    dens = bound(np.r_[c, z1], r, np.array([0.0, 0.0, 1.0]))
    k = rng.poisson(dens * 4 * r * r)
    xy = c + rng.uniform(-r, r, (k, 2))
    keep = _inside_prism(xy, z1, geo, i) & ~_inside_prism(xy, z1, geo, i + 1)
    pos = np.column_stack([xy[keep], np.full(int(keep.sum()), z1)])
    return Candidates.of(pos, [0.0, 0.0, 1.0], dens, LEDGE, owner=i)


def roof(geo, rise: float) -> tuple[np.ndarray, np.ndarray, Convex]:
    """The pyramid roof on the top segment: base polygon (N, 3), apex (3,), its solid."""
    top = geo.bounds[-1]
    pt, _ = edges(geo.normals[-1], geo.d[-1], top)
    apex = np.r_[pt[:, :2].mean(axis=0), top + rise]
    inner = np.r_[apex[:2], top + rise / 3]
    nrm, d = [], []
    for j in range(len(pt)):
        n = np.cross(pt[j] - pt[j - 1], apex - pt[j - 1])
        n /= np.linalg.norm(n)
        if n @ (inner - apex) > 0:  # outward: the interior is on the negative side
            n = -n
        nrm.append(n)
        d.append(-n @ apex)
    return pt, apex, Convex(np.vstack([nrm, [[0.0, 0.0, -1.0]]]), np.r_[d, top])


def roof_candidates(geo, rise: float, owner: int, bound, rng) -> Candidates:
    pt, apex, solid = roof(geo, rise)
    parts = []
    for j in range(len(pt)):
        a, b = pt[j - 1], pt[j]
        n = solid.normals[j]
        area = 0.5 * float(np.linalg.norm(np.cross(b - a, apex - a)))
        dens = bound((a + b + apex) / 3, np.linalg.norm(b - a), n)
        k = rng.poisson(dens * area)
        r1, r2 = rng.uniform(0, 1, k), rng.uniform(0, 1, k)
        flip = r1 + r2 > 1
        r1[flip], r2[flip] = 1 - r1[flip], 1 - r2[flip]
        parts.append(Candidates.of(a + r1[:, None] * (b - a) + r2[:, None] * (apex - a), n, dens, ROOF, owner=owner))
    return Candidates.concat(parts)


# --- around the tower ---------------------------------------------------------------------
def ground_height(geo, slope: float):
    """Terrain height (m) at (K, 2) points: level at the tower's foot, falling ``slope`` m/m
    away from the footprint's circumradius."""
    pt, _ = edges(geo.normals[0], geo.d[0], 0.0)
    c = pt[:, :2].mean(axis=0)
    r_in = float(np.linalg.norm(pt[:, :2] - c, axis=1).max())

    def z(xy):
        return -slope * np.maximum(np.linalg.norm(np.atleast_2d(xy) - c, axis=1) - r_in, 0.0)

    return z, c, r_in


def _tiles(lo, hi, size: float):
    """Lower corners (T, 2) of the square tiles of edge ``size`` covering [lo, hi] (2,)."""
    xs = np.arange(lo[0], hi[0], size)
    ys = np.arange(lo[1], hi[1], size)
    return np.array([(x, y) for x in xs for y in ys]).reshape(-1, 2)


def ground_candidates(geo, scene: Scene, footprints: list[Convex], bound, rng, tile: float = 2.0) -> Candidates:
    """Terrain around the tower out to ``ground_radius_m`` (not under the tower or a building),
    drawn tile by tile at each tile's upper-bound density."""
    zf, c, r_in = ground_height(geo, scene.ground_slope)
    r_out = r_in + scene.ground_radius_m
    parts = []
    for t in _tiles(c - r_out, c + r_out, tile):
        mid = t + tile / 2
        if np.linalg.norm(mid - c) > r_out + tile:
            continue
        dens = bound(np.r_[mid, zf(mid[None])[0]], tile * 0.75, np.array([0.0, 0.0, 1.0]))
        k = rng.poisson(dens * tile * tile)
        xy = t + rng.uniform(0, tile, (k, 2))
        xy = xy[np.linalg.norm(xy - c, axis=1) <= r_out]
        pos = np.column_stack([xy, zf(xy)])
        keep = ~_inside_prism(xy, 0.01, geo, 0)
        for f in footprints:
            keep &= ~((np.column_stack([xy, pos[:, 2] + 0.05]) @ f.normals.T + f.d < 0).all(axis=1))
        parts.append(Candidates.of(pos[keep], [0.0, 0.0, 1.0], dens, GROUND))
    return Candidates.concat(parts)


def building(geo, nb: Neighbour, ground_z) -> tuple[Convex, np.ndarray]:
    """The neighbouring house as a convex solid (walls, floor, a gabled roof) and its 10
    corners: the footprint's four at the ground and at the eaves, and the ridge's two."""
    n0 = geo.normals[0][nb.wall]
    az = np.arctan2(n0[1], n0[0])
    pt, _ = edges(geo.normals[0], geo.d[0], 0.0)
    c = pt[:, :2].mean(axis=0)
    apothem = -(n0[:2] @ c + geo.d[0][nb.wall]) / np.hypot(n0[0], n0[1])
    facing = az + np.radians(nb.turn_deg)
    out = np.array([np.cos(facing), np.sin(facing)])  # from the tower towards the house
    along = np.array([-out[1], out[0]])
    front = c + (apothem + nb.gap_m) * np.array([np.cos(az), np.sin(az)]) + nb.along_m * along
    z0 = float(ground_z(front[None])[0]) - 0.5
    foot = [front + s * 0.5 * nb.width_m * along + t * nb.depth_m * out for t in (0.0, 1.0) for s in (-1.0, 1.0)]
    ridge = [front + s * 0.5 * nb.width_m * along + 0.5 * nb.depth_m * out for s in (-1.0, 1.0)]
    eave, top = z0 + 0.5 + nb.height_m, z0 + 0.5 + nb.height_m + nb.roof_m
    corners = np.array([[*p, z0] for p in foot] + [[*p, eave] for p in foot] + [[*p, top] for p in ridge])
    half_d = 0.5 * nb.depth_m
    slope = np.hypot(half_d, nb.roof_m)
    mid = front + half_d * out
    normals, ds = [], []
    for n2, p2 in ((-out, front), (out, front + nb.depth_m * out), (along, mid + 0.5 * nb.width_m * along),
                   (-along, mid - 0.5 * nb.width_m * along)):
        normals.append([*n2, 0.0])
        ds.append(-n2 @ p2)
    normals.append([0.0, 0.0, -1.0])
    ds.append(z0)
    for sgn in (-1.0, 1.0):  # the two roof slopes, through the ridge
        n3 = np.array([*(sgn * out * nb.roof_m / slope), half_d / slope])
        normals.append(n3)
        ds.append(-n3 @ np.r_[mid, top])
    return Convex(np.array(normals), np.array(ds)), corners


def building_candidates(solid: Convex, corners: np.ndarray, owner: int, ground_z, bound, rng,
                        tile: float = 2.0) -> Candidates:
    """Points on the house's four walls (the gable ends up to the ridge) and its roof slopes,
    each face drawn tile by tile in its own plane at the tile's upper-bound density."""
    parts = []
    for f, n in enumerate(solid.normals):
        if n[2] < -0.5:
            continue  # the floor
        on = corners[np.abs(corners @ n + solid.d[f]) < 1e-6]
        e1 = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n, e1)
        o = on.mean(axis=0)
        uv = (on - o) @ np.column_stack([e1, e2])
        others = np.delete(np.arange(len(solid.d)), f)
        for t in _tiles(uv.min(axis=0), uv.max(axis=0), tile):
            mid = o + (t[0] + tile / 2) * e1 + (t[1] + tile / 2) * e2
            dens = bound(mid, tile * 0.75, n)
            k = rng.poisson(dens * tile * tile)
            a, b = (t[:, None] + rng.uniform(0, tile, (2, k)))
            pos = o + a[:, None] * e1 + b[:, None] * e2
            keep = (pos @ solid.normals[others].T + solid.d[others] <= 1e-9).all(axis=1)
            keep &= pos[:, 2] >= ground_z(pos[:, :2]) - 0.02  # nothing below the terrain is seen
            parts.append(Candidates.of(pos[keep], n, dens, BUILDING, owner=owner))
    return Candidates.concat(parts)


def blob_candidates(blob: Blob, owner: int, bound, rng, jitter: float = 0.05) -> Candidates:
    """Foliage: points on an ellipsoid's surface, scattered by ``jitter`` (m), radial normals."""
    r = blob.radii
    area = 4 * np.pi * ((r[0] * r[1]) ** 1.6 + (r[0] * r[2]) ** 1.6 + (r[1] * r[2]) ** 1.6) ** (1 / 1.6) / 3 ** (1 / 1.6)
    dens = bound(blob.centre, float(r.max()), None)
    k = rng.poisson(dens * area)
    u = rng.normal(size=(k, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = blob.centre + u * r + rng.normal(0, jitter, (k, 3))
    keep = pos[:, 2] > blob.centre[2] - r[2] + 0.05
    return Candidates.of(pos[keep], u[keep], dens, VEGETATION, owner=owner)


def vegetation(geo, scene: Scene, ground_z, rng) -> tuple[list[Blob], list[Convex]]:
    """Bushes against the foot of random walls, and trees a few metres out (trunk + crown)."""
    n_sides = len(geo.d[0])
    pt, _ = edges(geo.normals[0], geo.d[0], 0.0)
    blobs, trunks = [], []
    for _ in range(scene.bushes):
        j = int(rng.integers(n_sides))
        foot = pt[j - 1, :2] + rng.uniform(0.2, 0.8) * (pt[j, :2] - pt[j - 1, :2])
        out = geo.normals[0][j][:2] / np.linalg.norm(geo.normals[0][j][:2])
        radii = np.array([rng.uniform(0.6, 1.2), rng.uniform(0.6, 1.2), rng.uniform(0.5, 1.0)])
        xy = foot + out * (radii[0] * 0.6 + rng.uniform(0.1, 0.6))
        blobs.append(Blob(np.r_[xy, ground_z(xy[None])[0] + 0.7 * radii[2]], radii, 0.75))
    c = pt[:, :2].mean(axis=0)
    r0 = float(np.linalg.norm(pt[:, :2] - c, axis=1).max())
    for _ in range(scene.trees):
        a = rng.uniform(0, 2 * np.pi)
        xy = c + (r0 + rng.uniform(3.5, 6.0)) * np.array([np.cos(a), np.sin(a)])
        gz = float(ground_z(xy[None])[0])
        base, rad = gz + rng.uniform(2.5, 3.5), rng.uniform(1.8, 2.6)
        blobs.append(Blob(np.r_[xy, base + rad], np.array([rad, rad, 1.1 * rad]), 0.6))
        trunks.append(_box(np.r_[xy - 0.18, gz - 0.5], np.r_[xy + 0.18, base + 0.5]))
    return blobs, trunks


def _box(lo, hi) -> Convex:
    eye = np.eye(3)
    return Convex(np.vstack([-eye, eye]), np.concatenate([lo, -np.asarray(hi)]))


def box_candidates(box: Convex, owner: int, bound, rng) -> Candidates:
    """Points on the four vertical sides of an axis-aligned box (a trunk)."""
    lo, hi = box.d[:3], -box.d[3:]
    parts = []
    for ax in (0, 1):
        for side, val in ((-1.0, lo[ax]), (1.0, hi[ax])):
            n = np.zeros(3)
            n[ax] = side
            other = 1 - ax
            dens = bound(0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) / 2, n)
            k = rng.poisson(dens * (hi[other] - lo[other]) * (hi[2] - lo[2]))
            pos = np.empty((k, 3))
            pos[:, ax] = val
            pos[:, other] = rng.uniform(lo[other], hi[other], k)
            pos[:, 2] = rng.uniform(lo[2], hi[2], k)
            parts.append(Candidates.of(pos, n, dens, VEGETATION, owner=owner))
    return Candidates.concat(parts)


# --- line of sight ------------------------------------------------------------------------
def _sphere(occ, vertices=None) -> tuple[np.ndarray, float]:
    """Bounding sphere of an occluder, for cheap rejection of rays far from it."""
    if isinstance(occ, Blob):
        return occ.centre, float(occ.radii.max())
    c = vertices.mean(axis=0)
    return c, float(np.linalg.norm(vertices - c, axis=1).max()) + 1e-6


def blocked(p: np.ndarray, s: np.ndarray, occluders: list, spheres: list, owner: np.ndarray, rng) -> np.ndarray:
    """(C,) True where the segment from sensor ``s`` ((3,) or (C, 3)) to point ``p`` (C, 3)
    passes through an occluder other than the one the point lies on."""
    d = p - s
    out = np.zeros(len(p), dtype=bool)
    for k, (occ, (c, rad)) in enumerate(zip(occluders, spheres)):
        t = np.clip(np.einsum("ij,ij->i", np.broadcast_to(c - s, p.shape), d) / np.einsum("ij,ij->i", d, d), 0, 1)
        near = (np.linalg.norm(s + t[:, None] * d - c, axis=1) < rad) & (owner != k) & ~out
        if not near.any():
            continue
        idx = np.flatnonzero(near)
        ss = s if s.ndim == 1 else s[idx]
        hit = _hits(occ, ss, d[idx])
        if occ.opacity < 1.0:
            hit &= rng.uniform(size=len(idx)) < occ.opacity
        out[idx[hit]] = True
    return out


def _hits(occ, s, d) -> np.ndarray:
    """Does the segment s + t d, t in (EPS_T, 1 - EPS_T), enter the occluder?"""
    if isinstance(occ, Blob):
        q0 = (s - occ.centre) / occ.radii
        q1 = d / occ.radii
        a = np.einsum("ij,ij->i", q1, q1)
        b = 2 * np.einsum("ij,ij->i", np.broadcast_to(q0, q1.shape), q1)
        cc = np.einsum("ij,ij->i", np.broadcast_to(q0, q1.shape), np.broadcast_to(q0, q1.shape)) - 1
        disc = b * b - 4 * a * cc
        ok = disc > 0
        r = np.sqrt(np.where(ok, disc, 0.0))
        t0, t1 = (-b - r) / (2 * a), (-b + r) / (2 * a)
        return ok & (t1 > EPS_T) & (t0 < 1 - EPS_T)
    num = np.atleast_2d(s @ occ.normals.T + occ.d)  # > 0: outside that face's half-space
    den = d @ occ.normals.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -num / den
    t_in = np.where(den < 0, t, -np.inf).max(axis=1)
    t_out = np.where(den > 0, t, np.inf).min(axis=1)
    parallel_out = ((den == 0) & (num > 0)).any(axis=1)
    return ~parallel_out & (np.maximum(t_in, EPS_T) < np.minimum(t_out, 1 - EPS_T))


# --- sensors ------------------------------------------------------------------------------
@dataclass
class _Setup:
    """A sensor placed in a scene: fixed beam origins (``stations`` (K, 3): TLS stations or a
    UAV's orbit positions, density ``gain`` cos(incidence) / range^2 up to ``cap``) and ALS
    flight lines (``lines`` (L, 3) points, ``across`` (L, 2) across-track unit vectors, density
    ``line_density`` per m^2 of ground at nadir, scan angles up to ``max_scan``); ``bound(c,
    rad, normal)`` an upper bound of the density over a ball of a surface; the noise model."""

    kind: str
    stations: np.ndarray
    gain: float
    cap: float
    bound: callable
    lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    across: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    line_density: float = 0.0
    max_scan: float = 0.0


def _station_bound(st: np.ndarray, gain: float, cap: float):
    def bound(c, rad, normal):
        """Upper bound of the density over a ball (centre c, radius rad) of a surface with
        ``normal`` (None: any): range and incidence bounded station by station."""
        to = st - np.asarray(c)[None]
        d = np.maximum(np.linalg.norm(to, axis=1) - rad, 1.0)
        cos = 1.0 if normal is None else np.minimum(1.0, (np.abs(to @ normal) + rad) / d)
        return float(np.minimum(gain * cos / d**2, cap).sum())

    return bound


def place_tls(tls: TLS, centre: np.ndarray, radius: float, ground_z, keepout: list, rng) -> _Setup:
    """Stations evenly around the tower (jittered azimuth and distance), 1.6 m above the ground,
    turned away from anything standing where a station would be (a building, a bush, a tree)."""
    k = tls.stations
    az0 = rng.uniform(0, 2 * np.pi)
    out = []
    for s in range(k):
        dist = radius + rng.uniform(*tls.distance_m)
        for turn in np.radians(np.arange(0, 360, 7.0)):
            a = az0 + 2 * np.pi * s / k + rng.normal(0, 0.15) + turn
            xy = centre + dist * np.array([np.cos(a), np.sin(a)])
            if not any(f(xy) for f in keepout):
                break
        out.append([*xy, float(ground_z(xy[None])[0]) + tls.height_m])
    st = np.array(out)
    gain = tls.density_10m * 100.0
    return _Setup("tls", st, gain, tls.max_density, _station_bound(st, gain, tls.max_density))


def place_als(als: ALS, centre: np.ndarray, radius: float, extent: float, ground_z) -> _Setup:
    """Parallel flight lines over the scene, ``spacing_m`` apart, at ``altitude_m`` (and as
    many across them with ``cross``), and an orbit of positions around the tower."""
    reach = extent + als.altitude_m * np.tan(np.radians(als.max_scan_deg))
    offsets = np.arange(-reach, reach + 1e-9, als.spacing_m)
    z = float(ground_z(centre[None])[0]) + als.altitude_m
    lines, across = [], []
    for heading in (als.heading_deg, als.heading_deg + 90.0)[: 2 if als.cross else 1]:
        h = np.radians(heading)
        g = np.array([-np.sin(h), np.cos(h)])
        lines.append(np.column_stack([centre[None] + offsets[:, None] * g[None], np.full(len(offsets), z)]))
        across.append(np.broadcast_to(g, (len(offsets), 2)))
    seeing = (int(np.floor(2 * als.altitude_m * np.tan(np.radians(als.max_scan_deg)) / als.spacing_m)) + 1) * len(lines)
    tan_max = np.tan(np.radians(als.max_scan_deg))
    a = 2 * np.pi * (np.arange(als.orbit_positions) + 0.5) / max(als.orbit_positions, 1)
    orbit = np.column_stack([centre[0] + (radius + als.orbit_m) * np.cos(a), centre[1] + (radius + als.orbit_m) * np.sin(a),
                             np.full(len(a), z - als.altitude_m + als.orbit_height_m)])
    gain = als.orbit_density_10m * 100.0
    orbit_bound = _station_bound(orbit, gain, np.inf)

    def bound(c, rad, normal):
        n = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal)
        f = (abs(n[2]) + np.hypot(n[0], n[1]) * tan_max) if normal is not None else 1 + tan_max
        return als.density * seeing * float(f) + orbit_bound(c, rad, normal)

    return _Setup("als", orbit, gain, np.inf, bound, lines=np.vstack(lines), across=np.vstack(across),
                  line_density=als.density, max_scan=float(np.radians(als.max_scan_deg)))


def _beams(setup: _Setup, p: np.ndarray) -> np.ndarray:
    """Beam origins (C, L + K, 3) of the candidates ``p`` (C, 3): the flight lines' (the sensor
    where the candidate is in its scan plane), then the fixed stations."""
    if not len(setup.lines):
        return np.broadcast_to(setup.stations[None], (len(p), *setup.stations.shape))
    g = setup.across
    lat = np.einsum("cbj,bj->cb", p[:, None, :2] - setup.lines[None, :, :2], g)  # across-track offsets
    xy = p[:, None, :2] - lat[..., None] * g[None]
    on_lines = np.concatenate([xy, np.broadcast_to(setup.lines[None, :, 2:3], (*xy.shape[:2], 1))], axis=2)
    return np.concatenate([on_lines, np.broadcast_to(setup.stations[None], (len(p), *setup.stations.shape))], axis=1)


def _density(setup: _Setup, cand: Candidates, origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected density (C, B) of returns of each beam origin, before occlusion; unit beams."""
    d = cand.pos[:, None, :] - origins
    r = np.linalg.norm(d, axis=2)
    u = d / r[..., None]
    cos_inc = -np.einsum("ij,ibj->ib", cand.normal, u)
    visible = cos_inc > np.cos(np.radians(MAX_INCIDENCE_DEG))
    n_lines = len(setup.lines)
    lam = np.empty_like(r)
    if n_lines:
        ul = u[:, :n_lines]
        visible[:, :n_lines] &= np.arccos(np.clip(-ul[..., 2], -1, 1)) <= setup.max_scan
        lam[:, :n_lines] = setup.line_density * cos_inc[:, :n_lines] / np.maximum(-ul[..., 2], 1e-6)
    lam[:, n_lines:] = np.minimum(setup.gain * cos_inc[:, n_lines:] / r[:, n_lines:] ** 2, setup.cap)
    return np.where(visible, lam, 0.0), u


def scan(setup: _Setup, sensor, cand: Candidates, occluders: list, spheres: list, rng):
    """Poisson thinning of the candidates by the sensor: (indices of the kept candidates, their
    noisy positions (M, 3), the beam origin each came from). The ground under a UAV is scanned
    by its flight lines only: its orbit around the tower sees the ground at grazing angles, a
    small share of its points, and the ground is most of the candidates."""
    if len(setup.lines) and len(setup.stations):
        ground = cand.kind == GROUND
        lines_only = replace(setup, stations=np.zeros((0, 3)))
        parts = [(np.flatnonzero(ground), lines_only), (np.flatnonzero(~ground), setup)]
        out = [(idx[k], pts) for idx, su in parts if len(idx) for k, pts, _ in [_scan(su, sensor, cand.take(idx),
                                                                                       occluders, spheres, rng)]]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]), None
    return _scan(setup, sensor, cand, occluders, spheres, rng)


def _scan(setup: _Setup, sensor, cand: Candidates, occluders: list, spheres: list, rng):
    keep_idx, noisy, origin_of = [], [], []
    for s0 in range(0, len(cand.pos), CHUNK):
        ch = cand.take(slice(s0, s0 + CHUNK))
        origins = _beams(setup, ch.pos)
        lam, u = _density(setup, ch, origins)
        # beams that would give a candidate less than a small share of its density are left
        # out before the (costly) line-of-sight tests: the ground far below a UAV's orbit
        lam[lam < MIN_BEAM_SHARE * lam.sum(axis=1, keepdims=True)] = 0.0
        n_lines = len(setup.lines)
        for b in range(lam.shape[1]):
            live = np.flatnonzero(lam[:, b] > 0)
            if len(live):
                src = origins[live, b] if b < n_lines else setup.stations[b - n_lines]
                lam[live[blocked(ch.pos[live], src, occluders, spheres, ch.owner[live], rng)], b] = 0.0
        total = lam.sum(axis=1)
        kept = np.flatnonzero(rng.uniform(size=len(total)) < total / ch.density)
        cum = np.cumsum(lam[kept], axis=1)
        pick = (cum < rng.uniform(size=len(kept))[:, None] * cum[:, -1:]).sum(axis=1)
        beam = u[kept, pick]
        rr = np.linalg.norm(ch.pos[kept] - origins[kept, pick], axis=1)
        noisy.append(ch.pos[kept] + _noise(setup, sensor, beam, rr, -np.einsum("ij,ij->i", ch.normal[kept], beam), rng))
        keep_idx.append(kept + s0)
        origin_of.append(pick)
    return np.concatenate(keep_idx), np.concatenate(noisy), np.concatenate(origin_of)


def _noise(setup: _Setup, sensor, beam: np.ndarray, rng_m: np.ndarray, cos_inc: np.ndarray, rng) -> np.ndarray:
    """Noise (M, 3): along the beam (range noise, worse far away and at grazing incidence) and
    across it (angular noise for TLS, positioning noise for ALS)."""
    m = len(beam)
    across = rng.normal(size=(m, 3))
    across -= np.einsum("ij,ij->i", across, beam)[:, None] * beam
    if setup.kind == "tls":
        sig_r = (sensor.range_noise_m + sensor.ppm * rng_m) / np.sqrt(np.clip(cos_inc, 0.1, 1.0))
        return rng.normal(size=m)[:, None] * sig_r[:, None] * beam + across * (sensor.angular_rad * rng_m)[:, None]
    return rng.normal(0, sensor.noise_m, m)[:, None] * beam + across * sensor.horizontal_m


# --- a whole scan ---------------------------------------------------------------------------
ROOF_RISE = 0.6  # roof height over the top segment's apothem


def _occluders(geo, spec, scene: Scene, ground_z, rng):
    """(occluders, their bounding spheres, station keep-out tests, blobs, trunks, house)."""
    occ, spheres, keepout = [], [], []
    for i in range(len(geo.d)):
        p0, _ = edges(geo.normals[i], geo.d[i], geo.bounds[i])
        p1, _ = edges(geo.normals[i], geo.d[i], geo.bounds[i + 1])
        occ.append(segment_prism(geo, i))
        spheres.append(_sphere(occ[-1], np.vstack([p0, p1])))
    keepout.append(lambda xy, c=p0[:, :2].mean(axis=0), r=np.linalg.norm(p0[:, :2] - p0[:, :2].mean(axis=0), axis=1).max() + 2.0:
                   np.linalg.norm(xy - c) < r)
    if scene.roof:
        pt, apex, solid = roof(geo, ROOF_RISE * spec.segments[-1].apothem_m)
        occ.append(solid)
        spheres.append(_sphere(solid, np.vstack([pt, apex])))
    house = None
    if scene.neighbour is not None:
        solid, corners = building(geo, scene.neighbour, ground_z)
        occ.append(solid)
        spheres.append(_sphere(solid, corners))
        house = (len(occ) - 1, solid, corners)
        keepout.append(lambda xy, s=solid: bool((np.r_[xy, s.d[4] * -1 + 1.0] @ s.normals[:4].T + s.d[:4] < 2.0).all()))
    blobs, trunks = vegetation(geo, scene, ground_z, rng)
    for t in trunks:
        occ.append(t)
        spheres.append(_sphere(t, np.array([t.d[:3], -t.d[3:]])))
    for b in blobs:
        occ.append(b)
        spheres.append(_sphere(b))
        keepout.append(lambda xy, b=b: np.linalg.norm(xy - b.centre[:2]) < b.radii[:2].max() + 1.0)
    return occ, spheres, keepout, blobs, trunks, house


def _candidates(geo, spec, scene: Scene, bound, occ, blobs, trunks, house, ground_z, rng, bulge_rng) -> Candidates:
    s_count, n_sides = len(geo.d), len(geo.d[0])
    bulge = _bulge(bulge_rng, scene, s_count, n_sides)
    parts = []
    for i in range(s_count):
        for j in range(n_sides):
            parts += wall_candidates(geo, i, j, scene, bulge[i, j], bound, rng)
        if scene.ledges and i + 1 < s_count:
            parts.append(ledge_candidates(geo, i, bound, rng))
    if scene.roof:
        parts.append(roof_candidates(geo, ROOF_RISE * spec.segments[-1].apothem_m, s_count, bound, rng))
    footprints = [house[1]] if house else []
    parts.append(ground_candidates(geo, scene, footprints, bound, rng))
    if house:
        parts.append(building_candidates(house[1], house[2], house[0], ground_z, bound, rng))
    first_blob = len(occ) - len(blobs)
    for k, t in enumerate(trunks):
        parts.append(box_candidates(t, first_blob - len(trunks) + k, bound, rng))
    for k, b in enumerate(blobs):
        parts.append(blob_candidates(b, first_blob + k, bound, rng))
    return Candidates.concat(parts)


def simulate(spec, scene: Scene | None = None, sensor: TLS | ALS | None = None):
    """A realistic scan of the tower ``spec`` (:class:`analysis.synthetic.TowerSpec`) in
    ``scene`` by ``sensor``: a :class:`analysis.synthetic.Synthetic` whose truth is the exact
    planes. Deterministic for given specs (their seeds)."""
    scene = scene or Scene()
    sensor = sensor or TLS()
    geo = sy.geometry(spec)
    rng = np.random.default_rng([scene.seed, sensor.seed])
    ground_z, centre, r_in = ground_height(geo, scene.ground_slope)
    occ, spheres, keepout, blobs, trunks, house = _occluders(geo, spec, scene, ground_z, rng)
    if isinstance(sensor, TLS):
        setup = place_tls(sensor, centre, r_in, ground_z, keepout, rng)
    else:
        setup = place_als(sensor, centre, r_in, r_in + scene.ground_radius_m, ground_z)
    bulge_rng = np.random.default_rng([scene.seed, sensor.seed, 1])  # a wall's bulge is the tower's, not the scan's
    rng = np.random.default_rng([scene.seed, sensor.seed, 2, scene.draw])
    cand = _candidates(geo, spec, scene, setup.bound, occ, blobs, trunks, house, ground_z, rng, bulge_rng)
    idx, noisy, _ = scan(setup, sensor, cand, occ, spheres, rng)
    kept = cand.take(idx)
    pts = noisy
    if scene.outlier_fraction > 0:
        lo, hi = pts.min(axis=0) - 2, pts.max(axis=0) + 2
        pts = np.concatenate([pts, rng.uniform(lo, hi, (int(scene.outlier_fraction * len(pts)), 3))])
    pts = pts[rng.permutation(len(pts))] + np.asarray(spec.origin)
    on_wall = kept.clean
    clean = [kept.exact[on_wall & (kept.seg == i)] for i in range(len(geo.d))]
    true = [kept.pos[on_wall & (kept.seg == i)] for i in range(len(geo.d))]
    index = [kept.wall[on_wall & (kept.seg == i)].astype(int) for i in range(len(geo.d))]
    return sy.Synthetic(points=pts, spec=spec, sampling=None, geometry=geo, wall_clean=clean, wall_index=index,
                        wall_true=true, scene=scene, sensor=sensor, stations=setup.stations)


# --- the realistic scenarios of the test matrix and the demo ---------------------------------
def scenarios() -> dict[str, tuple]:
    """name -> (TowerSpec, Scene, sensor): what real campaigns record (issue 5's list, and
    combinations). Wall indices are in generator order (wall 0 faces ``rotation_deg``)."""
    ged, _ = sy.preset("gediminas")
    hexa, _ = sy.preset("hexagon")
    dodeca, _ = sy.preset("dodecagon")
    top_unseen = tuple(Hidden(3, j, v=(0.5, 1.0)) for j in (1, 4, 6))
    return {
        "tls-stations": (ged, Scene(), TLS(stations=5)),
        "tls-top-unseen": (ged, Scene(hidden=top_unseen), TLS(stations=4)),
        "tls-neighbour": (ged, Scene(neighbour=Neighbour(wall=2, gap_m=1.0)), TLS(stations=5, seed=6)),
        "tls-vegetation": (ged, Scene(bushes=6, trees=2, seed=12), TLS(stations=5, seed=7)),
        "tls-damaged": (ged, Scene(bulge_m=0.003, chamfers=((0, 1, 0.12), (2, 5, 0.08)), broken=((1, 3, 0.2), (3, 6, 0.15)),
                                   seed=13), TLS(stations=6, seed=8)),
        "als-dense": (ged, Scene(ground_radius_m=15.0, seed=14), ALS()),
        "als-clutter": (ged, Scene(ground_radius_m=14.0, neighbour=Neighbour(wall=5, gap_m=2.0, turn_deg=15.0), trees=3,
                                   seed=15), ALS(heading_deg=-30.0, seed=9)),
        "hexagon-combined": (hexa, Scene(neighbour=Neighbour(wall=1, gap_m=0.5, width_m=9.0, height_m=5.0), bushes=3,
                                         chamfers=((0, 4, 0.1),), bulge_m=0.002, seed=16), TLS(stations=4, seed=10)),
        "dodecagon-combined": (dodeca, Scene(trees=2, broken=((1, 7, 0.15),), hidden=(Hidden(2, 3, v=(0.4, 1.0)),),
                                             seed=17), TLS(stations=6, seed=11)),
        "hexagon-als": (hexa, Scene(ground_radius_m=12.0, trees=2, neighbour=Neighbour(wall=4, gap_m=3.0), seed=18),
                        ALS(seed=12)),
        "dodecagon-als": (dodeca, Scene(ground_radius_m=12.0, trees=1, bulge_m=0.002, seed=19), ALS(seed=13)),
    }


def hidden_walls(walls: tuple[int, ...], segment: int = 1) -> tuple:
    """(TowerSpec, Scene, sensor) of the octagon with the given walls (generator order) of one
    segment wholly unseen: what imputation (spec 20) must survive, or refuse."""
    ged, _ = sy.preset("gediminas")
    return ged, Scene(hidden=tuple(Hidden(segment, j) for j in walls), seed=20), TLS(stations=5, seed=14)
