"""Realistic scans of the synthetic towers, the test oracle and the demo: :func:`simulate`
turns a tower, a scene and a sensor into a cloud with its truth, and :func:`scenarios`
names the scenes the tests run (TLS from the ground, ALS, neighbours, vegetation, damage,
unseen parts; N = 6, 8, 12)."""

from __future__ import annotations

import numpy as np

from analysis.reference.edges import edges
from analysis.simulate import synthetic as sy
from analysis.simulate.scene import (
    Candidates,
    Hidden,
    Neighbour,
    Scene,
    blob_candidates,
    bounding_sphere,
    box_candidates,
    building,
    building_candidates,
    bulge_amplitudes,
    ground_candidates,
    ground_height,
    ledge_candidates,
    roof,
    roof_candidates,
    segment_prism,
    vegetation,
    wall_candidates,
)
from analysis.simulate.sensors import ALS, TLS, place_als, place_tls, scan


def simulate(spec, scene: Scene | None = None, sensor: TLS | ALS | None = None):
    """A realistic scan of the tower ``spec`` (:class:`analysis.simulate.synthetic.TowerSpec`) in
    ``scene`` by ``sensor``: a :class:`analysis.simulate.synthetic.Synthetic` whose truth is the exact
    planes. Deterministic for given specs (their seeds)."""
    scene = scene or Scene()
    sensor = sensor or TLS()
    geo = sy.geometry(spec)
    rng = np.random.default_rng([scene.seed, sensor.seed])
    ground_z, centre, r_in = ground_height(geo, scene.ground_slope)
    occ, spheres, keepout, blobs, trunks, houses = occluders_of(geo, spec, scene, ground_z, rng)
    if isinstance(sensor, TLS):
        setup = place_tls(sensor, centre, r_in, ground_z, keepout, rng)
    else:
        setup = place_als(sensor, centre, r_in, r_in + scene.ground_radius_m, ground_z)
    bulge_rng = np.random.default_rng([scene.seed, sensor.seed, 1])  # a wall's bulge is the tower's, not the scan's
    rng = np.random.default_rng([scene.seed, sensor.seed, 2, scene.draw])
    cand = candidates_of(geo, spec, scene, setup.bound, occ, blobs, trunks, houses, ground_z, rng, bulge_rng)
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
    return sy.Synthetic(
        points=pts,
        spec=spec,
        sampling=None,
        geometry=geo,
        wall_clean=clean,
        wall_index=index,
        wall_true=true,
        scene=scene,
        sensor=sensor,
        stations=setup.stations,
    )


# --- the realistic scenarios of the test matrix and the demo ---------------------------------
def scenarios() -> dict[str, tuple]:
    """name -> (TowerSpec, Scene, sensor): what real campaigns record (the occlusions, neighbours,
    vegetation and damage of real scans, and combinations). Wall indices are in generator order
    (wall 0 faces ``rotation_deg``)."""
    ged, _ = sy.preset("gediminas")
    hexa, _ = sy.preset("hexagon")
    dodeca, _ = sy.preset("dodecagon")
    top_unseen = tuple(Hidden(3, j, v=(0.5, 1.0)) for j in (1, 4, 6))
    return {
        "tls-stations": (ged, Scene(), TLS(stations=5)),
        "tls-top-unseen": (ged, Scene(hidden=top_unseen), TLS(stations=4)),
        "tls-neighbour": (ged, Scene(neighbour=Neighbour(wall=2, gap_m=1.0)), TLS(stations=5, seed=6)),
        "tls-vegetation": (ged, Scene(bushes=6, trees=2, seed=12), TLS(stations=5, seed=7)),
        "tls-damaged": (
            ged,
            Scene(bulge_m=0.003, chamfers=((0, 1, 0.12), (2, 5, 0.08)), broken=((1, 3, 0.2), (3, 6, 0.15)), seed=13),
            TLS(stations=6, seed=8),
        ),
        "als-dense": (ged, Scene(ground_radius_m=15.0, seed=14), ALS()),
        "als-clutter": (
            ged,
            Scene(ground_radius_m=14.0, neighbour=Neighbour(wall=5, gap_m=2.0, turn_deg=15.0), trees=3, seed=15),
            ALS(heading_deg=-30.0, seed=9),
        ),
        "hexagon-combined": (
            hexa,
            Scene(
                neighbour=Neighbour(wall=1, gap_m=0.5, width_m=9.0, height_m=5.0),
                bushes=3,
                chamfers=((0, 4, 0.1),),
                bulge_m=0.002,
                seed=16,
            ),
            TLS(stations=4, seed=10),
        ),
        "dodecagon-combined": (
            dodeca,
            Scene(trees=2, broken=((1, 7, 0.15),), hidden=(Hidden(2, 3, v=(0.4, 1.0)),), seed=17),
            TLS(stations=6, seed=11),
        ),
        "hexagon-als": (
            hexa,
            Scene(ground_radius_m=12.0, trees=2, neighbour=Neighbour(wall=4, gap_m=3.0), seed=18),
            ALS(seed=12),
        ),
        "dodecagon-als": (dodeca, Scene(ground_radius_m=12.0, trees=1, bulge_m=0.002, seed=19), ALS(seed=13)),
        **{f"ground-{k}": v for k, v in (("far", _ground(0)), ("sparse-top", _ground(1, density_10m=750.0)))},
        "square-leaning": (SQUARE, Scene(seed=21), TLS(stations=4, distance_m=(12.0, 24.0), seed=15)),
        "pentagon-leaning": (PENTAGON, Scene(bushes=2, seed=22), TLS(stations=4, seed=16)),
        "curtain-walls": (
            ged,
            Scene(
                curtains=tuple(
                    Neighbour(wall=j, gap_m=0.0, width_m=2.2, depth_m=14.0, height_m=9.0, roof_m=0.4) for j in (1, 5)
                ),
                seed=23,
            ),
            TLS(stations=5, seed=17),
        ),
    }


# the tall octagon of issue 18: four segments, the top one 3 m, seen from the ground
TALL_OCTAGON = sy.TowerSpec(
    n_sides=8,
    segments=(
        sy.SegmentSpec(6.0, 5.2, 0.6, 0.15, 30.0),
        sy.SegmentSpec(6.0, 4.85, 0.4, 0.25, 75.0, (0.02, -0.01)),
        sy.SegmentSpec(5.0, 4.6, 0.9, 0.1, 200.0, (-0.015, 0.01)),
        sy.SegmentSpec(3.0, 4.3, 0.3, 0.3, 300.0, (0.01, 0.02)),
    ),
    rotation_deg=17.0,
    jitter_apothem_m=0.02,
    jitter_taper_deg=0.2,
    jitter_azimuth_deg=0.3,
)
# stations 22-30 m from the tower's centre (the tower's inscribed radius is added by place_tls)
FAR_STATIONS_M = (17.0, 25.0)


# the leaning towers of issue 18: a square church tower (28 m, 3 segments) and a pentagon
SQUARE = sy.TowerSpec(
    n_sides=4,
    segments=(
        sy.SegmentSpec(10.0, 4.0, 0.2, 0.4, 45.0),
        sy.SegmentSpec(10.0, 3.7, 0.3, 0.45, 50.0, (0.01, 0.0)),
        sy.SegmentSpec(8.0, 3.4, 0.2, 0.5, 55.0, (0.0, 0.01)),
    ),
    rotation_deg=10.0,
    jitter_apothem_m=0.01,
)
PENTAGON = sy.TowerSpec(
    n_sides=5,
    segments=(sy.SegmentSpec(7.0, 3.6, 0.3, 0.3, 160.0), sy.SegmentSpec(6.0, 3.3, 0.5, 0.35, 170.0, (0.01, -0.01))),
    rotation_deg=-20.0,
)


def _ground(k: int, **tls) -> tuple:
    """Terrestrial survey ``k`` of :data:`TALL_OCTAGON` as a surveyor who cannot reach the top
    makes it: 3 or 4 stations on the ground 22-30 m out (the walls' density falls with height
    as the incidence grows oblique), two wall patches of the upper segments occluded
    (scaffolding, a tree's crown); each survey its own layout and draw."""
    rng = np.random.default_rng([18, k])
    hidden = tuple(
        Hidden(int(i), int(j), u=(float(u), float(u) + 0.4), v=(0.3, 0.9))
        for i, j, u in zip(rng.integers(1, 4, 2), rng.choice(8, 2, replace=False), rng.uniform(0, 0.6, 2))
    )
    sensor = TLS(stations=3 + k % 2, distance_m=FAR_STATIONS_M, seed=40 + k, **tls)
    return TALL_OCTAGON, Scene(hidden=hidden, seed=30 + k), sensor


def ground_surveys(count: int = 7, **tls) -> dict[str, tuple]:
    """``count`` ground surveys (:func:`_ground`) of the tall octagon, ``tls`` overriding the
    scanner's settings (a sparser one: ``density_10m``)."""
    return {f"ground-{k + 1}": _ground(k, **tls) for k in range(count)}


def hidden_walls(walls: tuple[int, ...], segment: int = 1) -> tuple:
    """(TowerSpec, Scene, sensor) of the octagon with the given walls (generator order) of one
    segment wholly unseen: what imputation (spec 20) must survive, or refuse."""
    ged, _ = sy.preset("gediminas")
    return ged, Scene(hidden=tuple(Hidden(segment, j) for j in walls), seed=20), TLS(stations=5, seed=14)


# --- a whole scan ---------------------------------------------------------------------------


def occluders_of(geo, spec, scene: Scene, ground_z, rng):
    """(occluders, their bounding spheres, station keep-out tests, blobs, trunks, and the
    buildings (the neighbour, the curtain walls) as (occluder index, solid, corners))."""
    occ, spheres, keepout = [], [], []
    for i in range(len(geo.d)):
        p0, _ = edges(geo.normals[i], geo.d[i], geo.bounds[i])
        p1, _ = edges(geo.normals[i], geo.d[i], geo.bounds[i + 1])
        occ.append(segment_prism(geo, i))
        spheres.append(bounding_sphere(occ[-1], np.vstack([p0, p1])))
    foot = p0[:, :2].mean(axis=0)
    reach = float(np.linalg.norm(p0[:, :2] - foot, axis=1).max() + 2.0)
    keepout.append(lambda xy, c=foot, r=reach: np.linalg.norm(xy - c) < r)
    if scene.roof:
        pt, apex, solid = roof(geo, sy.ROOF_RISE * spec.segments[-1].apothem_m)
        occ.append(solid)
        spheres.append(bounding_sphere(solid, np.vstack([pt, apex])))
    houses = []
    for nb in ((scene.neighbour,) if scene.neighbour is not None else ()) + scene.curtains:
        solid, corners = building(geo, nb, ground_z)
        occ.append(solid)
        spheres.append(bounding_sphere(solid, corners))
        houses.append((len(occ) - 1, solid, corners))
        keepout.append(lambda xy, s=solid: bool((np.r_[xy, s.d[4] * -1 + 1.0] @ s.normals[:4].T + s.d[:4] < 2.0).all()))
    blobs, trunks = vegetation(geo, scene, ground_z, rng)
    for t in trunks:
        occ.append(t)
        spheres.append(bounding_sphere(t, np.array([t.d[:3], -t.d[3:]])))
    for b in blobs:
        occ.append(b)
        spheres.append(bounding_sphere(b))
        keepout.append(lambda xy, b=b: np.linalg.norm(xy - b.centre[:2]) < b.radii[:2].max() + 1.0)
    return occ, spheres, keepout, blobs, trunks, houses


def candidates_of(geo, spec, scene: Scene, bound, occ, blobs, trunks, houses, ground_z, rng, bulge_rng) -> Candidates:
    s_count, n_sides = len(geo.d), len(geo.d[0])
    bulge = bulge_amplitudes(bulge_rng, scene, s_count, n_sides)
    parts = []
    for i in range(s_count):
        for j in range(n_sides):
            parts += wall_candidates(geo, i, j, scene, bulge[i, j], bound, rng)
        if scene.ledges and i + 1 < s_count:
            parts.append(ledge_candidates(geo, i, bound, rng))
    if scene.roof:
        parts.append(roof_candidates(geo, sy.ROOF_RISE * spec.segments[-1].apothem_m, s_count, bound, rng))
    parts.append(ground_candidates(geo, scene, [h[1] for h in houses], bound, rng))
    for owner, solid, corners in houses:
        parts.append(building_candidates(solid, corners, owner, ground_z, bound, rng))
    first_blob = len(occ) - len(blobs)
    for k, t in enumerate(trunks):
        parts.append(box_candidates(t, first_blob - len(trunks) + k, bound, rng))
    for k, b in enumerate(blobs):
        parts.append(blob_candidates(b, first_blob + k, bound, rng))
    return Candidates.concat(parts)
