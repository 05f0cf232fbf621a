"""What routes depend on (FastAPI dependencies): the settings, the job store, the caller's
key, the job a path names, and the guards of the docs, the metrics and the query string.

(No ``from __future__ import annotations`` in the route modules that use these: FastAPI
reads the dependency annotations as objects.)

The dependencies that do no I/O (settings, store and queue handles, the key check, the guards)
are ``async def``: they run on the event loop, not in the thread pool, so a request needs a
pool thread only for its own blocking work, and one that has none (health) never waits
behind the threads that busy requests hold.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service.api import access
from service.api.problems import Problem
from service.queue import Queue, queue_for
from service.settings import Settings
from service.store import Job, JobId, Store


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_store(request: Request) -> Store:
    st = getattr(request.app.state, "store", None)
    if st is None:  # an app used without its lifespan (in-process tests): no workers, same store
        st = request.app.state.store = Store(request.app.state.settings.database_url)
    return st


async def get_queue(request: Request) -> Queue:
    q = getattr(request.app.state, "queue", None)
    if q is None:  # an app used without its lifespan: the queue, not started (no local workers)
        q = request.app.state.queue = queue_for(request.app.state.settings)
    return q


_bearer = HTTPBearer(auto_error=False, description="API key from HBIM_API_KEYS (none when the server runs open)")
Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]


async def get_owner(request: Request, cred: Credentials = None) -> str:
    """The API key's name for the bearer secret (or, for a GET, for a read token in the
    ``access`` query parameter: :mod:`service.api.access`); 401 when keys are configured and
    neither is valid; 429 when the key is over its request rate."""
    settings = request.app.state.settings
    who = access.request_owner(settings, request.scope)  # cred: the security scheme in the OpenAPI document
    if who is None:
        raise Problem(
            401,
            "unauthorized",
            "send an API key as 'Authorization: Bearer <secret>'",
            headers={"WWW-Authenticate": "Bearer"},
        )
    wait = request.app.state.rate.retry_after(who)
    if wait is not None:
        raise Problem(
            429,
            "rate_limited",
            f"too many requests for this key; retry in {wait} s (HBIM_REQUESTS_PER_MINUTE_PER_KEY)",
            headers={"Retry-After": str(wait)},
        )
    return who


Owner = Annotated[str, Depends(get_owner)]
St = Annotated[Store, Depends(get_store)]
Q = Annotated[Queue, Depends(get_queue)]
Cfg = Annotated[Settings, Depends(get_settings)]
JobPath = Annotated[str, Path(description="the job's id: 32 hexadecimal digits")]


def _owned(raw: str, who: str, st: Store, kind: str, noun: str) -> Job:
    """The caller's run of ``kind`` that the path's id names; 404 for an id that is not one,
    or not theirs (the same answer: another key's ids are not disclosed)."""
    jid = JobId.parse(raw)
    job = st.get(jid, who, kind=kind) if jid is not None else None
    if job is None:
        raise Problem(404, "not_found", f"no {noun} {raw[:40]!r}")
    return job


def the_job(job_id: JobPath, who: Owner, st: St) -> Job:
    """The caller's analysis job the path names; 404 for an id that is not one, or not theirs."""
    return _owned(job_id, who, st, "analysis", "job")


TheJob = Annotated[Job, Depends(the_job)]
ComparisonPath = Annotated[str, Path(description="the comparison's id: 32 hexadecimal digits")]


def the_comparison(comparison_id: ComparisonPath, who: Owner, st: St) -> Job:
    """The caller's comparison the path names; 404 for an id that is not one, or not theirs."""
    return _owned(comparison_id, who, st, "comparison", "comparison")


TheComparison = Annotated[Job, Depends(the_comparison)]


async def guard_docs(request: Request, cred: Credentials = None) -> None:
    if not request.app.state.settings.PUBLIC_DOCS:
        await get_owner(request, cred)


Docs = Annotated[None, Depends(guard_docs)]


async def guard_metrics(request: Request, cred: Credentials = None) -> None:
    if not request.app.state.settings.PUBLIC_METRICS:
        await get_owner(request, cred)


async def known_query_only(request: Request) -> None:
    """400 for a query parameter the route does not declare (a typo should not be ignored)."""
    route = request.scope.get("route")
    dependant = getattr(route, "dependant", None)
    if dependant is None or not request.query_params:
        return
    known, todo = set(), [dependant]
    while todo:  # the route's own query parameters and its dependencies'
        d = todo.pop()
        known |= {q.alias for q in d.query_params}
        todo += d.dependencies
    unknown = [k for k in request.query_params if k not in known and k != access.ACCESS_PARAM]
    if unknown:
        raise Problem(
            400,
            "bad_request",
            f"unknown query parameter {unknown[0][:40]!r}"
            + (f"; this route takes {', '.join(sorted(known))}" if known else "; this route takes none"),
        )
