"""Revit aids for the property sets: a shared parameter file and an IFC-import
mapping table, generated from :data:`service.export.ifc.pset.PROPS` like the templates and the IDS.

Revit's IFC importer stores each IFC property in an instance parameter named
``<Property>(<Set>)``, e.g. ``NormalDeviation(Pset_HBIMSymmetry)``, and uses a parameter of that
name when the element already has one. Loading the shared parameter file and binding its
parameters (to Walls, Generic Models and Project Information) before linking or opening the
IFC therefore gives typed parameters (Length, Angle, Number, Integer, Text) with GUIDs that
are the same in every project, so schedules, filters and tags written once keep working.

Shared parameter file format (Revit's): tab-separated lines; ``#`` comments; a ``*META``
header and ``META 2 1``; ``*GROUP`` header and one ``GROUP id name`` per group; ``*PARAM``
header and one ``PARAM guid name datatype datacategory group visible description
usermodifiable hidewhennovalue`` per parameter. One group per property set, one parameter per
distinct property name of the set; each GUID is a name-based UUID (RFC 4122 version 5) of
``<Set>.<Property>``, so it depends on the names only.
"""

from __future__ import annotations

import uuid
from pathlib import Path

from service.export.ifc.pset import (
    DEFAULT_PSET_NAME,
    ENTITY,
    VARIANTS,
    check_pset_name,
    props,
    sigma_props,
    uncertainty_name,
)

# fixed namespace of the parameters' name-based GUIDs: changing it would change every GUID
REVIT_NAMESPACE = uuid.UUID("3c0f5a4e-2b7d-4f61-9a58-0d4c3e2b9f17")
# IFC measure -> Revit shared-parameter data type
REVIT_TYPE = {
    "IfcLengthMeasure": "LENGTH",
    "IfcPositiveLengthMeasure": "LENGTH",
    "IfcPlaneAngleMeasure": "ANGLE",
    "IfcRatioMeasure": "NUMBER",
    "IfcNormalisedRatioMeasure": "NUMBER",
    "IfcCountMeasure": "INTEGER",
    "IfcInteger": "INTEGER",
    "IfcLabel": "TEXT",
    "IfcIdentifier": "TEXT",
    "IfcText": "TEXT",
}
# the Revit categories an IFC import files each entity under
REVIT_CATEGORY = {"IfcBuilding": "Project Information", "IfcBuildingElementProxy": "Generic Models", "IfcWall": "Walls"}
HEADER = ("# This is a Revit shared parameter file.", "# Do not edit manually.")
PARAM_COLUMNS = (
    "GUID",
    "NAME",
    "DATATYPE",
    "DATACATEGORY",
    "GROUP",
    "VISIBLE",
    "DESCRIPTION",
    "USERMODIFIABLE",
    "HIDEWHENNOVALUE",
)


def parameter_name(set_name: str, prop_name: str) -> str:
    """The name Revit's IFC importer gives the parameter of a property."""
    return f"{prop_name}({set_name})"


def parameter_guid(set_name: str, prop_name: str) -> str:
    return str(uuid.uuid5(REVIT_NAMESPACE, f"{set_name}.{prop_name}"))


def _clean(text: str) -> str:
    """One line of ASCII (the file is tab-separated; Revit reads it as ANSI or Unicode)."""
    return " ".join(text.replace("\t", " ").split()).encode("ascii", "replace").decode()


def parameters(pset_name: str = DEFAULT_PSET_NAME) -> list[dict]:
    """One row per (set, property name): set, property, measure, Revit name/type/GUID and the
    entities (and Revit categories) it is on. Raises ValueError when a name has two measures."""
    rows: dict[tuple[str, str], dict] = {}
    for set_name, prop_list in ((pset_name, props), (uncertainty_name(pset_name), sigma_props)):
        for on in VARIANTS:
            for p in prop_list(on):
                row = rows.setdefault(
                    (set_name, p.name),
                    {
                        "set": set_name,
                        "property": p.name,
                        "measure": p.measure,
                        "entities": [],
                        "revit_name": parameter_name(set_name, p.name),
                        "revit_type": REVIT_TYPE[p.measure],
                        "guid": parameter_guid(set_name, p.name),
                        "description": _clean(p.description),
                    },
                )
                if REVIT_TYPE[row["measure"]] != REVIT_TYPE[p.measure]:
                    raise ValueError(f"{set_name}.{p.name} has two measures: {row['measure']} and {p.measure}")
                row["entities"].append(ENTITY[on])
    return list(rows.values())


def shared_parameter_text(pset_name: str = DEFAULT_PSET_NAME) -> str:
    """The Revit shared parameter file for the set and its Uncertainty set."""
    check_pset_name(pset_name)
    rows = parameters(pset_name)
    groups = {name: k + 1 for k, name in enumerate(dict.fromkeys(r["set"] for r in rows))}
    lines = [*HEADER, "*META\tVERSION\tMINVERSION", "META\t2\t1", "*GROUP\tID\tNAME"]
    lines += [f"GROUP\t{gid}\t{name}" for name, gid in groups.items()]
    lines.append("*PARAM\t" + "\t".join(PARAM_COLUMNS))
    for r in rows:
        lines.append(
            "\t".join(
                [
                    "PARAM",
                    r["guid"],
                    r["revit_name"],
                    r["revit_type"],
                    "",
                    str(groups[r["set"]]),
                    "1",
                    r["description"],
                    "1",
                    "0",
                ]
            )
        )
    return "\n".join(lines) + "\n"


def mapping_text(pset_name: str = DEFAULT_PSET_NAME) -> str:
    """Tab-separated table: which IFC property lands in which Revit parameter, of what type,
    on which Revit category, for an IFC import (and for ArchiCAD's or Bonsai's users, the
    IFC side alone)."""
    check_pset_name(pset_name)
    head = "ifc_entity\tproperty_set\tproperty\tifc_measure\trevit_category\trevit_parameter\trevit_type\trevit_guid"
    out = [head]
    for r in parameters(pset_name):
        for entity in r["entities"]:
            out.append(
                "\t".join(
                    [
                        entity,
                        r["set"],
                        r["property"],
                        r["measure"],
                        REVIT_CATEGORY[entity],
                        r["revit_name"],
                        r["revit_type"],
                        r["guid"],
                    ]
                )
            )
    return "\n".join(out) + "\n"


def write_revit_files(out_dir: str | Path, pset_name: str = DEFAULT_PSET_NAME) -> tuple[Path, Path]:
    """Write ``NAME.revit-shared-parameters.txt`` and ``NAME.revit-import-mapping.tsv``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shared = out / f"{pset_name}.revit-shared-parameters.txt"
    shared.write_text(shared_parameter_text(pset_name), encoding="ascii", newline="\r\n")
    table = out / f"{pset_name}.revit-import-mapping.tsv"
    table.write_text(mapping_text(pset_name), encoding="ascii")
    return shared, table
