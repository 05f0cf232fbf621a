"""A cloud that is not one tower: the real sample files of other projects end in a
typed error ("not a tower", "give roi", too few or unusable points), never a crash and never a
made-up tower; a tower inside a town needs a region of interest, and gets one."""

from __future__ import annotations

import numpy as np
import pytest

from analysis import simulate as ss
from analysis.errors import HBIMError, SceneError
from analysis.io import read_cloud
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.simulate import scene
from analysis.simulate import synthetic as sy

REAL = [
    "ahn3_delft_cropped_2.laz",
    "odas_hku_main_building.pcd",
    "pyransac3d_caixa.ply",
    "pcl_lamppost.pcd",
    "pcl_milk.pcd",
    "pcl_table_scene_mug_stereo_textured.pcd",
    "pye57_pumpAVisualReferenceImage.e57",
    "laspy_fullwave.laz",
    "laspy_simple.laz",
    "pdal_data.xyz",
]


@pytest.mark.parametrize("n_sides", [8, 4])
@pytest.mark.parametrize("name", REAL)
def test_real_non_towers_end_in_a_typed_error(real_clouds, name, n_sides):
    try:
        cloud = read_cloud(real_clouds / name)
    except HBIMError:
        return
    with pytest.raises(HBIMError) as exc:
        analyze(cloud, AnalysisParams(n_sides=n_sides))
    assert exc.value.code in ("not_a_tower", "needs_roi", "too_few_points", "walls_unseen", "bad_input")
    assert len(exc.value.message) > 40  # a sentence that says what is wrong


def _town(spec, rng) -> np.ndarray:
    """Walls of eight houses 20-60 m around the tower: dense vertical planes, F0 points."""
    geo = sy.geometry(spec)
    zf, _, _ = scene.ground_height(geo, 0.0)
    pts = []
    for k in range(8):
        nb = ss.Neighbour(
            wall=k % spec.n_sides,
            gap_m=float(rng.uniform(20, 60)),
            width_m=14.0,
            depth_m=10.0,
            height_m=9.0,
            turn_deg=float(rng.uniform(-30, 30)),
            along_m=float(rng.uniform(-10, 10)),
        )
        solid, corners = scene.building(geo, nb, zf)
        cand = scene.building_candidates(solid, corners, 0, zf, lambda c, r, n: 400.0, rng)
        pts.append(cand.pos)
    return np.concatenate(pts) + np.asarray(spec.origin)


@pytest.mark.realistic
def test_a_tower_in_a_town_needs_a_region_of_interest():
    spec, scene, sensor = ss.scenarios()["tls-stations"]
    syn = ss.simulate(spec, scene, sensor)
    cloud = np.concatenate([syn.points, _town(spec, np.random.default_rng(3))])
    with pytest.raises(SceneError) as exc:
        analyze(cloud, AnalysisParams(segment_bounds=tuple(spec.bounds)))
    assert "give roi" in exc.value.message and "%" in exc.value.message
    roi = {"center": list(spec.origin[:2]), "radius": 15.0}
    rep = analyze(cloud, AnalysisParams(segment_bounds=tuple(spec.bounds), roi=roi))
    assert len(rep.segments) == 4 and rep.parameters["roi"]["radius"] == 15.0
