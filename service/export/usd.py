"""USD scene of an analysis (spec section 17).

metersPerUnit 1, upAxis Z, defaultPrim /Tower. Fixed prim paths: /Tower/Segment_<i>/Axis
(BasisCurves), /Tower/Segment_<i>/Walls/Wall_<eta> (Mesh: the IFC wall's outer face),
/Tower/Transitions/T_<i>_<i+1> (BasisCurves), /Tower/ReferencePrism (translucent Mesh) and
/Tower/Cloud (Points, a capped subsample); materials under /Tower/Looks.

Geometry is in the IFC's local frame (:mod:`service.export.georef`: origin at the tower's base,
axes the grid's); /Tower carries the origin's input coordinates ``hbim:local_origin`` and the
CRS ``hbim:crs`` when known, and every wall and axis prim ``hbim:ifc_global_id``, the GlobalId
of the same element in model.ifc. Every quantity of the table (:mod:`analysis.quantities`) is
an attribute ``hbim:<report key>`` of its prim in the report's units, each estimate with
``hbim:<key>_sigma`` when the report has it; coordinates (the axis points, the wall planes'
offset d, the segments' heights) are given in the stage's local frame like the points.

Colours are UsdPreviewSurface materials (and displayColor for viewers without materials)
from the colour map of :mod:`service.export.colours`; the prism and imputed walls are translucent
through the material's opacity. Every Mesh and BasisCurves has an authored extent. The .usdz
holds the stage as usdc and is byte-identical across runs (fixed zip times and order).
"""

from __future__ import annotations

import struct
import tempfile
import zipfile
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade, UsdValidation, Vt

from analysis.quantities import at
from analysis.results import Report
from service.export import colours
from service.export.georef import LocalFrame, local_frame
from service.export.ifc.model import element_guid
from service.export.ifc.solids import outer_faces

MAX_CLOUD_POINTS = 100_000
AXIS_WIDTH_M, TRANSITION_WIDTH_M, POINT_WIDTH_M = 0.1, 0.05, 0.01
# opacity of the translucent things: the reference prism, and walls imputed without data (colours')
PRISM_OPACITY = 0.25
IMPUTED_OPACITY = colours.IMPUTED_OPACITY
AXIS_RGB, TRANSITION_RGB, PRISM_RGB = (0.95, 0.75, 0.10), (0.1, 0.1, 0.1), (0.6, 0.6, 0.6)
# usdz: every file's data starts at a multiple of this (the USDZ specification), padded with
# an extra field of this id (what USD's own zip writer uses); a fixed time for reproducibility
USDZ_ALIGN, USDZ_PAD_ID, ZIP_TIME = 64, 0x1986, (1980, 1, 1, 0, 0, 0)
# the cloud's subsample is drawn with this seed: every export of a cloud holds the same points
CLOUD_SEED = 0
# masonry is matt: a rough preview surface (UsdPreviewSurface roughness, 0 mirror .. 1 matt)
ROUGHNESS = 0.8
COLOR_PARAMETERS = colours.PARAMETERS
_POINT_KEYS = {"bottom", "top"}  # axis points: written local like the geometry


def _keys(level: str) -> tuple[str, ...]:
    """Attribute keys of a level: every quantity, each estimate followed by its sigma."""
    return tuple(k for q in at(level) for k in ((q.key, q.sigma_key) if q.sigma else (q.key,)))


TOWER_KEYS, AXIS_KEYS, WALL_KEYS, TRANSITION_KEYS = (_keys(lv) for lv in ("tower", "axis", "wall", "transition"))


def _set(prim, key: str, value) -> None:
    """Author ``hbim:<key>`` with a type that follows the value; nulls stay unauthored, and so
    does a vector with a null component (a sigma without the bootstrap)."""
    if value is None or (isinstance(value, (list, tuple)) and any(v is None for v in value)):
        return
    name = f"hbim:{key}"
    if isinstance(value, bool):
        prim.CreateAttribute(name, Sdf.ValueTypeNames.Bool).Set(value)
    elif isinstance(value, int):
        prim.CreateAttribute(name, Sdf.ValueTypeNames.Int).Set(value)
    elif isinstance(value, float):
        prim.CreateAttribute(name, Sdf.ValueTypeNames.Double).Set(value)
    elif isinstance(value, str):
        prim.CreateAttribute(name, Sdf.ValueTypeNames.String).Set(value)
    elif isinstance(value, (list, tuple, np.ndarray)) and len(value) == 3:
        prim.CreateAttribute(name, Sdf.ValueTypeNames.Double3).Set(Gf.Vec3d(*map(float, value)))
    else:
        prim.CreateAttribute(name, Sdf.ValueTypeNames.DoubleArray).Set([float(v) for v in value])


def local_value(obj, key: str, frame: LocalFrame):
    """The attribute value of ``key``: the report's, with coordinates moved to the local frame."""
    v = getattr(obj, key)
    if v is None:
        return None
    if key in _POINT_KEYS:
        return frame.local(v).tolist()
    if key == "plane":
        return [*v[:3], float(v[3] + np.asarray(v[:3]) @ frame.origin)]
    return v


def _vec3f(arr):
    return Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(arr, dtype=np.float32))


def _extent(gprim) -> None:
    """Author the extent the schema computes (points, widths included)."""
    gprim.CreateExtentAttr(UsdGeom.Boundable.ComputeExtentFromPlugins(gprim, Usd.TimeCode.Default()))


def _material(stage, name: str, rgb_linear, opacity: float = 1.0):
    """A UsdPreviewSurface material /Tower/Looks/<name>."""
    mat = UsdShade.Material.Define(stage, f"/Tower/Looks/{name}")
    shader = UsdShade.Shader.Define(stage, f"/Tower/Looks/{name}/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*rgb_linear))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(ROUGHNESS)
    shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(opacity))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return mat


def _paint(gprim, mat, rgb_linear, opacity: float = 1.0) -> None:
    """Bind the material, and give displayColor/displayOpacity for viewers without materials."""
    UsdShade.MaterialBindingAPI.Apply(gprim.GetPrim()).Bind(mat)
    gprim.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*rgb_linear)]))
    UsdGeom.Primvar(gprim.GetDisplayColorAttr()).SetInterpolation(UsdGeom.Tokens.constant)
    if opacity < 1.0:
        gprim.CreateDisplayOpacityAttr(Vt.FloatArray([float(opacity)]))
        UsdGeom.Primvar(gprim.GetDisplayOpacityAttr()).SetInterpolation(UsdGeom.Tokens.constant)


def _curve(stage, path: str, pts, width: float):
    curve = UsdGeom.BasisCurves.Define(stage, path)
    curve.CreateTypeAttr(UsdGeom.Tokens.linear)
    curve.CreatePointsAttr(_vec3f(pts))
    curve.CreateCurveVertexCountsAttr(Vt.IntArray([len(pts)]))
    curve.CreateWidthsAttr(Vt.FloatArray([width]))
    UsdGeom.Primvar(curve.GetWidthsAttr()).SetInterpolation(UsdGeom.Tokens.constant)
    _extent(curve)
    return curve


def _tower(stage, report: Report, frame: LocalFrame, color_parameter: str, rng) -> None:
    tower = UsdGeom.Xform.Define(stage, "/Tower")
    stage.SetDefaultPrim(tower.GetPrim())
    Usd.ModelAPI(tower.GetPrim()).SetKind(Kind.Tokens.component)
    tp = tower.GetPrim()
    for key in TOWER_KEYS:
        _set(tp, key, getattr(report, key))
    _set(tp, "local_origin", frame.origin.tolist())
    if frame.georef is not None:
        _set(tp, "crs", frame.georef.name)
    _set(tp, "color_parameter", color_parameter)
    _set(tp, "color_range", list(rng))
    UsdGeom.Scope.Define(stage, "/Tower/Looks")


def _segment(stage, report: Report, seg, frame: LocalFrame, color_parameter: str, rng, axis_mat) -> None:
    i = seg.index
    sp = UsdGeom.Xform.Define(stage, f"/Tower/Segment_{i}").GetPrim()
    _set(sp, "index", i)
    _set(sp, "z_bottom_m", float(seg.z_bottom_m - frame.origin[2]))
    _set(sp, "z_top_m", float(seg.z_top_m - frame.origin[2]))
    ax = seg.axis
    curve = _curve(stage, f"/Tower/Segment_{i}/Axis", frame.local([ax.bottom, ax.top]), AXIS_WIDTH_M)
    _paint(curve, axis_mat, colours.to_linear(AXIS_RGB))
    for key in AXIS_KEYS:
        _set(curve.GetPrim(), key, local_value(ax, key, frame))
    _set(curve.GetPrim(), "ifc_global_id", element_guid(report, "IfcBuildingElementProxy", f"Axis {i}"))
    UsdGeom.Scope.Define(stage, f"/Tower/Segment_{i}/Walls")
    faces = outer_faces(report, seg, frame.origin)
    for w in seg.walls:
        mesh = UsdGeom.Mesh.Define(stage, f"/Tower/Segment_{i}/Walls/Wall_{w.eta}")
        mesh.CreatePointsAttr(_vec3f(faces[w.eta]))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateDoubleSidedAttr(True)
        _extent(mesh)
        rgb = colours.linear_rgb(colours.wall_t(w, color_parameter, rng))
        opacity = IMPUTED_OPACITY if getattr(w, "status", "measured") == "imputed" else 1.0
        _paint(mesh, _material(stage, f"Wall_{i}_{w.eta}", rgb, opacity), rgb, opacity)
        for key in WALL_KEYS:
            _set(mesh.GetPrim(), key, local_value(w, key, frame))
        _set(mesh.GetPrim(), "ifc_global_id", element_guid(report, "IfcWall", f"Wall {i}-{w.label}"))


def _transitions(stage, report: Report, frame: LocalFrame) -> None:
    UsdGeom.Scope.Define(stage, "/Tower/Transitions")
    segs = {s.index: s for s in report.segments}
    rgb = colours.to_linear(TRANSITION_RGB)
    mat = _material(stage, "Transition", rgb)
    for t in report.transitions:
        pts = frame.local([segs[t.lower].axis.top, segs[t.upper].axis.bottom])
        curve = _curve(stage, f"/Tower/Transitions/T_{t.lower}_{t.upper}", pts, TRANSITION_WIDTH_M)
        _paint(curve, mat, rgb)
        for key in ("lower", "upper", *TRANSITION_KEYS):
            _set(curve.GetPrim(), key, getattr(t, key))


def _cloud(stage, points: np.ndarray, frame: LocalFrame) -> None:
    rng = np.random.default_rng(CLOUD_SEED)
    sub = (
        points
        if len(points) <= MAX_CLOUD_POINTS
        else points[np.sort(rng.choice(len(points), MAX_CLOUD_POINTS, replace=False))]
    )
    cloud = UsdGeom.Points.Define(stage, "/Tower/Cloud")
    cloud.CreatePointsAttr(_vec3f(frame.local(sub)))
    cloud.CreateWidthsAttr(Vt.FloatArray([POINT_WIDTH_M]))
    UsdGeom.Primvar(cloud.GetWidthsAttr()).SetInterpolation(UsdGeom.Tokens.constant)
    _extent(cloud)
    _set(cloud.GetPrim(), "subsample_of", int(len(points)))


def write_usd(
    report: Report,
    usda_path: str | Path,
    *,
    points: np.ndarray | None = None,
    crs: str | None = None,
    color_parameter: str = colours.DEFAULT_PARAMETER,
) -> list[Path]:
    """Write ``scene.usda`` and ``scene.usdz`` beside it for ``report``; ``points`` (M, 3) F0
    is the cloud, of which at most MAX_CLOUD_POINTS go into /Tower/Cloud; ``crs`` the CRS
    option of the export (else the input file's); ``color_parameter`` one of
    COLOR_PARAMETERS (the export options check it)."""
    usda_path = Path(usda_path)
    frame = local_frame(report, crs)
    rng = colours.legend(report, color_parameter)
    stage = Usd.Stage.CreateNew(str(usda_path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    _tower(stage, report, frame, color_parameter, rng)
    axis_mat = _material(stage, "Axis", colours.to_linear(AXIS_RGB))
    for seg in report.segments:
        _segment(stage, report, seg, frame, color_parameter, rng, axis_mat)
    _transitions(stage, report, frame)
    _reference_prism(stage, report, frame)
    if points is not None and len(points):
        _cloud(stage, points, frame)
    stage.GetRootLayer().Save()
    return [usda_path, write_usdz(stage, usda_path.with_suffix(".usdz"))]


def write_usdz(stage, path: Path) -> Path:
    """The stage as a usdc layer in a .usdz package: stored (no compression), data aligned to
    USDZ_ALIGN bytes, fixed times, so the same stage gives the same bytes."""
    with tempfile.TemporaryDirectory() as tmp:
        crate = Path(tmp) / (path.stem + ".usdc")
        if not stage.GetRootLayer().Export(str(crate)):
            raise RuntimeError(f"usd-core could not write {crate}")
        data = crate.read_bytes()
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        info = zipfile.ZipInfo(crate.name, date_time=ZIP_TIME)
        info.compress_type = zipfile.ZIP_STORED
        info.create_system = 3
        info.external_attr = 0o644 << 16
        header = 30 + len(crate.name.encode())  # local file header before the extra field
        pad = (-(header + 4)) % USDZ_ALIGN
        info.extra = struct.pack("<HH", USDZ_PAD_ID, pad) + b"\0" * pad
        zf.writestr(info, data)
    return path


def _reference_prism(stage, report: Report, frame: LocalFrame) -> None:
    """The reference prism of radius r around the vertical through P'_min, walls turned to the
    cardinal orientation, from the lowest to the highest tower point; translucent."""
    n, r = report.n_sides, report.reference_radius_m
    base = frame.local(report.segments[0].axis.bottom)
    z1 = float(frame.local(report.segments[-1].axis.top)[2])
    a0 = np.radians(report.cardinal_angle_deg) - 2 * np.pi * report.cardinal_shift / n
    ang = a0 + 2 * np.pi * (np.arange(n) + 0.5) / n  # vertices between wall normals
    ring = np.column_stack([base[0] + r * np.cos(ang), base[1] + r * np.sin(ang)])
    pts = np.vstack([np.column_stack([ring, np.full(n, base[2])]), np.column_stack([ring, np.full(n, z1)])])
    idx = [v for j in range(n) for v in (j, (j + 1) % n, n + (j + 1) % n, n + j)]
    mesh = UsdGeom.Mesh.Define(stage, "/Tower/ReferencePrism")
    mesh.CreatePointsAttr(_vec3f(pts))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * n))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(idx))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    _extent(mesh)
    rgb = colours.to_linear(PRISM_RGB)
    _paint(mesh, _material(stage, "ReferencePrism", rgb, PRISM_OPACITY), rgb, PRISM_OPACITY)
    _set(mesh.GetPrim(), "reference_radius_m", r)


def validate_usd(path: str | Path) -> list[str]:
    """Errors (and warnings) of every registered UsdValidation validator on the file's stage."""
    stage = Usd.Stage.Open(str(path))
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    return [f"{e.GetType()}: {e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage) if not e.HasNoError()]
