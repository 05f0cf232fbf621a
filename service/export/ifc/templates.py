"""Property-set templates (IFC) and the IDS that checks an export, both generated from
:data:`service.export.ifc.pset.PROPS`.

``ifc_templates/`` holds the committed files for the default set name; ``hbim-symmetry
templates --pset-name NAME --out DIR`` writes them for another name. The writer reads the
committed template file when the name is the default and builds the same templates in
memory otherwise, so every export carries templates and IDS with its own set name.
"""

from __future__ import annotations

import uuid
from pathlib import Path

import ifcopenshell
import ifcopenshell.guid

from service.export.ifc.pset import (
    AXIS_OBJECT_TYPE,
    DEFAULT_PSET_NAME,
    ENTITY,
    TEMPLATE_DIR,
    VARIANTS,
    check_pset_name,
    props,
    sigma_props,
    uncertainty_name,
)
from service.export.ifc.revit import write_revit_files

_NS = uuid.UUID("6f1c2f55-9a43-4b0e-9c31-4a6e1f6d8b20")
# the model view the exports' content is (spec 16): no parametric geometry, tessellated and
# swept bodies, typed properties and quantities
VIEW_DEFINITION = "ReferenceView_V1.2"


def stable_guid(key: str) -> str:
    """A compressed IFC GlobalId that depends only on ``key``."""
    return ifcopenshell.guid.compress(uuid.uuid5(_NS, key).hex)


def _set_templates(f, name: str, prop_list, description: str) -> dict[str, object]:
    """One IfcPropertySetTemplate per variant (building, axis, wall) named ``name``."""
    out = {}
    for on in VARIANTS:
        children = []
        for p in prop_list(on):
            children.append(
                f.create_entity(
                    "IfcSimplePropertyTemplate",
                    GlobalId=stable_guid(f"template/{name}/{on}/{p.name}"),
                    Name=p.name,
                    Description=p.description,
                    TemplateType="P_SINGLEVALUE",
                    PrimaryMeasureType=p.measure,
                    AccessState="READWRITE",
                )
            )
        out[on] = f.create_entity(
            "IfcPropertySetTemplate",
            GlobalId=stable_guid(f"template/{name}/{on}"),
            Name=name,
            Description=description.format(on=on),
            TemplateType="PSET_OCCURRENCEDRIVEN",
            ApplicableEntity=ENTITY[on],
            HasPropertyTemplates=children,
        )
    return out


def add_templates(f, pset_name: str) -> dict[tuple[str, str], object]:
    """Create the six IfcPropertySetTemplate (the set and its Uncertainty set, each for the
    building, the axes and the walls) in file ``f``; returns them by (set name, variant).
    GlobalIds depend only on the set name and variant."""
    main = _set_templates(f, pset_name, props, "HBIM symmetry parameters ({on}), spec section 16")
    unc_name = uncertainty_name(pset_name)
    unc = _set_templates(
        f,
        unc_name,
        sigma_props,
        "Standard uncertainties (one sigma, same units) of the HBIM symmetry parameters ({on}), spec section 19",
    )
    return {**{(pset_name, on): t for on, t in main.items()}, **{(unc_name, on): t for on, t in unc.items()}}


def build_template_file(pset_name: str = DEFAULT_PSET_NAME):
    """An IFC4 file holding only the templates, declared by an IfcProjectLibrary."""
    check_pset_name(pset_name)
    f = ifcopenshell.file(schema="IFC4")
    f.header.file_name.name = f"{pset_name}.ifc"
    f.header.file_description.description = (f"ViewDefinition [{VIEW_DEFINITION}]",)
    lib = f.create_entity(
        "IfcProjectLibrary", GlobalId=stable_guid(f"library/{pset_name}"), Name=f"{pset_name} templates"
    )
    temps = add_templates(f, pset_name)
    f.create_entity(
        "IfcRelDeclares",
        GlobalId=stable_guid(f"library/{pset_name}/declares"),
        RelatingContext=lib,
        RelatedDefinitions=list(temps.values()),
    )
    return f


def load_templates(pset_name: str = DEFAULT_PSET_NAME):
    """The template file for ``pset_name``: the committed one for the default name."""
    path = TEMPLATE_DIR / f"{pset_name}.ifc"
    if pset_name == DEFAULT_PSET_NAME and path.exists():
        return ifcopenshell.open(str(path))
    return build_template_file(pset_name)


def templates_by_variant(f, pset_name: str) -> dict[tuple[str, str], object]:
    """The templates of ``pset_name`` and of its Uncertainty set, by (set name, variant)."""
    names = (pset_name, uncertainty_name(pset_name))
    found = {}
    for t in f.by_type("IfcPropertySetTemplate"):
        for on in VARIANTS:
            if t.Name in names and t.ApplicableEntity == ENTITY[on]:
                found[(t.Name, on)] = t
    missing = {(n, on) for n in names for on in VARIANTS} - set(found)
    if missing:
        raise ValueError(f"template file lacks the template(s) {sorted(missing)}")
    return found


def build_ids(pset_name: str = DEFAULT_PSET_NAME):
    """IDS 1.0: every property of the set, with its data type, on its entity."""
    from ifctester import ids  # here: 0.1 s (xmlschema) that writing a model does not need

    check_pset_name(pset_name)
    doc = ids.Ids(
        title=f"{pset_name}: HBIM symmetry parameters",
        version="1.0",
        description="Checks an hbim-symmetry IFC4 export: spec section 16 of the HBIM symmetry contract.",
        purpose="Each property of the set exists on its entity with its IFC measure type; optional ones "
        "(null in the report) may be absent but then have the right type when present.",
    )
    for on in VARIANTS:
        doc.specifications.append(_ids_spec(ids, f"{pset_name} on {ENTITY[on]}", on, pset_name, props(on), 1))
    unc = uncertainty_name(pset_name)
    for on in VARIANTS:
        # an export analysed with uncertainty "off" has no Uncertainty set: the specification
        # applies to the elements that have one (identified by a sigma every element carries)
        anchor = next(p for p in sigma_props(on) if not p.optional)
        spec = _ids_spec(ids, f"{unc} on {ENTITY[on]}", on, unc, sigma_props(on), 0)
        spec.applicability.append(ids.Property(propertySet=unc, baseName=anchor.name))
        doc.specifications.append(spec)
    return doc


def _ids_spec(ids, title: str, on: str, set_name: str, prop_list, min_occurs: int):
    """IDS specification: every property of ``prop_list`` on the variant's entity, typed."""
    spec = ids.Specification(
        name=title + (" (segment axes)" if on == "axis" else ""),
        minOccurs=min_occurs,
        maxOccurs="unbounded",
        ifcVersion=["IFC4"],
    )
    spec.applicability.append(ids.Entity(name=ENTITY[on].upper()))
    if on == "axis":
        spec.applicability.append(ids.Attribute(name="ObjectType", value=AXIS_OBJECT_TYPE))
    for p in prop_list:
        spec.requirements.append(
            ids.Property(
                propertySet=set_name,
                baseName=p.name,
                dataType=p.measure.upper(),
                cardinality="optional" if p.optional else "required",
            )
        )
    return spec


def write_templates(out_dir: str | Path, pset_name: str = DEFAULT_PSET_NAME) -> tuple[Path, ...]:
    """Write ``NAME.ifc`` (templates), ``NAME.ids`` and the Revit shared parameter file and
    import mapping table (:mod:`service.export.ifc.revit`) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ifc_path = out / f"{pset_name}.ifc"
    f = build_template_file(pset_name)
    fix_header(f)
    f.write(str(ifc_path))
    ids_path = out / f"{pset_name}.ids"
    build_ids(pset_name).to_xml(str(ids_path))
    return (ifc_path, ids_path, *write_revit_files(out, pset_name))


def fix_header(f) -> None:
    """A fixed header timestamp and tool name, so that regenerated files are identical."""
    f.header.file_name.time_stamp = "2026-01-01T00:00:00"
    f.header.file_name.preprocessor_version = "hbim-symmetry"
    f.header.file_name.originating_system = "hbim-symmetry"
    f.header.file_name.author = ("",)
    f.header.file_name.organization = ("",)
    f.header.file_name.authorization = ""
