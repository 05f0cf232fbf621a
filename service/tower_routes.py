"""``/v1/towers/{tower_id}/history``: every succeeded analysis of one tower (its report's
``tower_id``) by date, the trend of dv, hz, T and the edge depth deviations, changes beyond 2
sigma flagged (:mod:`analysis.history`); as JSON, and as the page ``history.html``.

An epoch's date is its ``survey_date`` parameter, else when its analysis was submitted. Only the
caller's own analyses count.
"""

import json
from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import HTMLResponse

from analysis.history import Trend, trend
from analysis.results import Report
from service.deps import Cfg, Owner, St
from service.export.page import CSP
from service.jobs import run_dir
from service.params import survey_epoch_s
from service.problems import ERRORS, Problem
from service.schemas import HistoryOut, history_out
from service.settings import Settings
from service.store import Job, Store

router = APIRouter(prefix="/v1/towers", tags=["towers"])
# the tower_id parameter's own rule (analysis.params): 1-64 printable characters
TowerPath = Annotated[str, Path(min_length=1, max_length=64, description="the tower's id (report.tower_id), "
                                                                          "URL-encoded")]


def epoch_date(job: Job) -> float:
    """An epoch's date (epoch seconds): its survey_date, else when it was submitted."""
    given = job.params.get("survey_date")
    return survey_epoch_s(given) if given else job.created_at


def _trend(st: Store, settings: Settings, who: str, tower_id: str) -> tuple[Trend, dict[str, Job]]:
    """The trend of the caller's analyses of the tower; 404 when there is none."""
    jobs = {j.id: j for j in st.history(who, tower_id)}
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
    tr, jobs = _trend(st, settings, who, tower_id)
    return history_out(tower_id, tr, jobs)


@router.get("/{tower_id}/history.html", response_class=HTMLResponse, operation_id="getTowerHistoryPage",
            responses={**ERRORS, 200: {"content": {"text/html": {}}}})
def history_page(tower_id: TowerPath, who: Owner, st: St, settings: Cfg) -> HTMLResponse:
    """The same as a self-contained page with the trend plots (history.html)."""
    from service.export.history import history_html  # matplotlib: only for the page

    tr, _ = _trend(st, settings, who, tower_id)
    return HTMLResponse(history_html(tower_id, tr), headers={"Content-Security-Policy": CSP})
