"""model.ifc (spec 16) and what travels with it: the property sets' table, their templates and
IDS, the Revit files, the walls' solids."""
