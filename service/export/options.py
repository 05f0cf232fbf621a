"""The exporters' options: the export half of the parameter table (the analysis's half is
:data:`analysis.params.ANALYSIS_PARAMETERS`), and :class:`ExportOptions`, generated from it
like ``AnalysisParams``. Every exporter takes an ``ExportOptions``; the job's parameters
(:mod:`service.params`) join both halves.

``pset_name`` is ASCII letters, digits, ``_`` and ``-`` (so ``Pset_Façade`` is refused by the
CLI and the API alike): the name becomes a file name (``NAME.ids``), the prefix of Revit
shared parameters and an IFC label that tools compare byte for byte, and STEP files carry
anything else as escapes that some importers mangle.
"""

from __future__ import annotations

import functools
from datetime import datetime, timezone

from analysis.errors import ParameterError
from analysis.params import Param
from analysis.params.param import table_class
from service.export import colours
from service.export.georef import canonical_crs, projected_crs

DEFAULT_PSET_NAME = "Pset_HBIMSymmetry"
# a label, a file name and a Revit parameter prefix: see the module's docstring
PSET_NAME_PATTERN = r"[A-Za-z0-9_-]{1,64}"
SENSOR_MAX = 64  # an IFC label on the building; longer is a mistake
# ISO 8601 as datetime.fromisoformat reads it: a date, optionally a time and a zone
SURVEY_DATE_PATTERN = (
    r"[0-9]{4}-[0-9]{2}-[0-9]{2}([T ][0-9]{2}:[0-9]{2}(:[0-9]{2}(\.[0-9]{1,6})?)?"
    r"(Z|[+-][0-9]{2}:[0-9]{2})?)?"
)
# where the README's generated table sits
# CRS checks remembered (PROJ's lookup takes milliseconds; a server sees few distinct codes)
CRS_CACHE = 256


@functools.lru_cache(maxsize=CRS_CACHE)
def _projected(code: str) -> str:
    projected_crs(code)  # ParameterError (a ValueError's words below) when PROJ does not know it
    return code


def _known_crs(text: str, _earlier) -> str:
    """'EPSG:NNNN' of a projected CRS in metres that PROJ knows (cached: the API checks every
    upload's params)."""
    try:
        return _projected(canonical_crs(text))
    except ParameterError as exc:
        raise ValueError(f"is not usable: {exc.message.rstrip('.')}") from None


def _printable(text: str, _earlier) -> str:
    if not text.isprintable():
        raise ValueError("must be printable (no control characters)")
    return text


def survey_epoch_s(text: str) -> float:
    """Epoch seconds of an ISO 8601 date or date and time (no zone: UTC); ValueError otherwise."""
    when = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return (when if when.tzinfo else when.replace(tzinfo=timezone.utc)).timestamp()


def _survey_date(text: str, _earlier) -> str:
    try:
        survey_epoch_s(text)
    except ValueError:
        raise ValueError("is not a calendar date (or date and time)") from None
    return text


EXPORT_PARAMETERS: tuple[Param, ...] = (
    Param(
        "crs",
        "text",
        None,
        "CRS of the cloud's coordinates for the IFC's georeferencing (IfcMapConversion); "
        "default: the one the input file names",
        pattern=r"(EPSG:|epsg:)?[0-9]{1,6}",
        nullable=True,
        rule="'EPSG:NNNN' (or NNNN) of a projected CRS in metres",
        none_means="the input file's",
        more=_known_crs,
        group="export",
    ),
    Param(
        "pset_name",
        "text",
        DEFAULT_PSET_NAME,
        "name of the IFC property set (e.g. HBIM_Symmetry: buildingSMART reserves 'Pset_')",
        pattern=PSET_NAME_PATTERN,
        rule="1-64 ASCII letters, digits, '_' or '-'",
        group="export",
    ),
    Param(
        "wall_thickness",
        "number",
        0.5,
        "nominal inward thickness of the IFC wall solids (a scan sees the outside only)",
        unit="m",
        low=0.01,
        high=10,
        group="export",
    ),
    Param(
        "sensor",
        "text",
        None,
        "sensor label for the IFC (TLS, ALS, ...)",
        max_length=SENSOR_MAX,
        pattern=".{1,%d}" % SENSOR_MAX,
        rule=f"1-{SENSOR_MAX} printable characters",
        nullable=True,
        none_means="none",
        more=_printable,
        group="export",
    ),
    Param(
        "colour_parameter",
        "choice",
        colours.DEFAULT_PARAMETER,
        "wall quantity (a length) the walls' colours show in the IFC (with its legend), the USD and the viewer page",
        choices=colours.LENGTH_PARAMETERS,
        group="export",
    ),
    Param(
        "survey_date",
        "text",
        None,
        "when the cloud was scanned: the epoch's date in the tower's history and on the datasheet",
        pattern=SURVEY_DATE_PATTERN,
        rule="an ISO 8601 date (2026-05-14) or date and time (2026-05-14T10:30Z; no zone: UTC)",
        nullable=True,
        none_means="the submission time",
        more=_survey_date,
        group="export",
    ),
    Param(
        "datasheet_pdf",
        "choice",
        "on",
        "print datasheet.html to datasheet.pdf with the machine's headless Chromium (skipped when there is none)",
        choices=("on", "off"),
        group="export",
    ),
)


# The exporters' options, one field per row of EXPORT_PARAMETERS (constructing one validates).
ExportOptions = table_class(
    "ExportOptions",
    EXPORT_PARAMETERS,
    __name__,
    "Options of the IFC, IDS, USD and viewer exports; fields, defaults and ranges: EXPORT_PARAMETERS. crs None: the "
    "one the input file names.",
)


def check_pset_name(name: str) -> str:
    """A property set name by the pset_name row's rule (InvalidParameter otherwise)."""
    return _PSET_NAME.check(name)


_PSET_NAME = next(p for p in EXPORT_PARAMETERS if p.name == "pset_name")
