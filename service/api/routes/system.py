"""The service's own routes: health, readiness, Prometheus metrics, and the documentation
pages with the OpenAPI document (public unless HBIM_PUBLIC_DOCS=false)."""

from __future__ import annotations

import base64
import hashlib
import logging
import re

from fastapi import APIRouter, Depends, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse

from analysis.version import __version__
from service.api.deps import Cfg, Docs, Q, St, guard_metrics
from service.api.metrics import render
from service.api.problems import errors, problem_response
from service.api.schemas import HealthOut, ReadyOut

logger = logging.getLogger("hbim.api")
TITLE = "HBIM Symmetry"
PAGES = {
    "/docs": get_swagger_ui_html(openapi_url="/openapi.json", title=TITLE).body.decode(),
    "/redoc": get_redoc_html(openapi_url="/openapi.json", title=TITLE).body.decode(),
}

router = APIRouter(tags=["service"])


@router.get("/v1/health", operation_id="health", response_model=HealthOut)
async def health(settings: Cfg) -> HealthOut:
    """Liveness: the API process answers; and whether it needs keys (the front page asks)."""
    return HealthOut(status="ok", version=__version__, auth="keys" if settings.api_keys else "open")


@router.get("/v1/ready", operation_id="ready", response_model=ReadyOut, responses=errors(503))
def ready(st: St, queue: Q):
    """Ready when the job store and the queue answer."""
    checks = {"store": _answers(st.ping, "store"), "queue": _answers(queue.ready, "queue")}
    if all(checks.values()):
        return ReadyOut(status="ready", **checks)
    return problem_response(503, "not_ready", f"not ready: {', '.join(k for k, v in checks.items() if not v)}")


def _answers(probe, what: str) -> bool:
    try:
        return bool(probe())
    except Exception as exc:  # any driver or broker error means "not ready", with the reason logged
        logger.warning("%s not ready: %s", what, exc)
        return False


@router.get(
    "/metrics",
    operation_id="metrics",
    response_class=PlainTextResponse,
    responses=errors(401, 429),
    dependencies=[Depends(guard_metrics)],
)
def metrics(st: St) -> PlainTextResponse:
    """Prometheus text: jobs by status, queue depth, job durations (a key is needed unless
    HBIM_PUBLIC_METRICS is set)."""
    return PlainTextResponse(render(st), media_type="text/plain; version=0.0.4")


@router.get("/openapi.json", include_in_schema=False)
def openapi_json(_: Docs, request: Request) -> JSONResponse:
    return JSONResponse(request.app.openapi())


def csp_for(html: str) -> str:
    """A CSP for one of our own HTML pages: its CDN, and its inline blocks by hash."""
    hashes = {
        kind: [
            f"'sha256-{base64.b64encode(hashlib.sha256(body.encode()).digest()).decode()}'"
            for body in re.findall(rf"<{kind}>(.*?)</{kind}>", html, re.S)
        ]
        for kind in ("script", "style")
    }
    return (
        "default-src 'none'; "
        f"script-src https://cdn.jsdelivr.net {' '.join(hashes['script'])}; "
        f"style-src https://cdn.jsdelivr.net https://fonts.googleapis.com {' '.join(hashes['style'])}; "
        "font-src https://fonts.gstatic.com; img-src https://fastapi.tiangolo.com https://cdn.redoc.ly data:; "
        "connect-src 'self'; worker-src blob:; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
    )


def _page(html: str):
    """The route of one documentation page, with its own CSP."""
    csp = csp_for(html)

    def page(_: Docs) -> HTMLResponse:
        return HTMLResponse(html, headers={"Content-Security-Policy": csp, "Cache-Control": "no-cache"})

    return page


for _path, _html in PAGES.items():
    router.add_api_route(_path, _page(_html), methods=["GET"], include_in_schema=False, response_class=HTMLResponse)
