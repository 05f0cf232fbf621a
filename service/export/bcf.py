"""changes.bcfzip: the significant patches of a comparison as BCF 2.1 topics (spec 15), written
with bcf-client, so that a BIM author sees them in Revit, ArchiCAD, Bonsai or BIMcollab.

One topic per patch of at least ``min_patch_m2``: it references its wall's IfcWall by GlobalId
(:func:`service.export.ifc.model.element_guid`, stable per tower_id, so it resolves in both
analyses' model.ifc), carries a viewpoint that looks at the patch from outside along the wall's
normal, and says what changed in words, with values and sigmas. Camera coordinates are the
IFC model's (A's F0 less the model origin, :func:`service.export.georef.base_origin`).
"""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np

from analysis.compare.clouds import CloudComparison
from analysis.compare.patches import Patch
from analysis.results import Report
from service.export.georef import base_origin
from service.export.ifc.model import element_guid

AUTHOR = "hbim-symmetry"
TOPIC_TYPE = "Issue"
TOPIC_STATUS = "Open"
# the camera stands this far out from a patch along its wall's normal, a little above it, so the
# whole patch (up to ~4 m across) fills a 60 degree view
VIEW_DISTANCE_M = 6.0
VIEW_RISE_M = 1.5
NAMESPACE = uuid.UUID("5b0c3c7e-6a4b-4f0e-9d59-7f1f3c1d2a10")  # stable topic and viewpoint GUIDs


def wall_guid(report: Report, patch: Patch) -> str:
    """The GlobalId of the patch's IfcWall in ``report``'s model ("Wall {segment}-{label}")."""
    return element_guid(report, "IfcWall", f"Wall {patch.segment}-{patch.label}")


def topic_title(patch: Patch) -> str:
    """ "wall SE, segment 2: +9.1 +- 1.8 mm over 3.1 m^2"."""
    return (
        f"wall {patch.label}, segment {patch.segment}: {1000 * patch.median_m:+.1f} \u00b1 "
        f"{1000 * patch.sigma_m:.1f} mm over {patch.area_m2:.1f} m\u00b2"
    )


def topic_description(patch: Patch, labels: tuple[str, str]) -> str:
    way = "outward (B outside A)" if patch.sign > 0 else "inward (B inside A)"
    x, y = patch.centre_pcse
    return (
        f"M3C2 distance B - A {way}: median {1000 * patch.median_m:+.2f} mm, sigma {1000 * patch.sigma_m:.2f} mm, "
        f"peak {1000 * patch.peak_m:+.2f} mm, over {patch.cells} core cells ({patch.area_m2:.2f} m^2, every one "
        f"beyond its level of detection at 95 %). Centre at x_PCSE {x:.2f} m, y_PCSE {y:.2f} m; "
        f"in A's frame ({patch.centre[0]:.3f}, {patch.centre[1]:.3f}, {patch.centre[2]:.3f}). "
        f"A: {labels[0]}; B: {labels[1]}."
    )


def _camera(report: Report, patch: Patch) -> tuple[list, list, list]:
    """Position, direction and up (IFC model coordinates) of a view onto the patch."""
    wall = report.segments[patch.segment - 1].walls[patch.eta]
    n = np.asarray(wall.plane[:3], dtype=float)
    target = np.asarray(patch.centre, dtype=float) - base_origin(report)
    eye = target + VIEW_DISTANCE_M * n + np.array([0.0, 0.0, VIEW_RISE_M])
    direction = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(direction, [0.0, 0.0, 1.0])
    up = np.cross(right / np.linalg.norm(right), direction)
    return eye.tolist(), direction.tolist(), up.tolist()


def write_bcf(clouds: CloudComparison, report_a: Report, path: Path, labels: tuple[str, str]) -> Path:
    """changes.bcfzip at ``path``: a topic per reported patch (see the module)."""
    from bcf.v2 import model as mdl
    from bcf.v2.bcfxml import BcfXml
    from bcf.v2.visinfo import VisualizationInfoHandler, build_camera_from_vectors, build_components

    bcf = BcfXml.create_new(project_name=f"HBIM symmetry changes: {report_a.tower_id}")
    for k, patch in enumerate(clouds.reported_patches()):
        topic = bcf.add_topic(topic_title(patch), topic_description(patch, labels), AUTHOR, TOPIC_TYPE, TOPIC_STATUS)
        guid = wall_guid(report_a, patch)
        info = mdl.VisualizationInfo(
            guid=str(uuid.uuid5(NAMESPACE, f"{report_a.tower_id}/viewpoint/{k}")),
            components=build_components(guid),
            perspective_camera=build_camera_from_vectors(*_camera(report_a, patch)),
        )
        topic.add_visinfo_handler(VisualizationInfoHandler(info))
    bcf.save(path)
    bcf.close()
    return path
