"""USD scene of an analysis (spec section 17).

metersPerUnit 1, upAxis Z, defaultPrim /Tower. Fixed prim paths: /Tower/Segment_<i>/Axis
(BasisCurves), /Tower/Segment_<i>/Walls/Wall_<eta> (Mesh: the IFC wall's outer face),
/Tower/Transitions/T_<i>_<i+1> (BasisCurves), /Tower/ReferencePrism (translucent Mesh) and
/Tower/Cloud (Points, a capped subsample). Every section 12-14 quantity is an attribute
``hbim:<report key>`` of its prim, in the report's units; wall colours come from a diverging
map of one parameter (default: the mean of the four edge depth deviations).
Coordinates are local (F0 minus the report's origin, also stored as ``hbim:origin``).
The attributes are those of the quantity table (:mod:`analysis.quantities`), each estimate
with ``hbim:<key>_sigma`` (spec section 19) when the report has it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.quantities import at
from analysis.results import Report
from service.ifc_export import wall_corners

MAX_CLOUD_POINTS = 100_000


def _keys(level: str) -> tuple[str, ...]:
    """Attribute keys of a level: every quantity, each estimate followed by its sigma."""
    return tuple(k for q in at(level) for k in ((q.key, q.sigma_key) if q.sigma else (q.key,)))


TOWER_KEYS, AXIS_KEYS, WALL_KEYS, TRANSITION_KEYS = (_keys(lv) for lv in ("tower", "axis", "wall", "transition"))
DZ_KEYS = ("dz_bot_left_m", "dz_bot_right_m", "dz_top_left_m", "dz_top_right_m")
COLOR_PARAMETERS = ("dz_mean_m",) + tuple(q.key for q in at("wall") if q.kind == "float" and q.size == 1)


def _value(w, key: str):
    if key == "dz_mean_m":
        return float(np.mean([getattr(w, k) for k in DZ_KEYS]))
    return getattr(w, key)


def diverging(t: float) -> tuple[float, float, float]:
    """Blue (-1) - white (0) - red (+1) colour, linear in display space."""
    t = max(-1.0, min(1.0, t))
    blue, white, red = np.array([0.13, 0.40, 0.67]), np.array([0.97, 0.97, 0.97]), np.array([0.70, 0.09, 0.17])
    c = white + (-t) * (blue - white) if t < 0 else white + t * (red - white)
    return tuple(float(x) for x in c)


def _set(prim, key: str, value) -> None:
    """Author ``hbim:<key>`` with a type that follows the value; nulls stay unauthored."""
    from pxr import Gf, Sdf

    if value is None:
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
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        prim.CreateAttribute(name, Sdf.ValueTypeNames.Double3).Set(Gf.Vec3d(*map(float, value)))
    else:
        prim.CreateAttribute(name, Sdf.ValueTypeNames.DoubleArray).Set([float(v) for v in value])


def write_usd(report: Report, usda_path: str | Path, *, points: np.ndarray | None = None,
              color_parameter: str = "dz_mean_m", reference_prism: bool = True, seed: int = 0,
              usdz: bool = True) -> list[Path]:
    """Write ``scene.usda`` (and ``scene.usdz`` beside it) for ``report``; ``points`` (M, 3) F0
    is the cloud, of which at most MAX_CLOUD_POINTS go into /Tower/Cloud."""
    from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdUtils, Vt

    if color_parameter not in COLOR_PARAMETERS:
        from analysis.errors import ParameterError

        raise ParameterError(f"color parameter must be one of {', '.join(COLOR_PARAMETERS)}, got {color_parameter!r}.")
    usda_path = Path(usda_path)
    origin = np.asarray(report.preprocessing["origin"], dtype=float)
    loc = lambda p: Gf.Vec3f(*map(float, np.asarray(p, dtype=float) - origin))  # noqa: E731
    stage = Usd.Stage.CreateNew(str(usda_path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    tower = UsdGeom.Xform.Define(stage, "/Tower")
    stage.SetDefaultPrim(tower.GetPrim())
    Usd.ModelAPI(tower.GetPrim()).SetKind(Kind.Tokens.component)
    tp = tower.GetPrim()
    for key in TOWER_KEYS:
        _set(tp, key, getattr(report, key))
    _set(tp, "origin", origin.tolist())
    _set(tp, "color_parameter", color_parameter)
    vals = [_value(w, color_parameter) for s in report.segments for w in s.walls]
    scale = max((abs(v) for v in vals if v is not None), default=0.0) or 1.0
    _set(tp, "color_range", [-scale, scale])
    for seg in report.segments:
        i = seg.index
        sp = UsdGeom.Xform.Define(stage, f"/Tower/Segment_{i}").GetPrim()
        _set(sp, "index", i)
        _set(sp, "z_bottom_m", seg.z_bottom_m)
        _set(sp, "z_top_m", seg.z_top_m)
        ax = seg.axis
        curve = UsdGeom.BasisCurves.Define(stage, f"/Tower/Segment_{i}/Axis")
        curve.CreateTypeAttr(UsdGeom.Tokens.linear)
        curve.CreatePointsAttr(Vt.Vec3fArray([loc(ax.bottom), loc(ax.top)]))
        curve.CreateCurveVertexCountsAttr(Vt.IntArray([2]))
        curve.CreateWidthsAttr(Vt.FloatArray([0.1]))
        curve.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.1, 0.1, 0.1)]))
        for key in AXIS_KEYS:
            _set(curve.GetPrim(), key, getattr(ax, key))
        UsdGeom.Scope.Define(stage, f"/Tower/Segment_{i}/Walls")
        for w in seg.walls:
            mesh = UsdGeom.Mesh.Define(stage, f"/Tower/Segment_{i}/Walls/Wall_{w.eta}")
            corners = wall_corners(report, seg, w.eta)
            mesh.CreatePointsAttr(Vt.Vec3fArray([loc(c) for c in corners]))
            mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
            mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
            mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            mesh.CreateDoubleSidedAttr(True)
            lo, hi = corners.min(axis=0) - origin, corners.max(axis=0) - origin
            mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
            v = _value(w, color_parameter)
            col = diverging(0.0 if v is None else v / scale)
            mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*col)]))
            UsdGeom.Primvar(mesh.GetDisplayColorAttr()).SetInterpolation(UsdGeom.Tokens.constant)
            for key in WALL_KEYS:
                _set(mesh.GetPrim(), key, getattr(w, key))
    UsdGeom.Scope.Define(stage, "/Tower/Transitions")
    segs = {s.index: s for s in report.segments}
    for t in report.transitions:
        lo, up = segs[t.lower], segs[t.upper]
        curve = UsdGeom.BasisCurves.Define(stage, f"/Tower/Transitions/T_{t.lower}_{t.upper}")
        curve.CreateTypeAttr(UsdGeom.Tokens.linear)
        curve.CreatePointsAttr(Vt.Vec3fArray([loc(lo.axis.top), loc(up.axis.bottom)]))
        curve.CreateCurveVertexCountsAttr(Vt.IntArray([2]))
        curve.CreateWidthsAttr(Vt.FloatArray([0.05]))
        for key in ("lower", "upper", *TRANSITION_KEYS):
            _set(curve.GetPrim(), key, getattr(t, key))
    if reference_prism:
        _reference_prism(stage, report, origin)
    if points is not None and len(points):
        rng = np.random.default_rng(seed)
        sub = points if len(points) <= MAX_CLOUD_POINTS else points[np.sort(rng.choice(len(points), MAX_CLOUD_POINTS, replace=False))]
        cloud = UsdGeom.Points.Define(stage, "/Tower/Cloud")
        q = (sub - origin).astype(np.float32)
        cloud.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(q))
        cloud.CreateWidthsAttr(Vt.FloatArray([0.01]))
        UsdGeom.Primvar(cloud.GetWidthsAttr()).SetInterpolation(UsdGeom.Tokens.constant)
        cloud.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, q.min(axis=0))), Gf.Vec3f(*map(float, q.max(axis=0)))]))
        _set(cloud.GetPrim(), "subsample_of", int(len(points)))
    stage.GetRootLayer().Save()
    out = [usda_path]
    if usdz:
        z = usda_path.with_suffix(".usdz")
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(usda_path)), str(z)):
            raise RuntimeError(f"usd-core could not package {usda_path} as {z}")
        out.append(z)
    return out


def _reference_prism(stage, report: Report, origin: np.ndarray) -> None:
    """The reference prism of radius r around the vertical through P'_min, walls turned to the
    cardinal orientation, from the lowest to the highest tower point; translucent."""
    from pxr import Gf, UsdGeom, Vt

    n, r = report.n_sides, report.reference_radius_m
    base = np.asarray(report.segments[0].axis.bottom, dtype=float) - origin
    z1 = float(report.segments[-1].axis.top[2] - origin[2])
    a0 = math.radians(report.cardinal_angle_deg) - 2 * math.pi * report.cardinal_shift / n
    ang = a0 + 2 * math.pi * (np.arange(n) + 0.5) / n  # vertices between wall normals
    ring = np.column_stack([base[0] + r * np.cos(ang), base[1] + r * np.sin(ang)])
    pts = [Gf.Vec3f(float(x), float(y), float(base[2])) for x, y in ring] + [Gf.Vec3f(float(x), float(y), z1) for x, y in ring]
    counts, idx = [], []
    for j in range(n):
        k = (j + 1) % n
        counts.append(4)
        idx += [j, k, n + k, n + j]
    mesh = UsdGeom.Mesh.Define(stage, "/Tower/ReferencePrism")
    mesh.CreatePointsAttr(Vt.Vec3fArray(pts))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(idx))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(True)
    arr = np.array([[p[0], p[1], p[2]] for p in pts])
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, arr.min(0))), Gf.Vec3f(*map(float, arr.max(0)))]))
    mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(0.6, 0.6, 0.6)]))
    mesh.CreateDisplayOpacityAttr(Vt.FloatArray([0.25]))
    UsdGeom.Primvar(mesh.GetDisplayOpacityAttr()).SetInterpolation(UsdGeom.Tokens.constant)
    UsdGeom.Primvar(mesh.GetDisplayColorAttr()).SetInterpolation(UsdGeom.Tokens.constant)
    _set(mesh.GetPrim(), "reference_radius_m", r)


def validate_usd(path: str | Path) -> list[str]:
    """Errors (and warnings) of every registered UsdValidation validator on the file's stage."""
    from pxr import Usd, UsdValidation

    stage = Usd.Stage.Open(str(path))
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    return [f"{e.GetType()}: {e.GetName()}: {e.GetMessage()}" for e in ctx.Validate(stage) if not e.HasNoError()]
