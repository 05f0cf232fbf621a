"""The IDS written beside every model (NAME.ids): the buildingSMART IDS of the property set."""

from __future__ import annotations

import shutil
from pathlib import Path

from service.export.ifc.pset import DEFAULT_PSET_NAME, TEMPLATE_DIR


def write_ids(pset_name: str, path: Path) -> Path:
    """The IDS of the set: the committed one for the default name (the table's own, checked
    current by test_export; 0.4 s of ifctester saved), else built from the table."""
    committed = TEMPLATE_DIR / f"{pset_name}.ids"
    if pset_name == DEFAULT_PSET_NAME and committed.is_file():
        shutil.copyfile(committed, path)
    else:
        from service.export.ifc.templates import build_ids  # ifctester: only for another set's name

        build_ids(pset_name).to_xml(str(path))
    return path
