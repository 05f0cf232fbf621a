"""IFC4 export of an analysis (spec section 16), Reference View.

Project (metre, degree), site, one building (the tower), one storey per segment (Elevation =
its height above the tower's base); one IfcWall per wall panel whose Body is a closed mitred
solid (:mod:`service.export.ifc.solids`: the walls of a segment form a ring, sharing their end
faces, no volume counted twice); one IfcBuildingElementProxy per segment axis (a thin rod as
Body, the axis line as Axis); Pset_WallCommon, Qto_WallBaseQuantities (Height, Length, Width,
GrossSideArea, GrossVolume, NetVolume) and the HBIM property set on the building, the axes
and the walls, typed through the set's templates (carried in an IfcProjectLibrary).

Placement (:mod:`service.export.georef`): the model's origin is the tower's base point, its axes the
grid's; IfcMapConversion + IfcProjectedCRS (datum, map unit) when the CRS is known (option or
input file), IfcSite latitude/longitude, TrueNorth from the meridian convergence, and the
origin's input coordinates as LocalOriginX/Y/Z always.

Presentation: each wall's surface style comes from the colour map of :mod:`service.export.colours`
(the legend on the building), axes in one contrasting colour, imputed walls translucent;
layers HBIM-Walls and HBIM-Axes; the material "Masonry (scanned outer surface)".

Identity: every GlobalId derives from ``report.tower_id`` and the entity's role (element
name, owner and set name), so a re-analysis of the same tower keeps them and a linked model
can be updated; the file is byte-for-byte reproducible.
"""

from __future__ import annotations

from pathlib import Path

import ifcopenshell
import ifcopenshell.api
import numpy as np

from analysis.results import Report
from service.export import colours
from service.export.georef import LocalFrame, dms, local_frame
from service.export.ifc.pset import AXIS_OBJECT_TYPE, sigma_values, uncertainty_name, values
from service.export.ifc.solids import FACES, quad_area, segment_solids, volume
from service.export.ifc.templates import VIEW_DEFINITION, fix_header, load_templates, stable_guid, templates_by_variant
from service.export.options import ExportOptions

AXIS_RADIUS_M = 0.05
WALL_MATERIAL = "Masonry (scanned outer surface)"
WALL_LAYER, AXIS_LAYER = "HBIM-Walls", "HBIM-Axes"
# the axes' colour: a yellow that stands apart from the walls' blue-grey-red map for every
# common colour-vision deficiency
AXIS_COLOUR = (0.95, 0.75, 0.10)
# an imputed wall (spec 20: no plane fitted from data) is drawn this translucent
IMPUTED_TRANSPARENCY = 1.0 - colours.IMPUTED_OPACITY  # an imputed wall's surface style (spec 20)


class _Writer:
    def __init__(self, report: Report, opts: ExportOptions):
        self.api = ifcopenshell.api
        self.report = report
        self.opts = opts
        self.frame: LocalFrame = local_frame(report, opts.crs)
        self.key = f"tower/{report.tower_id}"
        self.legend = colours.legend(report, opts.colour_parameter)
        self.f = ifcopenshell.api.run("project.create_file", version="IFC4")
        self.f.header.file_description.description = (f"ViewDefinition [{VIEW_DEFINITION}]",)
        self.layers = {WALL_LAYER: [], AXIS_LAYER: []}
        self._explicit: set[int] = set()

    def guid(self, role: str) -> str:
        return stable_guid(f"{self.key}/{role}")

    # --- structure -------------------------------------------------------------------------
    def build(self):
        f, rep = self.f, self.report
        self._project()
        site, building = self._site_and_building()
        temps = self._templates()
        self._pset(
            building,
            "building",
            {
                "report": rep,
                "sensor": self.opts.sensor,
                "version": rep.software.get("version", ""),
                "origin": self.frame.origin,
                "colour": (self.opts.colour_parameter, *self.legend),
            },
            temps,
        )
        trans = {t.lower: t for t in rep.transitions}
        storeys, walls = [], []
        for seg in rep.segments:
            storey = self.api.run("root.create_entity", f, ifc_class="IfcBuildingStorey", name=f"Segment {seg.index}")
            elev = float(seg.z_bottom_m - self.frame.origin[2])
            storey.Elevation = elev
            storey.ObjectPlacement = self._placement(building.ObjectPlacement, [0.0, 0.0, elev])
            storeys.append(storey)
            solids = segment_solids(rep, seg, self.frame.origin, self.opts.wall_thickness)
            seg_walls = [self._wall(seg, w, solids[w.eta], storey, elev, temps) for w in seg.walls]
            walls += seg_walls
            contained = [self._axis(seg, storey, elev, trans.get(seg.index), temps), *seg_walls]
            self._rel(
                "IfcRelContainedInSpatialStructure",
                f"contains/{seg.index}",
                RelatingStructure=storey,
                RelatedElements=contained,
            )
        self._rel("IfcRelAggregates", "aggregates/building", RelatingObject=building, RelatedObjects=storeys)
        self._material(walls)
        for name, reps in self.layers.items():
            f.create_entity("IfcPresentationLayerAssignment", Name=name, AssignedItems=reps)
        self._stable_ids()
        return f

    def _project(self):
        api, f = self.api, self.f
        self.project = api.run("root.create_entity", f, ifc_class="IfcProject", name="HBIM symmetry analysis")
        # Units explicitly: assign_unit() with no arguments would give millimetres.
        self.metre = api.run("unit.add_si_unit", f, unit_type="LENGTHUNIT")
        area = api.run("unit.add_si_unit", f, unit_type="AREAUNIT")
        vol = api.run("unit.add_si_unit", f, unit_type="VOLUMEUNIT")
        degree = api.run("unit.add_conversion_based_unit", f, name="degree")
        # (the api's assign_unit keeps them in a set: the order would vary between runs)
        self.project.UnitsInContext = f.create_entity("IfcUnitAssignment", Units=[self.metre, area, vol, degree])
        model = api.run("context.add_context", f, context_type="Model")
        views = {
            name: api.run(
                "context.add_context", f, context_type="Model", context_identifier=name, target_view=view, parent=model
            )
            for name, view in (("Body", "MODEL_VIEW"), ("Axis", "GRAPH_VIEW"))
        }
        self.body, self.axis_ctx = views["Body"], views["Axis"]
        model.TrueNorth = f.createIfcDirection(self.frame.true_north)
        self.model_ctx = model
        if self.frame.georef is not None:
            self._georeference()

    def _site_and_building(self):
        api, f = self.api, self.f
        site = api.run("root.create_entity", f, ifc_class="IfcSite", name="Site")
        building = api.run("root.create_entity", f, ifc_class="IfcBuilding", name="Tower")
        building.Description = f"tower_id {self.report.tower_id}"
        g = self.frame.georef
        if g is not None:
            site.RefLatitude, site.RefLongitude = dms(g.lat_deg), dms(g.lon_deg)
            site.RefElevation = float(self.frame.origin[2])
        # Relationships are created directly (not through the api's assign_* helpers, which
        # re-derive placements in an order that varies between runs): the file stays identical.
        self._rel("IfcRelAggregates", "aggregates/project", RelatingObject=self.project, RelatedObjects=[site])
        self._rel("IfcRelAggregates", "aggregates/site", RelatingObject=site, RelatedObjects=[building])
        site.ObjectPlacement = self._placement(None, [0.0, 0.0, 0.0])
        building.ObjectPlacement = self._placement(site.ObjectPlacement, [0.0, 0.0, 0.0])
        self.building = building
        return site, building

    def _placement(self, rel, loc):
        f = self.f
        return f.create_entity(
            "IfcLocalPlacement",
            PlacementRelTo=rel,
            RelativePlacement=f.create_entity("IfcAxis2Placement3D", Location=f.createIfcCartesianPoint(loc)),
        )

    def _georeference(self):
        """IfcProjectedCRS (name, datum, map unit) and IfcMapConversion of the origin; the model's
        axes are the grid's, so no rotation and scale 1 (spec 16)."""
        f, g, o = self.f, self.frame.georef, self.frame.origin
        crs = f.create_entity(
            "IfcProjectedCRS",
            Name=g.name,
            Description="CRS of the point cloud (F0)",
            GeodeticDatum=g.datum,
            VerticalDatum=g.vertical_datum,
            MapUnit=self.metre,
        )
        f.create_entity(
            "IfcMapConversion",
            SourceCRS=self.model_ctx,
            TargetCRS=crs,
            Eastings=float(o[0]),
            Northings=float(o[1]),
            OrthogonalHeight=float(o[2]),
            XAxisAbscissa=1.0,
            XAxisOrdinate=0.0,
            Scale=1.0,
        )

    def _templates(self):
        """Copy the set's templates into the export (IfcProjectLibrary) and return them."""
        f, name = self.f, self.opts.pset_name
        src = templates_by_variant(load_templates(name), name)
        temps = {on: f.add(t) for on, t in src.items()}
        lib = f.create_entity("IfcProjectLibrary", GlobalId=stable_guid(f"library/{name}"), Name=f"{name} templates")
        self._rel("IfcRelDeclares", "declares/library", RelatingContext=self.project, RelatedDefinitions=[lib])
        self._rel("IfcRelDeclares", "declares/templates", RelatingContext=lib, RelatedDefinitions=list(temps.values()))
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

    def _style(self, item, name: str, rgb, transparency: float = 0.0):
        f = self.f
        colour = f.create_entity("IfcColourRgb", Name=None, Red=rgb[0], Green=rgb[1], Blue=rgb[2])
        shading = f.create_entity("IfcSurfaceStyleShading", SurfaceColour=colour, Transparency=transparency)
        style = f.create_entity("IfcSurfaceStyle", Name=name, Side="BOTH", Styles=[shading])
        f.create_entity("IfcStyledItem", Item=item, Styles=[style])

    def _material(self, walls):
        f = self.f
        mat = f.create_entity(
            "IfcMaterial",
            Name=WALL_MATERIAL,
            Category="Masonry",
            Description="nominal: the scan measures the outer surface only",
        )
        self._rel("IfcRelAssociatesMaterial", "material/walls", RelatedObjects=walls, RelatingMaterial=mat)

    # --- elements ----------------------------------------------------------------------------
    def _axis(self, seg, storey, elev, transition, temps):
        api, f = self.api, self.f
        ax = seg.axis
        el = api.run(
            "root.create_entity",
            f,
            ifc_class="IfcBuildingElementProxy",
            name=f"Axis {seg.index}",
            predefined_type="USERDEFINED",
        )
        el.ObjectType = AXIS_OBJECT_TYPE
        el.Description = "Symmetry axis of the segment (planes method, spec section 5)"
        el.ObjectPlacement = self._placement(storey.ObjectPlacement, [0.0, 0.0, 0.0])
        b = self.frame.local(ax.bottom) - [0, 0, elev]
        t = self.frame.local(ax.top) - [0, 0, elev]
        d = t - b
        length = float(np.linalg.norm(d))
        z = d / length
        ref = np.cross([0.0, 1.0, 0.0], z)
        ref /= np.linalg.norm(ref)
        pos = f.create_entity(
            "IfcAxis2Placement3D",
            Location=f.createIfcCartesianPoint(b.tolist()),
            Axis=f.createIfcDirection(z.tolist()),
            RefDirection=f.createIfcDirection(ref.tolist()),
        )
        prof = f.create_entity("IfcCircleProfileDef", ProfileType="AREA", Radius=AXIS_RADIUS_M)
        solid = f.create_entity(
            "IfcExtrudedAreaSolid",
            SweptArea=prof,
            Position=pos,
            ExtrudedDirection=f.createIfcDirection((0.0, 0.0, 1.0)),
            Depth=length,
        )
        self._style(solid, "HBIM axis", AXIS_COLOUR)
        body = self._shape(self.body, "Body", "SweptSolid", solid)
        line = f.create_entity(
            "IfcPolyline", Points=[f.createIfcCartesianPoint(b.tolist()), f.createIfcCartesianPoint(t.tolist())]
        )
        axis = self._shape(self.axis_ctx, "Axis", "Curve3D", line)
        el.Representation = f.create_entity("IfcProductDefinitionShape", Representations=[axis, body])
        self.layers[AXIS_LAYER] += [axis, body]
        self._pset(el, "axis", {"segment": seg, "transition": transition}, temps)
        return el

    def _shape(self, context, identifier: str, kind: str, *items):
        """An IfcShapeRepresentation of ``items`` in ``context`` (Body, Axis)."""
        return self.f.create_entity(
            "IfcShapeRepresentation",
            ContextOfItems=context,
            RepresentationIdentifier=identifier,
            RepresentationType=kind,
            Items=list(items),
        )

    def _wall(self, seg, w, solid, storey, elev, temps):
        api, f = self.api, self.f
        el = api.run(
            "root.create_entity",
            f,
            ifc_class="IfcWall",
            name=f"Wall {seg.index}-{w.label}",
            predefined_type="NOTDEFINED",
        )
        el.Description = f"Wall panel eta={w.eta} of segment {seg.index}"
        el.ObjectPlacement = self._placement(storey.ObjectPlacement, [0.0, 0.0, 0.0])
        loc = solid - [0, 0, elev]
        pts = f.create_entity("IfcCartesianPointList3D", CoordList=[tuple(map(float, p)) for p in loc])
        faces = [f.create_entity("IfcIndexedPolygonalFace", CoordIndex=face) for face in FACES]
        mesh = f.create_entity("IfcPolygonalFaceSet", Coordinates=pts, Closed=True, Faces=faces)
        imputed = getattr(w, "status", "measured") == "imputed"
        self._style(
            mesh,
            f"HBIM {self.opts.colour_parameter} {w.label}",
            colours.srgb(colours.wall_t(w, self.opts.colour_parameter, self.legend)),
            IMPUTED_TRANSPARENCY if imputed else 0.0,
        )
        body = self._shape(self.body, "Body", "Tessellation", mesh)
        el.Representation = f.create_entity("IfcProductDefinitionShape", Representations=[body])
        self.layers[WALL_LAYER].append(body)
        common = api.run("pset.add_pset", f, product=el, name="Pset_WallCommon")
        api.run("pset.edit_pset", f, pset=common, properties={"IsExternal": True})
        qto = api.run("pset.add_qto", f, product=el, name="Qto_WallBaseQuantities")
        api.run("pset.edit_qto", f, qto=qto, properties=wall_quantities(solid, self.opts.wall_thickness))
        self._pset(el, "wall", {"segment": seg, "wall": w}, temps)
        return el

    def _stable_ids(self):
        """Link psets to their templates, then give every rooted entity a GlobalId derived from
        its role: products by class and name, property and quantity sets by their owner and
        set name; the few others by creation rank."""
        f = self.f
        for (set_name, on), psets in self._by_template.items():
            if psets:
                role = f"bytemplate/{on}" if set_name == self.opts.pset_name else f"bytemplate/uncertainty/{on}"
                self._rel(
                    "IfcRelDefinesByTemplate",
                    role,
                    RelatedPropertySets=psets,
                    RelatingTemplate=self._temps[(set_name, on)],
                )
        fixed = set()
        for el in f.by_type("IfcProduct") + f.by_type("IfcProject"):
            el.GlobalId = element_guid(self.report, el.is_a(), el.Name)
            fixed.add(el.id())
        for rel in f.by_type("IfcRelDefinesByProperties"):
            owner = rel.RelatedObjects[0]
            role = f"{owner.is_a()}/{owner.Name}/{rel.RelatingPropertyDefinition.Name}"
            rel.GlobalId, rel.RelatingPropertyDefinition.GlobalId = self.guid(f"rel/{role}"), self.guid(f"set/{role}")
            fixed |= {rel.id(), rel.RelatingPropertyDefinition.id()}
        fixed |= {t.id() for t in f.by_type("IfcPropertyTemplateDefinition")}
        fixed |= {t.id() for t in f.by_type("IfcProjectLibrary")}
        fixed |= self._explicit
        rest = sorted((e for e in f.by_type("IfcRoot") if e.id() not in fixed), key=lambda e: e.id())
        for k, ent in enumerate(rest):
            ent.GlobalId = self.guid(f"{ent.is_a()}/{k}")

    def _rel(self, ifc_class: str, role: str, **attributes):
        """A relationship with the GlobalId of its role."""
        rel = self.f.create_entity(ifc_class, GlobalId=self.guid(role), **attributes)
        self._explicit.add(rel.id())
        return rel


def element_guid(report: Report, ifc_class: str, name: str) -> str:
    """The GlobalId of the element ``ifc_class`` named ``name`` in the export of ``report``:
    from the tower's identity and the element's role only (spec 16), as the USD links it."""
    return stable_guid(f"tower/{report.tower_id}/{ifc_class}/{name}")


def wall_quantities(solid: np.ndarray, thickness_m: float) -> dict[str, float]:
    """Qto_WallBaseQuantities of a mitred wall solid (8, 3): Height and Length of the outer
    face (means of its opposite sides), Width the nominal thickness, GrossSideArea the outer
    face, GrossVolume = NetVolume the solid (no openings are modelled)."""
    outer = solid[:4]
    height = 0.5 * (np.linalg.norm(outer[3] - outer[0]) + np.linalg.norm(outer[2] - outer[1]))
    length = 0.5 * (np.linalg.norm(outer[1] - outer[0]) + np.linalg.norm(outer[2] - outer[3]))
    vol = volume(solid)
    return {
        "Height": float(height),
        "Length": float(length),
        "Width": float(thickness_m),
        "GrossSideArea": quad_area(outer),
        "GrossVolume": vol,
        "NetVolume": vol,
    }


def write_ifc(report: Report, path: str | Path, opts: ExportOptions | None = None) -> Path:
    """Write the IFC4 model of the typed ``report`` to ``path``."""
    opts = opts or ExportOptions()
    f = _Writer(report, opts).build()
    fix_header(f)
    f.header.file_name.name = Path(path).name
    path = Path(path)
    f.write(str(path))
    return path
