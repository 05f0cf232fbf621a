"""IFC4 export of an analysis (spec section 16).

Project (metre, degree), site, one building, one storey per segment; one IfcWall per wall
panel with a closed Body (IfcPolygonalFaceSet) bounded by its fitted plane, its two actual
edges and the transition planes, given a nominal inward thickness; one IfcBuildingElementProxy
per segment axis (a thin extruded rod as Body, the axis line as Axis); Pset_WallCommon,
Qto_WallBaseQuantities and the HBIM property set on the building, the axes and the walls,
typed through the set's templates, which travel in an IfcProjectLibrary. GlobalIds are
derived from the tower and the element's role, so a re-analysis keeps them.

The model is in local coordinates: F0 minus the report's local origin (whole metres); with a
CRS the origin goes into IfcMapConversion, and true north is the cardinal frame's +Y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.results import Report, SegmentResult
from service.ifc_templates import load_templates, stable_guid, templates_by_variant, _fix_header
from service.pset import AXIS_OBJECT_TYPE, DEFAULT_PSET_NAME, check_pset_name, sigma_values, uncertainty_name, values

AXIS_RADIUS_M = 0.05


@dataclass(frozen=True)
class ExportOptions:
    """pset_name: name of the property set; wall_thickness_m: nominal inward thickness of the
    wall solids (scans see the outside only); crs: "EPSG:NNNN" of F0 or None; sensor: label."""

    pset_name: str = DEFAULT_PSET_NAME
    wall_thickness_m: float = 0.5
    crs: str | None = None
    sensor: str | None = None

    def __post_init__(self):
        from analysis.errors import ParameterError

        check_pset_name(self.pset_name)
        if not 0.01 <= self.wall_thickness_m <= 10:
            raise ParameterError(f"wall_thickness must be between 0.01 and 10 m, got {self.wall_thickness_m!r}.")
        if self.crs is not None:
            code = self.crs.upper().removeprefix("EPSG:")
            if not code.isdigit():
                raise ParameterError(f"crs must be 'EPSG:NNNN', got {self.crs!r}.")
            object.__setattr__(self, "crs", f"EPSG:{int(code)}")


def _plane_hit(p, v, plane) -> np.ndarray:
    n, d = np.asarray(plane[:3]), plane[3]
    t = -(n @ p + d) / (n @ v)
    return p + t * v


def wall_corners(report: Report, seg: SegmentResult, eta: int) -> np.ndarray:
    """Outer face (4, 3) F0 of a wall panel: left-bottom, right-bottom, right-top, left-top
    (counter-clockwise seen from outside), on its two actual edges between the segment's
    bottom and top transition planes."""
    i = seg.index
    n = report.n_sides
    trans = report.transitions
    bottom = trans[i - 2].plane if i > 1 else [0.0, 0.0, 1.0, -seg.z_bottom_m]
    top = trans[i - 1].plane if i <= len(trans) else [0.0, 0.0, 1.0, -seg.z_top_m]
    left, right = seg.edges[(eta - 1) % n], seg.edges[eta]
    pl, vl = np.array(left.point), np.array(left.direction)
    pr, vr = np.array(right.point), np.array(right.direction)
    return np.array([_plane_hit(pl, vl, bottom), _plane_hit(pr, vr, bottom), _plane_hit(pr, vr, top), _plane_hit(pl, vl, top)])


# faces of the wall hexahedron (1-based, outward orientation): outer, inner, bottom, top, left, right
_FACES = ((1, 2, 3, 4), (5, 8, 7, 6), (1, 5, 6, 2), (4, 3, 7, 8), (1, 4, 8, 5), (2, 6, 7, 3))


def _quad_area(q: np.ndarray) -> float:
    return 0.5 * float(np.linalg.norm(np.cross(q[2] - q[0], q[3] - q[1])))


class _Writer:
    def __init__(self, report: Report, opts: ExportOptions):
        import ifcopenshell
        import ifcopenshell.api

        self.api = ifcopenshell.api
        self.report = report
        self.opts = opts
        self.origin = np.asarray(report.preprocessing["origin"], dtype=float)
        self.key = f"{self.origin[0]:.0f}/{self.origin[1]:.0f}/{self.origin[2]:.0f}/{report.n_sides}"
        self.f = ifcopenshell.api.run("project.create_file", version="IFC4")
        self.f.header.file_description.description = ("ViewDefinition [DesignTransferView_V1.0]",)

    def guid(self, role: str) -> str:
        return stable_guid(f"{self.key}/{role}")

    def local(self, p) -> list[float]:
        return [float(x) for x in np.asarray(p, dtype=float) - self.origin]

    # --- structure -------------------------------------------------------------------------
    def build(self):
        api, f, rep = self.api, self.f, self.report
        project = api.run("root.create_entity", f, ifc_class="IfcProject", name="HBIM symmetry analysis")
        # Units explicitly: assign_unit() with no arguments would give millimetres.
        metre = api.run("unit.add_si_unit", f, unit_type="LENGTHUNIT")
        area = api.run("unit.add_si_unit", f, unit_type="AREAUNIT")
        volume = api.run("unit.add_si_unit", f, unit_type="VOLUMEUNIT")
        degree = api.run("unit.add_conversion_based_unit", f, name="degree")
        # (the api's assign_unit keeps them in a set: the order would vary between runs)
        project.UnitsInContext = f.create_entity("IfcUnitAssignment", Units=[metre, area, volume, degree])
        model = api.run("context.add_context", f, context_type="Model")
        self.body = api.run("context.add_context", f, context_type="Model", context_identifier="Body",
                            target_view="MODEL_VIEW", parent=model)
        self.axis_ctx = api.run("context.add_context", f, context_type="Model", context_identifier="Axis",
                                target_view="GRAPH_VIEW", parent=model)
        self.model_ctx = model
        self._true_north()
        if self.opts.crs:
            self._georeference()
        site = api.run("root.create_entity", f, ifc_class="IfcSite", name="Site")
        building = api.run("root.create_entity", f, ifc_class="IfcBuilding", name="Tower")
        # Relationships are created directly (not through the api's assign_* helpers, which
        # re-derive placements in an order that varies between runs): the file stays identical.
        f.create_entity("IfcRelAggregates", GlobalId=self.guid("aggregates/project"), RelatingObject=project, RelatedObjects=[site])
        f.create_entity("IfcRelAggregates", GlobalId=self.guid("aggregates/site"), RelatingObject=site, RelatedObjects=[building])
        site.ObjectPlacement = self._placement(None, [0.0, 0.0, 0.0])
        building.ObjectPlacement = self._placement(site.ObjectPlacement, [0.0, 0.0, 0.0])
        self.project, self.building = project, building
        temps = self._templates()
        self._pset(building, "building", {"report": rep, "sensor": self.opts.sensor,
                                           "version": rep.software.get("version", "")}, temps)
        trans = {t.lower: t for t in rep.transitions}
        storeys = []
        for seg in rep.segments:
            storey = api.run("root.create_entity", f, ifc_class="IfcBuildingStorey", name=f"Segment {seg.index}")
            elev = seg.z_bottom_m - self.origin[2]
            storey.Elevation = float(elev)
            storey.ObjectPlacement = self._placement(building.ObjectPlacement, [0.0, 0.0, float(elev)])
            storeys.append(storey)
            contained = [self._axis(seg, storey, elev, trans.get(seg.index), temps)]
            for w in seg.walls:
                contained.append(self._wall(seg, w, storey, elev, temps))
            f.create_entity("IfcRelContainedInSpatialStructure", GlobalId=self.guid(f"contains/{seg.index}"),
                            RelatingStructure=storey, RelatedElements=contained)
        f.create_entity("IfcRelAggregates", GlobalId=self.guid("aggregates/building"), RelatingObject=building,
                        RelatedObjects=storeys)
        self._stable_ids()
        return f

    def _placement(self, rel, loc):
        f = self.f
        return f.create_entity("IfcLocalPlacement", PlacementRelTo=rel,
                               RelativePlacement=f.create_entity("IfcAxis2Placement3D", Location=f.createIfcCartesianPoint(loc)))

    def _true_north(self):
        rep = self.report
        a = math.radians(rep.cardinal_angle_deg) - 2 * math.pi * rep.cardinal_shift / rep.n_sides
        # the cardinal frame's +Y (Eq. 17) seen in F0: R_Z(theta - 2 c pi / N) (0, 1)
        self.model_ctx.TrueNorth = self.f.createIfcDirection((-math.sin(a), math.cos(a)))

    def _georeference(self):
        f = self.f
        crs = f.create_entity("IfcProjectedCRS", Name=self.opts.crs, Description="F0 of the point cloud")
        f.create_entity("IfcMapConversion", SourceCRS=self.model_ctx, TargetCRS=crs,
                        Eastings=float(self.origin[0]), Northings=float(self.origin[1]),
                        OrthogonalHeight=float(self.origin[2]), XAxisAbscissa=1.0, XAxisOrdinate=0.0, Scale=1.0)

    def _templates(self):
        """Copy the set's templates into the export (IfcProjectLibrary) and return them."""
        f, name = self.f, self.opts.pset_name
        lib_file = load_templates(name)
        src = templates_by_variant(lib_file, name)
        temps = {on: f.add(t) for on, t in src.items()}
        lib = f.create_entity("IfcProjectLibrary", GlobalId=stable_guid(f"library/{name}"), Name=f"{name} templates")
        f.create_entity("IfcRelDeclares", GlobalId=self.guid("declares/library"), RelatingContext=self.project,
                        RelatedDefinitions=[lib])
        f.create_entity("IfcRelDeclares", GlobalId=self.guid("declares/templates"), RelatingContext=lib,
                        RelatedDefinitions=list(temps.values()))
        self._by_template = {on: [] for on in temps}
        self._temps = temps
        return temps

    def _pset(self, element, on: str, ctx: dict, temps):
        """The HBIM set and, when the report has sigmas, its Uncertainty set (spec 16, 19)."""
        name = self.opts.pset_name
        for set_name, vals in ((name, values(on, ctx)), (uncertainty_name(name), sigma_values(on, ctx))):
            if not vals:
                continue
            pset = self.api.run("pset.add_pset", self.f, product=element, name=set_name)
            self.api.run("pset.edit_pset", self.f, pset=pset, properties=vals, pset_template=temps[(set_name, on)])
            self._by_template[(set_name, on)].append(pset)

    # --- elements ----------------------------------------------------------------------------
    def _axis(self, seg, storey, elev, transition, temps):
        api, f = self.api, self.f
        ax = seg.axis
        el = api.run("root.create_entity", f, ifc_class="IfcBuildingElementProxy", name=f"Axis {seg.index}",
                     predefined_type="USERDEFINED")
        el.ObjectType = AXIS_OBJECT_TYPE
        el.Description = "Symmetry axis of the segment (planes method, spec section 5)"
        el.ObjectPlacement = self._placement(storey.ObjectPlacement, [0.0, 0.0, 0.0])
        b = np.array(self.local(ax.bottom)) - [0, 0, elev]
        t = np.array(self.local(ax.top)) - [0, 0, elev]
        d = t - b
        length = float(np.linalg.norm(d))
        z = d / length
        ref = np.cross([0.0, 1.0, 0.0], z)
        ref /= np.linalg.norm(ref)
        pos = f.create_entity("IfcAxis2Placement3D", Location=f.createIfcCartesianPoint(b.tolist()),
                              Axis=f.createIfcDirection(z.tolist()), RefDirection=f.createIfcDirection(ref.tolist()))
        prof = f.create_entity("IfcCircleProfileDef", ProfileType="AREA", Radius=AXIS_RADIUS_M)
        solid = f.create_entity("IfcExtrudedAreaSolid", SweptArea=prof, Position=pos,
                                ExtrudedDirection=f.createIfcDirection((0.0, 0.0, 1.0)), Depth=length)
        body = f.create_entity("IfcShapeRepresentation", ContextOfItems=self.body, RepresentationIdentifier="Body",
                               RepresentationType="SweptSolid", Items=[solid])
        line = f.create_entity("IfcPolyline", Points=[f.createIfcCartesianPoint(b.tolist()), f.createIfcCartesianPoint(t.tolist())])
        axis = f.create_entity("IfcShapeRepresentation", ContextOfItems=self.axis_ctx, RepresentationIdentifier="Axis",
                               RepresentationType="Curve3D", Items=[line])
        el.Representation = f.create_entity("IfcProductDefinitionShape", Representations=[axis, body])
        self._pset(el, "axis", {"segment": seg, "transition": transition}, temps)
        return el

    def _wall(self, seg, w, storey, elev, temps):
        api, f = self.api, self.f
        el = api.run("root.create_entity", f, ifc_class="IfcWall", name=f"Wall {seg.index}-{w.label}",
                     predefined_type="NOTDEFINED")
        el.Description = f"Wall panel eta={w.eta} of segment {seg.index}"
        el.ObjectPlacement = self._placement(storey.ObjectPlacement, [0.0, 0.0, 0.0])
        outer = wall_corners(self.report, seg, w.eta)
        n = np.asarray(w.plane[:3])
        loc = np.array([self.local(p) for p in outer]) - [0, 0, elev]
        inner = loc - self.opts.wall_thickness_m * n
        pts = f.create_entity("IfcCartesianPointList3D", CoordList=[tuple(map(float, p)) for p in np.vstack([loc, inner])])
        faces = [f.create_entity("IfcIndexedPolygonalFace", CoordIndex=face) for face in _FACES]
        mesh = f.create_entity("IfcPolygonalFaceSet", Coordinates=pts, Closed=True, Faces=faces)
        body = f.create_entity("IfcShapeRepresentation", ContextOfItems=self.body, RepresentationIdentifier="Body",
                               RepresentationType="Tessellation", Items=[mesh])
        el.Representation = f.create_entity("IfcProductDefinitionShape", Representations=[body])
        common = api.run("pset.add_pset", f, product=el, name="Pset_WallCommon")
        api.run("pset.edit_pset", f, pset=common, properties={"IsExternal": True})
        qto = api.run("pset.add_qto", f, product=el, name="Qto_WallBaseQuantities")
        height = 0.5 * (np.linalg.norm(outer[3] - outer[0]) + np.linalg.norm(outer[2] - outer[1]))
        length = 0.5 * (np.linalg.norm(outer[1] - outer[0]) + np.linalg.norm(outer[2] - outer[3]))
        api.run("pset.edit_qto", f, qto=qto, properties={"Height": float(height), "Length": float(length),
                                                           "GrossSideArea": _quad_area(outer)})
        self._pset(el, "wall", {"segment": seg, "wall": w}, temps)
        return el

    def _stable_ids(self):
        """Link psets to their templates, then give every rooted entity a GlobalId derived from
        its role (elements) or its creation rank (relationships, property sets)."""
        f = self.f
        for (set_name, on), psets in self._by_template.items():
            if psets:
                role = f"bytemplate/{on}" if set_name == self.opts.pset_name else f"bytemplate/uncertainty/{on}"
                f.create_entity("IfcRelDefinesByTemplate", GlobalId=self.guid(role),
                                RelatedPropertySets=psets, RelatingTemplate=self._temps[(set_name, on)])
        fixed = set()
        for el in f.by_type("IfcProduct") + f.by_type("IfcProject"):
            role = f"{el.is_a()}/{el.Name}"
            el.GlobalId = self.guid(role)
            fixed.add(el.id())
        fixed |= {t.id() for t in f.by_type("IfcPropertyTemplateDefinition")}
        fixed |= {t.id() for t in f.by_type("IfcProjectLibrary")}
        for k, ent in enumerate(sorted((e for e in f.by_type("IfcRoot") if e.id() not in fixed), key=lambda e: e.id())):
            ent.GlobalId = self.guid(f"{ent.is_a()}/{k}")


def write_ifc(report: Report, path: str | Path, opts: ExportOptions | None = None) -> Path:
    """Write the IFC4 model of the typed ``report`` to ``path``."""
    opts = opts or ExportOptions()
    f = _Writer(report, opts).build()
    _fix_header(f)
    f.header.file_name.name = Path(path).name
    path = Path(path)
    f.write(str(path))
    return path
