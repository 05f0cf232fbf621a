"""The viewer page's writer: one self-contained HTML file that shows model.ifc in the
browser with no network at all: the IFC (base64), the viewer script (``viewer_assets/
viewer.js``: web-ifc reads and meshes the IFC, three.js draws it, bundled from ``viewer/`` by
esbuild, wasm inlined) and the colour map of :mod:`service.export.colours` are inside the page, and
its Content-Security-Policy forbids every fetch but the page's own blobs.

``viewer.html`` is written beside the CLI's outputs (:func:`service.export.export_all`), and
``GET /v1/jobs/{id}/viewer`` (:mod:`service.api.routes.viewer`) renders the same page from a job's model.ifc.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from service.export import colours

ASSETS = Path(__file__).resolve().parent / "viewer_assets"
SCRIPT = ASSETS / "viewer.js"
# samples of the colour map handed to the page (it interpolates between them)
COLOUR_SAMPLES = 65
# no network: scripts inline, wasm compiled from a blob the page makes, nothing fetched
CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'wasm-unsafe-eval'; style-src 'unsafe-inline'; "
    "img-src data: blob:; connect-src blob: data:; worker-src blob:"
)

_STYLE = """
html, body { margin: 0; height: 100%; font: 13px/1.35 system-ui, sans-serif; color: #222; }
body { display: flex; }
#view { flex: 1; position: relative; min-width: 0; }
#side { width: 400px; box-sizing: border-box; overflow: auto; padding: 10px 12px; border-left: 1px solid #ccc;
  background: #fff; }
h1 { font-size: 15px; margin: 0 0 4px; } h2 { font-size: 14px; margin: 8px 0 2px; }
h3 { font-size: 13px; margin: 8px 0 2px; }
#legend { margin: 8px 0; } #legend-bar { width: 100%; height: 14px; display: block; }
#legend-labels { display: flex; justify-content: space-between; }
table { border-collapse: collapse; width: 100%; table-layout: fixed; } td:first-child { word-break: break-all; }
td { padding: 1px 4px; border-bottom: 1px solid #eee; }
td:last-child { text-align: right; white-space: nowrap; } .ids { color: #666; font-size: 11px; word-break: break-all; }
"""


def viewer_html(
    ifc: bytes, pset_name: str, title: str = "HBIM Symmetry", colour_parameter: str = colours.DEFAULT_PARAMETER
) -> str:
    """The page for the IFC file's bytes ``ifc`` whose HBIM set is named ``pset_name``; the
    walls first coloured by ``colour_parameter`` (the IFC's own surface colours)."""
    if not SCRIPT.is_file():
        raise FileNotFoundError(f"{SCRIPT} is missing: build it with `make setup` (npm ci && npm run build in viewer/)")
    config = {
        "pset_name": pset_name,
        "colours": colours.table(COLOUR_SAMPLES),
        "default_property": colours.property_name(colour_parameter),
        "derived_property": colours.DEFAULT_PROPERTY,
        "imputed_opacity": colours.IMPUTED_OPACITY,
    }
    esc = html.escape(title)
    return "\n".join(
        [
            "<!doctype html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{esc}</title><style>{_STYLE}</style></head><body>",
            '<div id="view"></div><div id="side">',
            f'<h1>{esc}</h1><div id="status">loading the model ...</div>',
            '<p><label>wall colour: <select id="parameter"></select></label></p>',
            '<div id="legend"><canvas id="legend-bar" width="376" height="14"></canvas>',
            '<div id="legend-labels"><span id="legend-min"></span><span id="legend-mid"></span>'
            '<span id="legend-max"></span></div></div>',
            '<div id="properties"><p>Click a wall or an axis to see its properties (value &plusmn; one sigma).'
            "</p></div>",
            "</div>",
            f'<script id="hbim-config" type="application/json">{json.dumps(config)}</script>',
            f'<script id="hbim-ifc" type="application/octet-stream">{base64.b64encode(ifc).decode()}</script>',
            f"<script>{SCRIPT.read_text(encoding='utf-8')}</script>",
            "</body></html>",
            "",
        ]
    )


def write_viewer(
    ifc_path: str | Path, out_path: str | Path, pset_name: str, colour_parameter: str = colours.DEFAULT_PARAMETER
) -> Path:
    """Write ``viewer.html`` for ``ifc_path``."""
    out = Path(out_path)
    out.write_text(
        viewer_html(Path(ifc_path).read_bytes(), pset_name, f"HBIM Symmetry: {Path(ifc_path).name}", colour_parameter),
        encoding="utf-8",
    )
    return out
