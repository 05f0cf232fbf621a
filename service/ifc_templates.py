"""Property-set templates (IFC) and the IDS that checks an export, both generated from
:data:`service.pset.PROPS`.

``ifc_templates/`` holds the committed files for the default set name; ``hbim-symmetry
templates --pset-name NAME --out DIR`` writes them for another name. The writer reads the
committed template file when the name is the default and builds the same templates in
memory otherwise, so every export carries templates and IDS with its own set name.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from service.pset import AXIS_OBJECT_TYPE, DEFAULT_PSET_NAME, ENTITY, PROPS, check_pset_name, props

TEMPLATE_DIR = Path(__file__).resolve().parents[1] / "ifc_templates"
_NS = uuid.UUID("6f1c2f55-9a43-4b0e-9c31-4a6e1f6d8b20")
VARIANTS = ("building", "axis", "wall")


def stable_guid(key: str) -> str:
    """A compressed IFC GlobalId that depends only on ``key``."""
    import ifcopenshell.guid

    return ifcopenshell.guid.compress(uuid.uuid5(_NS, key).hex)


def add_templates(f, pset_name: str) -> dict[str, object]:
    """Create the three IfcPropertySetTemplate (building, axis, wall) in file ``f``; returns
    them by variant. GlobalIds depend only on the set name and variant."""
    out = {}
    for on in VARIANTS:
        children = []
        for p in props(on):
            children.append(f.create_entity(
                "IfcSimplePropertyTemplate", GlobalId=stable_guid(f"template/{pset_name}/{on}/{p.name}"),
                Name=p.name, Description=p.description, TemplateType="P_SINGLEVALUE",
                PrimaryMeasureType=p.measure, AccessState="READWRITE",
            ))
        out[on] = f.create_entity(
            "IfcPropertySetTemplate", GlobalId=stable_guid(f"template/{pset_name}/{on}"), Name=pset_name,
            Description=f"HBIM symmetry parameters ({on}), spec section 16", TemplateType="PSET_OCCURRENCEDRIVEN",
            ApplicableEntity=ENTITY[on], HasPropertyTemplates=children,
        )
    return out


def build_template_file(pset_name: str = DEFAULT_PSET_NAME):
    """An IFC4 file holding only the templates, declared by an IfcProjectLibrary."""
    import ifcopenshell

    check_pset_name(pset_name)
    f = ifcopenshell.file(schema="IFC4")
    f.header.file_name.name = f"{pset_name}.ifc"
    f.header.file_description.description = ("ViewDefinition [DesignTransferView_V1.0]",)
    lib = f.create_entity("IfcProjectLibrary", GlobalId=stable_guid(f"library/{pset_name}"), Name=f"{pset_name} templates")
    temps = add_templates(f, pset_name)
    f.create_entity("IfcRelDeclares", GlobalId=stable_guid(f"library/{pset_name}/declares"),
                    RelatingContext=lib, RelatedDefinitions=list(temps.values()))
    return f


def load_templates(pset_name: str = DEFAULT_PSET_NAME):
    """The template file for ``pset_name``: the committed one for the default name."""
    import ifcopenshell

    path = TEMPLATE_DIR / f"{pset_name}.ifc"
    if pset_name == DEFAULT_PSET_NAME and path.exists():
        return ifcopenshell.open(str(path))
    return build_template_file(pset_name)


def templates_by_variant(f, pset_name: str) -> dict[str, object]:
    found = {}
    for t in f.by_type("IfcPropertySetTemplate"):
        if t.Name != pset_name:
            continue
        for on in VARIANTS:
            if t.ApplicableEntity == ENTITY[on]:
                found[on] = t
    missing = set(VARIANTS) - set(found)
    if missing:
        raise ValueError(f"template file lacks the {', '.join(sorted(missing))} template(s) of {pset_name}")
    return found


def build_ids(pset_name: str = DEFAULT_PSET_NAME):
    """IDS 1.0: every property of the set, with its data type, on its entity."""
    from ifctester import ids

    check_pset_name(pset_name)
    doc = ids.Ids(title=f"{pset_name}: HBIM symmetry parameters", version="1.0",
                  description="Checks an hbim-symmetry IFC4 export: spec section 16 of the HBIM symmetry contract.",
                  purpose="Each property of the set exists on its entity with its IFC measure type; optional ones "
                          "(null in the report) may be absent but then have the right type when present.")
    for on in VARIANTS:
        spec = ids.Specification(name=f"{pset_name} on {ENTITY[on]}" + (" (segment axes)" if on == "axis" else ""),
                                 minOccurs=1, maxOccurs="unbounded", ifcVersion=["IFC4"])
        spec.applicability.append(ids.Entity(name=ENTITY[on].upper()))
        if on == "axis":
            spec.applicability.append(ids.Attribute(name="ObjectType", value=AXIS_OBJECT_TYPE))
        for p in props(on):
            spec.requirements.append(ids.Property(
                propertySet=pset_name, baseName=p.name, dataType=p.measure.upper(),
                cardinality="optional" if p.optional else "required",
            ))
        doc.specifications.append(spec)
    return doc


def write_templates(out_dir: str | Path, pset_name: str = DEFAULT_PSET_NAME) -> tuple[Path, Path]:
    """Write ``NAME.ifc`` (templates) and ``NAME.ids`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ifc_path = out / f"{pset_name}.ifc"
    f = build_template_file(pset_name)
    _fix_header(f)
    f.write(str(ifc_path))
    ids_path = out / f"{pset_name}.ids"
    build_ids(pset_name).to_xml(str(ids_path))
    return ifc_path, ids_path


def _fix_header(f) -> None:
    """A fixed header timestamp and tool name, so that regenerated files are identical."""
    f.header.file_name.time_stamp = "2026-01-01T00:00:00"
    f.header.file_name.preprocessor_version = "hbim-symmetry"
    f.header.file_name.originating_system = "hbim-symmetry"
    f.header.file_name.author = ("",)
    f.header.file_name.organization = ("",)
    f.header.file_name.authorization = ""


def markdown_table() -> str:
    """The README table of the properties."""
    rows = ["| on | property | measure | optional | meaning |", "| --- | --- | --- | --- | --- |"]
    for p in PROPS:
        rows.append(f"| {ENTITY[p.on]} | {p.name} | {p.measure} | {'yes' if p.optional else ''} | {p.description} |")
    return "\n".join(rows)
