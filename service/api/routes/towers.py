"""``/v1/towers/{tower_id}/history``: every succeeded analysis of one tower (its report's
``tower_id``) by date, the trend of dv, hz, T and the edge depth deviations, changes beyond 2
sigma flagged (:mod:`analysis.compare.history`); as JSON, and as the page ``history.html``,
which also shows each epoch's M3C2 map against the epoch before where the caller compared the
two (the comparison job's Fig. 17).

An epoch's date is its ``survey_date`` parameter, else when its analysis was submitted. Only the
caller's own analyses count.
"""

import hashlib
import json
import threading
from typing import Annotated

from fastapi import APIRouter, Path, Request, Response
from fastapi.responses import FileResponse, HTMLResponse

from analysis.compare.history import Trend, trend
from analysis.results import Report
from service.api.deps import Cfg, Owner, St
from service.api.edge import etag_matches
from service.api.problems import ERRORS, Problem
from service.api.schemas import HistoryOut, history_out
from service.export.options import survey_epoch_s
from service.export.pages.page import CSP
from service.runs.layout import run_dir
from service.settings import Settings
from service.store import Job

router = APIRouter(prefix="/v1/towers", tags=["towers"])
PAGES_DIR = "pages"  # DATA_DIR/pages: the drawn history pages, one file per owner, tower and set of inputs
PAGE_VERSION = 1  # part of a page's ETag: a new page layout draws every page again
# pages drawn at once, over every key: matplotlib takes 0.3-1 s of a core per page, and the
# request threads share the API's interpreter with the event loop
MAX_PAGE_DRAWS = 2
_DRAWS = threading.BoundedSemaphore(MAX_PAGE_DRAWS)
RETRY = {"Retry-After": "2"}
MAP_FILE = "comparison-fig17.svg"  # a comparison's M3C2 map, which history.html shows per epoch
# the tower_id parameter's own rule (analysis.params): 1-64 printable characters
TowerPath = Annotated[
    str, Path(min_length=1, max_length=64, description="the tower's id (report.tower_id), URL-encoded")
]


def epoch_date(job: Job) -> float:
    """An epoch's date (epoch seconds): its survey_date, else when it was submitted."""
    given = job.params.get("survey_date")
    return survey_epoch_s(given) if given else job.created_at


def _trend(settings: Settings, tower_id: str, history: list[Job]) -> tuple[Trend, dict[str, Job]]:
    """The trend of these analyses of the tower (Store.history); 404 when there is none."""
    jobs = {j.id: j for j in history}
    epochs = []
    for j in jobs.values():
        path = run_dir(settings, j.id, j.lease_gen) / "report.json"
        try:
            epochs.append((j.id, epoch_date(j), Report.from_dict(json.loads(path.read_text()))))
        except (OSError, ValueError, KeyError, TypeError):
            continue  # a report deleted under us: that epoch is not there any more
    if not epochs:
        raise Problem(404, "not_found", f"no succeeded analysis of tower {tower_id[:64]!r}")
    return trend(epochs), jobs


@router.get("/{tower_id}/history", response_model=HistoryOut, responses=ERRORS, operation_id="getTowerHistory")
def history(tower_id: TowerPath, who: Owner, st: St, settings: Cfg) -> HistoryOut:
    """Every succeeded analysis of the tower by date, each tracked quantity's values with
    sigmas and changes from the epoch before (flagged beyond 2 sigma)."""
    tr, jobs = _trend(settings, tower_id, st.history(who, tower_id))
    return history_out(tower_id, tr, jobs)


@router.get(
    "/{tower_id}/history.html",
    response_class=HTMLResponse,
    operation_id="getTowerHistoryPage",
    responses={**ERRORS, 200: {"content": {"text/html": {}}}, 304: {"description": "not modified (If-None-Match)"}},
)
def history_page(tower_id: TowerPath, who: Owner, st: St, settings: Cfg, request: Request) -> Response:
    """The same as a self-contained page with the trend plots and each epoch's M3C2 map
    (history.html). Drawn once per set of epochs and comparisons and kept on disk (its ETag
    names that set); drawing is bounded (MAX_PAGE_DRAWS at once, one per key: 429 beyond)."""
    jobs = st.history(who, tower_id)
    if not jobs:
        raise Problem(404, "not_found", f"no succeeded analysis of tower {tower_id[:64]!r}")
    comparisons = st.comparisons_among(who, [j.id for j in jobs])
    etag, path = _page_file(settings, who, tower_id, jobs, comparisons)
    headers = {"ETag": etag, "Content-Security-Policy": CSP, "Cache-Control": "private, no-cache"}
    inm = request.headers.get("if-none-match")
    if inm is not None and etag_matches(inm, etag):
        return Response(status_code=304, headers=headers)
    if not path.is_file():
        _draw(request.app.state.pages, who, path, lambda: _history_html(settings, tower_id, jobs, comparisons))
    return FileResponse(path, media_type="text/html; charset=utf-8", headers=headers)


def _history_html(settings: Settings, tower_id: str, jobs: list[Job], comparisons: list[Job]) -> str:
    """The page of exactly the epochs and comparisons its ETag names (no second query)."""
    from service.export.pages.history import history_html  # matplotlib: only for the page

    tr, _ = _trend(settings, tower_id, jobs)
    return history_html(tower_id, tr, _maps(settings, tr, comparisons))


def _page_file(settings: Settings, who: str, tower_id: str, jobs: list[Job], comparisons: list[Job]):
    """(ETag, path) of the page of these epochs and comparisons: what it is drawn from, each
    job by its id and run (lease generation) and its date."""
    inputs = [PAGE_VERSION, tower_id, [(j.id, j.lease_gen, epoch_date(j)) for j in jobs]]
    inputs.append([(c.id, c.lease_gen, c.ref_a, c.ref_b) for c in comparisons])
    digest = hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:32]
    owner_tower = hashlib.sha256(json.dumps([who, tower_id]).encode()).hexdigest()[:16]
    return f'"{digest}"', settings.DATA_DIR / PAGES_DIR / f"history-{owner_tower}-{digest}.html"


def _draw(slots, who: str, path, render) -> None:
    """Write ``path`` from ``render()`` (atomically; the same page's older versions removed),
    holding one of the key's page slots and one of MAX_PAGE_DRAWS: 429 when either is taken."""
    if not slots.take(who):
        raise Problem(429, "busy", "a page of this key is being drawn; retry in a moment", headers=RETRY)
    try:
        if not _DRAWS.acquire(blocking=False):
            raise Problem(429, "busy", "the server is drawing other pages; retry in a moment", headers=RETRY)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{threading.get_ident()}.part")
            tmp.write_text(render(), encoding="utf-8")
            tmp.replace(path)
            prefix = path.name.rsplit("-", 1)[0]
            for old in path.parent.glob(f"{prefix}-*.html"):
                if old != path:
                    old.unlink(missing_ok=True)
        finally:
            _DRAWS.release()
    finally:
        slots.give(who)


def _maps(settings: Settings, tr: Trend, comparisons: list[Job]) -> dict[str, tuple[str, str | None]]:
    """Per comparable epoch after the first: (the comparison's id or "", its Fig. 17 SVG text
    or None), the newest of ``comparisons`` (Store.comparisons_among) of the epoch before (A)
    with it (B), where the caller ran one."""
    newest: dict[tuple[str, str], Job] = {}
    for c in sorted(comparisons, key=lambda c: (c.created_at, c.id)):
        newest[(c.ref_a, c.ref_b)] = c
    kept = [e for e in tr.epochs if e.comparable]
    out = {}
    for before, epoch in zip(kept, kept[1:]):
        job = newest.get((before.name, epoch.name))
        svg = None
        if job is not None:
            try:
                svg = (run_dir(settings, job.id, job.lease_gen) / MAP_FILE).read_text(encoding="utf-8")
            except OSError:
                svg = None  # a comparison without clouds' files, or deleted under us
        out[epoch.name] = (job.id if job else "", svg)
    return out
