"""The scenes of the scan simulator: the tower and what stands around it.

A scene is the tower (its exact planes from :func:`analysis.simulate.synthetic.geometry`,
with smooth bulges of a few millimetres, chamfered or broken corners and window recesses)
and its surroundings: the ground, ledges and a roof, a neighbouring building, bushes and
trees, parts the surveyor could not reach. It is turned into *candidate points*, drawn
uniformly on every surface at a known density, each with its surface normal and the convex
occluder it lies on; a sensor (:mod:`analysis.simulate.sensors`) then keeps the ones it sees.

The truth stays the exact planes; the noise-free positions of the sampled wall points are
kept (on the exact planes, and as deformed) for the reference line of spec section 14 and for
the tests' reference limit (least squares on each wall's true points).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from analysis.core.geometry import line_at_z
from analysis.reference.edges import edges

# candidate kinds
WALL, WINDOW, DAMAGE, LEDGE, ROOF, GROUND, BUILDING, VEGETATION = range(8)
ROW_M = 1.0  # wall candidates are drawn row by row (1 m), each at its own upper-bound density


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
    # curtain walls joining the tower (a castle's): each a long, thin building against a wall
    curtains: tuple[Neighbour, ...] = ()
    bushes: int = 0
    trees: int = 0
    hidden: tuple[Hidden, ...] = ()
    outlier_fraction: float = 0.001
    seed: int = 11
    draw: int = 0  # the random draw of the points and their noise (the layout stays: a re-scan)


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
        return cls(
            pos=np.asarray(pos, float).reshape(k, 3),
            normal=np.broadcast_to(normal, (k, 3)).astype(float),
            density=full(density, float),
            kind=full(kind, np.int8),
            seg=full(seg, np.int16),
            wall=full(wall, np.int16),
            exact=(np.asarray(pos, float) if exact is None else exact).reshape(k, 3),
            clean=full(clean, bool),
            owner=full(owner, np.int16),
        )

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


def bulge_amplitudes(rng, scene: Scene, n_seg: int, n_sides: int) -> np.ndarray:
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
    for n2, p2 in (
        (-out, front),
        (out, front + nb.depth_m * out),
        (along, mid + 0.5 * nb.width_m * along),
        (-along, mid - 0.5 * nb.width_m * along),
    ):
        normals.append([*n2, 0.0])
        ds.append(-n2 @ p2)
    normals.append([0.0, 0.0, -1.0])
    ds.append(z0)
    for sgn in (-1.0, 1.0):  # the two roof slopes, through the ridge
        n3 = np.array([*(sgn * out * nb.roof_m / slope), half_d / slope])
        normals.append(n3)
        ds.append(-n3 @ np.r_[mid, top])
    return Convex(np.array(normals), np.array(ds)), corners


def building_candidates(
    solid: Convex, corners: np.ndarray, owner: int, ground_z, bound, rng, tile: float = 2.0
) -> Candidates:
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
            a, b = t[:, None] + rng.uniform(0, tile, (2, k))
            pos = o + a[:, None] * e1 + b[:, None] * e2
            keep = (pos @ solid.normals[others].T + solid.d[others] <= 1e-9).all(axis=1)
            keep &= pos[:, 2] >= ground_z(pos[:, :2]) - 0.02  # nothing below the terrain is seen
            parts.append(Candidates.of(pos[keep], n, dens, BUILDING, owner=owner))
    return Candidates.concat(parts)


def blob_candidates(blob: Blob, owner: int, bound, rng, jitter: float = 0.05) -> Candidates:
    """Foliage: points on an ellipsoid's surface, scattered by ``jitter`` (m), radial normals."""
    r = blob.radii
    area = (
        4 * np.pi * ((r[0] * r[1]) ** 1.6 + (r[0] * r[2]) ** 1.6 + (r[1] * r[2]) ** 1.6) ** (1 / 1.6) / 3 ** (1 / 1.6)
    )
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
def bounding_sphere(occ, vertices=None) -> tuple[np.ndarray, float]:
    """Bounding sphere of an occluder, for cheap rejection of rays far from it."""
    if isinstance(occ, Blob):
        return occ.centre, float(occ.radii.max())
    c = vertices.mean(axis=0)
    return c, float(np.linalg.norm(vertices - c, axis=1).max()) + 1e-6
