"""The exporters, one module per format, all taking the typed results
(:class:`analysis.results.Report`, :class:`analysis.compare.differences.Comparison`):

- :mod:`service.export.ifc.model` (model.ifc) with :mod:`service.export.ifc.solids` (the walls' solids);
- :mod:`service.export.usd` (scene.usda, scene.usdz);
- :mod:`service.export.viewer` (viewer.html: model.ifc in an offline web viewer);
- :mod:`service.export.pages.datasheet` (datasheet.html, its figures as SVG, datasheet.pdf) with its
  figures (:mod:`service.export.pages.figures`) and the printable page (:mod:`service.export.pages.page`);
- :mod:`service.export.colours`, the one colour map they all share.

:func:`export_all` writes every output of one analysis, as the CLI and the worker do. This
module imports no exporter at import time (ifcopenshell, pxr, matplotlib are heavy; the
parameter table reads the colour map from here and must stay light).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# the exports draw their points (the USD cloud, the datasheet's figures) from at most this many
# of the analysed cloud's, a seeded subsample: 1e6 x 24 B = 24 MB, and the figures cannot show more
EXPORT_POINTS = 1_000_000
EXPORT_SEED = 0


def export_points(prep) -> np.ndarray:
    """The points the exporters get from an :class:`analysis.prepare.preprocess.Prepared`: at most
    :data:`EXPORT_POINTS` of its (voxelized) points, in F0."""
    return prep.sample_f0(EXPORT_POINTS, EXPORT_SEED)


# What export_all imports: the exporters and their libraries (ifcopenshell 0.29 s, pxr 0.23 s,
# matplotlib 0.37 s here), which a service worker loads once before it forks its jobs.
EXPORTER_MODULES = (
    "service.export.ifc.ids",
    "service.export.ifc.model",
    "service.export.usd",
    "service.export.viewer",
    "service.export.pages.datasheet",
)


def warm_browser(opts):
    """A Chromium for the datasheet's PDF, started now so that its start overlaps the analysis
    (:mod:`service.export.pages.devtools`); None when the options print no PDF or there is none. The
    caller closes it."""
    from service.export.options import ExportOptions

    if opts is False or (opts or ExportOptions()).datasheet_pdf != "on":
        return None
    from service.export.pages.devtools import Browser

    return Browser.start()


def export_all(
    report, out_dir: str | Path, opts=None, *, points: np.ndarray | None = None, timings=None, browser=None
) -> dict[str, Path]:
    """Write report.json, model.ifc, NAME.ids, scene.usda, scene.usdz, viewer.html (the
    offline viewer page of model.ifc), datasheet.html with its figures (datasheet-*.svg) and
    datasheet.pdf (with ``datasheet_pdf`` on and a Chromium on the machine) into ``out_dir``.

    ``report`` is an :class:`analysis.results.Report`; ``opts`` a
    :class:`service.params.ExportOptions` (None: the defaults); ``points`` (M, 3) F0 feeds the
    USD cloud subsample and the datasheet's PCSE image (each caps its own sample);
    ``timings`` (:class:`analysis.pipeline.Timings`), when given, gets the stages
    ``export_imports`` (the exporters' libraries and what ran since the last stage, the
    exports' sample: 0.5-0.6 s at 10M points here), ``export`` (the model files) and ``datasheet`` (its page,
    figures and PDF); ``browser`` (from
    :func:`warm_browser`) prints the PDF, else a Chromium of its own."""
    from service.export.ifc.ids import write_ids
    from service.export.ifc.model import write_ifc
    from service.export.options import ExportOptions
    from service.export.pages.datasheet import start_datasheet
    from service.export.pages.page import finish_print
    from service.export.usd import write_usd
    from service.export.viewer import write_viewer

    if timings is not None:
        timings.mark("export_imports")
    opts = opts or ExportOptions()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"report.json": out / "report.json"}
    paths["report.json"].write_text(report.to_json())
    # the datasheet first: Chromium prints its PDF in its own process while the model files are written
    sheet, printing = start_datasheet(
        report, out, points, pdf=opts.datasheet_pdf == "on", survey_date=opts.survey_date, browser=browser
    )
    if timings is not None:
        timings.mark("datasheet")
    try:
        paths["model.ifc"] = write_ifc(report, out / "model.ifc", opts)
        paths[f"{opts.pset_name}.ids"] = write_ids(opts.pset_name, out / f"{opts.pset_name}.ids")
        usda, usdz = write_usd(
            report, out / "scene.usda", points=points, crs=opts.crs, color_parameter=opts.colour_parameter
        )
        paths["scene.usda"], paths["scene.usdz"] = usda, usdz
        paths["viewer.html"] = write_viewer(
            paths["model.ifc"], out / "viewer.html", opts.pset_name, opts.colour_parameter
        )
    except BaseException:
        if printing is not None:
            printing.cancel()
        raise
    if timings is not None:
        timings.mark("export")
    paths.update(finish_print(sheet, printing))
    if timings is not None:
        timings.mark("datasheet")  # the wait for the PDF, if it is still printing
    return paths
