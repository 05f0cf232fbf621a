"""The HTTP API (FastAPI), versioned under /v1, errors as RFC 9457 problem+json.

The routes live in their routers: jobs (:mod:`service.api.routes.jobs`), artifacts
(:mod:`service.api.routes.artifacts`), the viewer page (:mod:`service.api.routes.viewer`) and the service's
own (:mod:`service.api.routes.system`). This module builds the app: settings, limits, error
handlers, middleware (service.api.edge), and the lifespan that runs the workers (local pool) or
the Celery reaper, and the sweep. Every input has a bound before any work: the JSON parser
(service.api.edge), the multipart parser (service.api.uploads), the readers (run by the workers; the
upload route only sniffs a 4 KiB prefix, in a thread), and each key's rate, uploads in
flight and active jobs.
"""

from __future__ import annotations

import asyncio
import logging
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.cors import CORSMiddleware
from starlette.routing import Match

from analysis.version import __version__
from service.api.deps import Owner, St, known_query_only  # noqa: F401 - what routers of other modules import
from service.api.edge import EdgeMiddleware, RateLimiter, Slots
from service.api.memory import Activity, limit_api_arenas, trimmer
from service.api.problems import ERRORS, Problem, problem_response  # noqa: F401 - likewise
from service.api.routes import artifacts as artifact_routes
from service.api.routes import comparisons as comparison_routes
from service.api.routes import front as front_routes
from service.api.routes import jobs as job_routes
from service.api.routes import system as system_routes
from service.api.routes import towers as tower_routes
from service.api.routes.viewer import router as viewer_router
from service.queue import queue_for
from service.runs.sweep import sweep
from service.settings import Settings
from service.store import Store

logger = logging.getLogger("hbim.api")
# The sweep runs at start-up and then at this period.
SWEEP_EVERY_S = 3600.0
# CORS (when HBIM_CORS_ORIGINS lists origins): what a browser page of those origins may use.
CORS = dict(
    allow_methods=["GET", "POST", "DELETE"],
    allow_headers=["Authorization", "Content-Type", "Range", "If-None-Match", "If-Range"],
    expose_headers=["Location", "ETag", "Content-Range", "Content-Disposition", "Retry-After"],
    max_age=600,
)
DESCRIPTION = (
    "Symmetry analysis of polygonal towers from point clouds: upload a cloud, follow the job, "
    "download report.json, model.ifc, scene.usda, scene.usdz and the datasheet; compare two analyses; "
    "follow a tower's history."
)
TAGS = [
    {"name": "jobs", "description": "submit a cloud with its parameters, follow the job"},
    {"name": "artifacts", "description": "a finished job's files: report, IFC, IDS, USD, viewer page"},
    {"name": "comparisons", "description": "compare two finished analyses (TLS vs ALS, two epochs), as a job"},
    {"name": "towers", "description": "a tower's analyses by date: the trend of its lean, offsets and edges"},
    {"name": "service", "description": "health, readiness and metrics"},
]


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()
    settings.check()  # SettingsError (a SystemExit with the reason) before anything starts
    settings.DATA_DIR.mkdir(parents=True, exist_ok=True)
    limit_api_arenas()
    app = FastAPI(
        title="HBIM Symmetry",
        version=__version__,
        lifespan=_lifespan,
        redirect_slashes=False,
        docs_url=None,
        redoc_url=None,
        openapi_url=None,
        dependencies=[Depends(known_query_only)],
        description=DESCRIPTION,
        openapi_tags=TAGS,
        separate_input_output_schemas=False,
    )
    app.state.settings = settings
    app.state.activity = Activity()  # counted by the edge, read by the memory trimmer
    app.state.rate = RateLimiter(settings.REQUESTS_PER_MINUTE_PER_KEY)
    app.state.uploads = Slots(settings.MAX_UPLOADS_PER_KEY)
    app.state.streams = Slots(settings.MAX_EVENT_STREAMS_PER_KEY)
    app.state.pages = Slots(1)  # pages being drawn per key (history.html)
    _handlers(app)
    for router in (
        job_routes.router,
        artifact_routes.router,
        viewer_router,
        comparison_routes.router,
        tower_routes.router,
        system_routes.router,
        front_routes.router,
    ):
        app.include_router(router)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, **CORS)
    app.add_middleware(
        EdgeMiddleware,
        settings=settings,
        refuse=lambda why: problem_response(403, "forbidden_host", why),
        problem=problem_response,
        activity=app.state.activity,
    )
    return app


@asynccontextmanager
async def _lifespan(app: FastAPI):
    settings: Settings = app.state.settings
    app.state.store = Store(settings.database_url)
    app.state.queue = queue_for(settings)
    await asyncio.to_thread(app.state.queue.start)
    sweeper = asyncio.create_task(_sweeper(settings))
    trim = asyncio.create_task(trimmer(app.state.activity))
    if settings.open_mode:
        logger.warning("HBIM_API_KEYS is empty: the service is open, serving on loopback %s only", settings.HOST)
    yield
    app.state.queue.shutdown()
    sweeper.cancel()
    trim.cancel()


def _allowed_methods(request: Request) -> str:
    """Allow of a 405: every method of the path, across the routes that share it."""
    allowed = set()
    for route in request.app.routes:
        for m in getattr(route, "methods", None) or ():
            if route.matches({**request.scope, "method": m})[0] == Match.FULL:
                allowed.add(m)
    return ", ".join(sorted(allowed))


async def _problem(request: Request, exc: Problem):
    return problem_response(exc.status, exc.code, exc.detail, str(request.url.path), headers=exc.headers, **exc.extra)


async def _invalid(request: Request, exc: RequestValidationError):
    first = exc.errors()[0] if exc.errors() else {"loc": [], "msg": "invalid request"}
    where = ".".join(str(x) for x in first["loc"])
    return problem_response(422, "bad_request", f"{where}: {first['msg']}", str(request.url.path))


async def _http(request: Request, exc: StarletteHTTPException):
    if exc.status_code == 405:
        return problem_response(
            405,
            "method_not_allowed",
            f"{request.method} is not allowed here",
            str(request.url.path),
            headers={"Allow": _allowed_methods(request)},
        )
    return problem_response(
        exc.status_code,
        {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error"),
        str(exc.detail),
        str(request.url.path),
        headers=getattr(exc, "headers", None),
    )


async def _internal(request: Request, exc: Exception):
    logger.exception("unhandled error on %s", request.url.path)
    return problem_response(
        500, "internal_error", "internal error; the server log has the details", str(request.url.path)
    )


def _handlers(app: FastAPI) -> None:
    app.add_exception_handler(Problem, _problem)
    app.add_exception_handler(RequestValidationError, _invalid)
    app.add_exception_handler(StarletteHTTPException, _http)
    app.add_exception_handler(Exception, _internal)


async def _sweeper(settings: Settings) -> None:
    """The start-up sweep (orphan uploads, dead runs' folders), then once an hour."""
    st = Store(settings.database_url)
    while True:
        try:
            await asyncio.to_thread(sweep, settings, st)
        except Exception:  # a failed sweep is logged and tried again at the next period
            logger.exception("sweep failed")
        await asyncio.sleep(SWEEP_EVERY_S)
