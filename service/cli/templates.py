"""``hbim-symmetry templates``: the property-set templates (IFC), the IDS, the Revit shared
parameter file and the IFC import mapping table for a set name."""

from __future__ import annotations

from service.cli.options import add_cli_options, cli_values
from service.params import PARAMETER


def run(args) -> int:
    from service.export.ifc.templates import write_templates  # heavy (ifcopenshell, ifctester)

    name = PARAMETER["pset_name"].check(cli_values(args).get("pset_name", PARAMETER["pset_name"].default))
    for path in write_templates(args.out, name):
        print(path)
    return 0


def add(sub) -> None:
    t = sub.add_parser("templates", help="write the property-set templates (IFC) and the IDS for a set name")
    add_cli_options(t, only=("pset_name",))
    t.add_argument("--out", default="ifc_templates")
    t.set_defaults(func=run)
