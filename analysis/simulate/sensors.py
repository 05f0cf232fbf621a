"""The sensors of the scan simulator: TLS stations on the ground and UAV flight lines (ALS).

A sensor keeps each candidate point of a scene (:mod:`analysis.simulate.scene`) with the
probability that it returns a point: a Poisson thinning by the expected density of returns
summed over the stations (or lines), which falls with range and incidence and is zero where
the line of sight is blocked by a convex occluder (a segment of the tower: the ledge shadow
on the foot of the wall above it; the neighbouring building; a bush or a crown, partly
see-through). Each kept point is given to one station or line in proportion to its share of
that density, and noise is added along that beam (range noise growing with range and
incidence) and across it (angular noise).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from analysis.core import jit as _jit
from analysis.simulate.scene import GROUND, Blob, Candidates

EPS_T = 1e-4  # a ray's ends (station, surface point) never count as blocking it
CHUNK = 200_000
MAX_INCIDENCE_DEG = 85.0  # no return beyond this incidence angle
MIN_BEAM_SHARE = 0.03  # a beam giving a candidate less than this share of its density is left out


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


def blocked(p: np.ndarray, s: np.ndarray, occluders: list, spheres: list, owner: np.ndarray, rng) -> np.ndarray:
    """(C,) True where the segment from sensor ``s`` ((3,) or (C, 3)) to point ``p`` (C, 3)
    passes through an occluder other than the one the point lies on."""
    d = p - s
    out = np.zeros(len(p), dtype=bool)
    starts = np.ascontiguousarray(np.broadcast_to(s, p.shape), dtype=float)
    for k, (occ, (c, rad)) in enumerate(zip(occluders, spheres)):
        idx = _near(starts, d, np.asarray(c, dtype=float), float(rad), owner, k, out)
        if not len(idx):
            continue
        ss = s if s.ndim == 1 else s[idx]
        hit = _hits(occ, ss, d[idx])
        if occ.opacity < 1.0:
            hit &= rng.uniform(size=len(idx)) < occ.opacity
        out[idx[hit]] = True
    return out


@_jit.jit
def _near(s, d, c, rad, owner, k, out):
    """Indices of the segments s + t d, t in [0, 1], that pass within ``rad`` of ``c``, for the
    points not owned by occluder ``k`` and not blocked yet: the bounding-sphere test of
    :func:`blocked`, one pass without temporaries (the line-of-sight tests were three quarters
    of an ALS scene's simulation)."""
    hit = np.empty(s.shape[0], dtype=np.int64)
    m = 0
    for i in range(s.shape[0]):
        if out[i] or owner[i] == k:
            continue
        dd = d[i, 0] * d[i, 0] + d[i, 1] * d[i, 1] + d[i, 2] * d[i, 2]
        t = ((c[0] - s[i, 0]) * d[i, 0] + (c[1] - s[i, 1]) * d[i, 1] + (c[2] - s[i, 2]) * d[i, 2]) / dd
        t = min(max(t, 0.0), 1.0)
        e0, e1, e2 = s[i, 0] + t * d[i, 0] - c[0], s[i, 1] + t * d[i, 1] - c[1], s[i, 2] + t * d[i, 2] - c[2]
        if np.sqrt(e0 * e0 + e1 * e1 + e2 * e2) < rad:
            hit[m] = i
            m += 1
    return hit[:m]


def compile_kernels() -> None:
    """Compile (or load from numba's cache) the simulator's kernels on tiny inputs."""
    p = np.zeros((1, 3))
    _near(p, p + 1.0, np.zeros(3), 1.0, np.zeros(1, dtype=np.int16), 0, np.zeros(1, dtype=bool))
    lines, across = np.ones((1, 3)), np.ones((1, 2))
    _beam_density(p, p, lines, across, p, np.zeros(5))
    _picked_beams(p, np.zeros(1, dtype=np.int64), lines, across, p)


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
    orbit = np.column_stack(
        [
            centre[0] + (radius + als.orbit_m) * np.cos(a),
            centre[1] + (radius + als.orbit_m) * np.sin(a),
            np.full(len(a), z - als.altitude_m + als.orbit_height_m),
        ]
    )
    gain = als.orbit_density_10m * 100.0
    orbit_bound = _station_bound(orbit, gain, np.inf)

    def bound(c, rad, normal):
        n = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal)
        f = (abs(n[2]) + np.hypot(n[0], n[1]) * tan_max) if normal is not None else 1 + tan_max
        return als.density * seeing * float(f) + orbit_bound(c, rad, normal)

    return _Setup(
        "als",
        orbit,
        gain,
        np.inf,
        bound,
        lines=np.vstack(lines),
        across=np.vstack(across),
        line_density=als.density,
        max_scan=float(np.radians(als.max_scan_deg)),
    )


def _line_origins(p: np.ndarray, line: np.ndarray, across: np.ndarray) -> np.ndarray:
    """(C, 3) where flight line ``line`` (3,) passes over the candidates ``p`` (C, 3) in their
    scan plane: the line's point across-track (unit ``across`` (2,)) of each candidate."""
    lat = (p[:, 0] - line[0]) * across[0] + (p[:, 1] - line[1]) * across[1]
    xy = p[:, :2] - lat[:, None] * across[None]
    return np.column_stack([xy, np.full(len(p), line[2])])


def _density(setup: _Setup, cand: Candidates) -> np.ndarray:
    """Expected density (C, B) of returns of each beam origin (the flight lines', then the
    fixed stations'), before occlusion."""
    consts = np.array(
        [np.cos(np.radians(MAX_INCIDENCE_DEG)), setup.max_scan, setup.line_density, setup.gain, setup.cap]
    )
    return _beam_density(cand.pos, cand.normal, setup.lines, setup.across, setup.stations, consts)


@_jit.jit
def _beam(pos, i, b, lines, across, stations):
    """(unit beam (3,) as three floats, range) from origin ``b`` to candidate ``i``: a flight
    line's beam starts where :func:`_line_origins` puts it, a station's at the station."""
    n_lines = lines.shape[0]
    if b < n_lines:
        g0, g1 = across[b, 0], across[b, 1]
        lat = (pos[i, 0] - lines[b, 0]) * g0 + (pos[i, 1] - lines[b, 1]) * g1
        o0, o1, o2 = pos[i, 0] - lat * g0, pos[i, 1] - lat * g1, lines[b, 2]
    else:
        o0, o1, o2 = stations[b - n_lines, 0], stations[b - n_lines, 1], stations[b - n_lines, 2]
    d0, d1, d2 = pos[i, 0] - o0, pos[i, 1] - o1, pos[i, 2] - o2
    r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    return d0 / r, d1 / r, d2 / r, r


@_jit.jit
def _beam_density(pos, normal, lines, across, stations, consts):
    """The density (C, B) of :func:`_density`, one pass that keeps no beam (the beams and
    their origins as arrays were a third of an ALS scene's simulation; the beam is
    :func:`_beam`'s, written out here with the candidate in locals, which makes the pass 3-4x
    faster): the flight lines' per m^2 of ground over the beam's cosine to the vertical, for
    scan angles within max_scan; the stations' gain cos(incidence) / range^2, capped; 0
    beyond the largest incidence."""
    cos_max, max_scan, line_density, gain, cap = consts[0], consts[1], consts[2], consts[3], consts[4]
    c_n, n_lines = pos.shape[0], lines.shape[0]
    lam = np.zeros((c_n, n_lines + stations.shape[0]))
    for i in range(c_n):
        p0, p1, p2 = pos[i, 0], pos[i, 1], pos[i, 2]
        n0, n1, n2 = normal[i, 0], normal[i, 1], normal[i, 2]
        for b in range(lam.shape[1]):
            if b < n_lines:
                g0, g1 = across[b, 0], across[b, 1]
                lat = (p0 - lines[b, 0]) * g0 + (p1 - lines[b, 1]) * g1
                o0, o1, o2 = p0 - lat * g0, p1 - lat * g1, lines[b, 2]
            else:
                k = b - n_lines
                o0, o1, o2 = stations[k, 0], stations[k, 1], stations[k, 2]
            d0, d1, d2 = p0 - o0, p1 - o1, p2 - o2
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            u0, u1, u2 = d0 / r, d1 / r, d2 / r
            cos_inc = -(n0 * u0 + n1 * u1 + n2 * u2)
            if not cos_inc > cos_max:
                continue
            if b < n_lines:
                if np.arccos(min(max(-u2, -1.0), 1.0)) <= max_scan:
                    lam[i, b] = line_density * cos_inc / max(-u2, 1e-6)
            else:
                lam[i, b] = min(gain * cos_inc / (r * r), cap)
    return lam


@_jit.jit
def _picked_beams(pos, pick, lines, across, stations):
    """(unit beams (M, 3), ranges (M,)) from origin ``pick[m]`` to candidate ``m``."""
    beam, ranges = np.empty((pos.shape[0], 3)), np.empty(pos.shape[0])
    for i in range(pos.shape[0]):
        beam[i, 0], beam[i, 1], beam[i, 2], ranges[i] = _beam(pos, i, pick[i], lines, across, stations)
    return beam, ranges


def scan(setup: _Setup, sensor, cand: Candidates, occluders: list, spheres: list, rng):
    """Poisson thinning of the candidates by the sensor: (indices of the kept candidates, their
    noisy positions (M, 3), the beam origin each came from). The ground under a UAV is scanned
    by its flight lines only: its orbit around the tower sees the ground at grazing angles, a
    small share of its points, and the ground is most of the candidates."""
    if len(setup.lines) and len(setup.stations):
        ground = cand.kind == GROUND
        lines_only = replace(setup, stations=np.zeros((0, 3)))
        parts = [(np.flatnonzero(ground), lines_only), (np.flatnonzero(~ground), setup)]
        out = [
            (idx[k], pts)
            for idx, su in parts
            if len(idx)
            for k, pts, _ in [_scan(su, sensor, cand.take(idx), occluders, spheres, rng)]
        ]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out]), None
    return _scan(setup, sensor, cand, occluders, spheres, rng)


def _scan(setup: _Setup, sensor, cand: Candidates, occluders: list, spheres: list, rng):
    keep_idx, noisy, origin_of = [], [], []
    for s0 in range(0, len(cand.pos), CHUNK):
        ch = cand.take(slice(s0, s0 + CHUNK))
        lam = _density(setup, ch)
        # beams that would give a candidate less than a small share of its density are left
        # out before the (costly) line-of-sight tests: the ground far below a UAV's orbit
        lam[lam < MIN_BEAM_SHARE * lam.sum(axis=1, keepdims=True)] = 0.0
        n_lines = len(setup.lines)
        for b in range(lam.shape[1]):
            live = np.flatnonzero(lam[:, b] > 0)
            if len(live):
                src = (
                    _line_origins(ch.pos[live], setup.lines[b], setup.across[b])
                    if b < n_lines
                    else setup.stations[b - n_lines]
                )
                lam[live[blocked(ch.pos[live], src, occluders, spheres, ch.owner[live], rng)], b] = 0.0
        total = lam.sum(axis=1)
        kept = np.flatnonzero(rng.uniform(size=len(total)) < total / ch.density)
        cum = np.cumsum(lam[kept], axis=1)
        pick = (cum < rng.uniform(size=len(kept))[:, None] * cum[:, -1:]).sum(axis=1)
        beam, rr = _picked_beams(ch.pos[kept], pick, setup.lines, setup.across, setup.stations)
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
