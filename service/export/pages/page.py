"""What the printable pages (datasheet, comparison, history) share: the self-contained HTML
page with its print stylesheet, values with their sigma, and the print to PDF by a headless
Chromium.

A page has no script and fetches nothing: its Content-Security-Policy allows inline styles
and ``data:`` images only, figures are inline SVG. On paper (A4) every figure group starts a
new page (``section.group``), tables do not split rows.
"""

from __future__ import annotations

import html
import math
import os
import resource
import shutil
import subprocess
import tempfile
from pathlib import Path

# nothing but inline styles and data: images (an inline SVG needs no source at all)
CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:"
# Debian's package installs /usr/bin/chromium; other distributions name it chromium-browser
CHROMIUM_NAMES = ("chromium", "chromium-browser")
# printing one page takes Chromium 1-3 s here; beyond this it is stuck
PDF_TIMEOUT_S = 120
# headless, no GPU, no sandbox (root in containers), and no network at all: every host
# name resolves to nothing, background services are off
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-sync",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-default-apps",
    "--host-resolver-rules=MAP * ~NOTFOUND",
    "--no-pdf-header-footer",
)
# a value whose sigma is unknown is printed with this many significant digits
PLAIN_DIGITS = 4
# sigmas are printed with two significant digits, the value to the same decimal
SIGMA_DIGITS = 2
MAX_DECIMALS = 9

STYLE = """
body { font: 10pt/1.35 "DejaVu Sans", system-ui, sans-serif; color: #111; margin: 16px auto; max-width: 1100px; }
h1 { font-size: 16pt; margin: 0 0 4px; } h2 { font-size: 13pt; margin: 14px 0 4px; }
h3 { font-size: 11pt; margin: 10px 0 4px; }
table { border-collapse: collapse; margin: 4px 0 10px; font-size: 8.5pt; }
th, td { border: 1px solid #bbb; padding: 2px 5px; text-align: right; white-space: nowrap; }
th { background: #eee; } td.l, th.l { text-align: left; }
tr.partial td { background: #fff4d6; }
tr.imputed td, td.imputed { background: repeating-linear-gradient(45deg, #eee, #eee 3px, #fff 3px, #fff 6px);
  color: #555; }
td.partial { background: #fff4d6; } tr.significant td { background: #fde0dd; }
tr.excluded td { color: #777; font-style: italic; }
figure { margin: 6px 0; } figure svg { max-width: 100%; height: auto; } figcaption { font-size: 8.5pt; color: #333; }
.note { font-size: 8.5pt; color: #333; } .warn { color: #8a3b00; }
@page { size: A4; margin: 12mm; }
@media print {
  body { margin: 0; max-width: none; font-size: 9pt; }
  section.group { break-before: page; } section.group:first-of-type { break-before: auto; }
  figure, tr { break-inside: avoid; } h2, h3 { break-after: avoid; }
}
"""

STATUS_MARK = {"measured": "", "partial": " \u25d0", "imputed": " \u25cb"}
STATUS_NOTE = (
    "\u25d0 partial: fitted from a wall seen in part (coverage 5-50 %), its sigmas say how well; "
    "\u25cb imputed: not seen (coverage under 5 %), the plane implied by the segment's measured walls "
    "(spec 20), hatched."
)


def esc(text) -> str:
    return html.escape(str(text), quote=True)


def decimals(sigma: float | None, value: float | None = None) -> int:
    """Decimals that show ``sigma`` with two significant digits (the value is printed to the
    same decimal); without a sigma, ``PLAIN_DIGITS`` significant digits of the value."""
    ref, digits = (sigma, SIGMA_DIGITS) if sigma else (value, PLAIN_DIGITS)
    if not ref or not math.isfinite(ref):
        return 0 if value is None or float(value).is_integer() else PLAIN_DIGITS
    return max(0, min(MAX_DECIMALS, digits - 1 - math.floor(math.log10(abs(ref)))))


def value_sigma(value, sigma=None, scale: float = 1.0) -> str:
    """``"0.07367 ± 0.00035"`` (value and sigma times ``scale``); an em dash for null."""
    if value is None:
        return "\u2014"
    v = value * scale
    s = sigma * scale if sigma is not None else None
    d = decimals(s, v)
    text = f"{v:.{d}f}"
    return text if s is None else f"{text} \u00b1 {s:.{d}f}"


def page(title: str, body: list[str]) -> str:
    """The whole self-contained page."""
    return "\n".join(
        [
            "<!doctype html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
            '<meta name="viewport" content="width=device-width, initial-scale=1">',
            f"<title>{esc(title)}</title><style>{STYLE}</style></head><body>",
            *body,
            "</body></html>",
            "",
        ]
    )


def group(group_id: str, title: str, parts: list[str]) -> str:
    """A figure group: on paper it starts a page."""
    return f'<section class="group" id="{group_id}"><h2>{esc(title)}</h2>' + "\n".join(parts) + "</section>"


def figure(fig_id: str, svg: str, caption: str) -> str:
    return f'<figure id="{fig_id}">{svg}<figcaption>{caption}</figcaption></figure>'


def table(head: list[str], rows: list[tuple[str, list[str]]], left: int = 1) -> str:
    """An HTML table: ``rows`` of (row class, cells); the first ``left`` columns left-aligned.
    Cells are HTML already (escape text with :func:`esc`)."""

    def cells(tag, items):
        return "".join(f"<{tag}{' class=l' if k < left else ''}>{c}</{tag}>" for k, c in enumerate(items))

    body = "".join(
        f'<tr class="{cls}">{cells("td", r)}</tr>' if cls else f"<tr>{cells('td', r)}</tr>" for cls, r in rows
    )
    return f"<table><thead><tr>{cells('th', head)}</tr></thead><tbody>{body}</tbody></table>"


def chromium() -> str | None:
    """The headless Chromium to print with, or None when the machine has none."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


def _uncapped() -> None:
    """In the printer's process: the analysis child's address-space cap (service.runs.child) is a
    soft limit for the analysis; Chromium reserves far more address space than it uses, so it
    runs with the hard limit."""
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (hard, hard))


def kept_pdf(pdf_path: Path, ok: bool) -> Path | None:
    """The printed PDF when the print succeeded and wrote one, else None (a partial file removed)."""
    if ok and pdf_path.is_file() and pdf_path.stat().st_size > 0:
        return pdf_path
    pdf_path.unlink(missing_ok=True)
    return None


def finish_print(paths: dict[str, Path], printing) -> dict[str, Path]:
    """``paths`` with the PDF of ``printing`` (a :class:`PdfPrint` or a warm print; None: no
    print), once it is done."""
    printed = printing.result() if printing is not None else None
    if printed is not None:
        paths[printed.name] = printed
    return paths


class PdfPrint:
    """A headless Chromium printing ``html_path`` to ``pdf_path`` (A4, the page's print
    stylesheet) in its own process, started at once: the caller writes its other files on
    this core while Chromium prints on the other (about 1 s), then takes :meth:`result`."""

    def __init__(self, html_path: Path, pdf_path: Path):
        self.pdf_path, self.proc = Path(pdf_path), None
        exe = chromium()
        if exe is None:
            return
        self.profile = tempfile.TemporaryDirectory(prefix="hbim-chromium-")
        cmd = [
            exe,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={self.profile.name}",
            f"--print-to-pdf={self.pdf_path}",
            Path(html_path).resolve().as_uri(),
        ]
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                preexec_fn=_uncapped,
                env={**os.environ, "HOME": self.profile.name},
            )
        except OSError:
            self.profile.cleanup()

    def cancel(self) -> None:
        """Stop the print (the caller failed): no Chromium outlives the export."""
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.profile.cleanup()
            self.proc = None
        self.pdf_path.unlink(missing_ok=True)

    def result(self) -> Path | None:
        """The PDF, or None when there is no Chromium or it failed (the HTML stays the datasheet)."""
        if self.proc is None:
            return None
        try:
            ok = self.proc.wait(timeout=PDF_TIMEOUT_S) == 0
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            ok = False
        self.profile.cleanup()
        return kept_pdf(self.pdf_path, ok)
