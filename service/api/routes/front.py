"""The front page for people (``GET /``): upload a scan, watch its job, look at and download
what it made, compare two analyses, follow a tower; in a browser, without a terminal.

The page is one HTML file with its bundled script and style (``service/api/front/``, committed,
no build at request time), served with a CSP that allows only them, and it uses only the public
API: it is also a living example of a client. Beside it: ``GET /v1/parameters`` (the parameter
table, what the page's form is made from: the same table as the CLI's options and the API's
``params``) and ``POST /v1/access`` (a short-lived read token for the links the page opens,
:mod:`service.api.access`).
"""

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse

from service.api import access
from service.api.deps import Cfg, Owner
from service.api.problems import ERRORS, Problem
from service.api.schemas import AccessOut, ParameterOut
from service.params import PARAMETERS

FRONT = Path(__file__).resolve().parents[1] / "front"
ASSETS = {"front.js": "text/javascript; charset=utf-8", "front.css": "text/css; charset=utf-8"}
# the page's own script and style, its API calls and the pages it frames (the viewer): nothing else
CSP = (
    "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; "
    "frame-src 'self'; form-action 'none'; base-uri 'none'; frame-ancestors 'none'"
)
ASSET_CACHE = "no-cache"  # revalidated by ETag: a new release's script is taken at once

router = APIRouter()


@router.get("/", include_in_schema=False)
def front_page() -> FileResponse:
    return FileResponse(
        FRONT / "index.html",
        media_type="text/html; charset=utf-8",
        headers={"Content-Security-Policy": CSP, "Cache-Control": ASSET_CACHE},
    )


@router.get("/static/{name}", include_in_schema=False)
def front_asset(name: str) -> FileResponse:
    if name not in ASSETS:
        raise Problem(404, "not_found", f"no file {name[:40]!r}")
    return FileResponse(FRONT / name, media_type=ASSETS[name], headers={"Cache-Control": ASSET_CACHE})


@router.get("/v1/parameters", response_model=list[ParameterOut], operation_id="listParameters", tags=["jobs"])
def parameters() -> list[ParameterOut]:
    """Every parameter of a job (the analysis's and the exports'): name, kind, default (its
    JSON form), unit, help, range in words, choices and bounds; objects with their members. The
    same table as the CLI's options and the checks of ``params``."""
    return [ParameterOut.of(p) for p in PARAMETERS]


@router.post("/v1/access", response_model=AccessOut, responses=ERRORS, operation_id="createAccess", tags=["jobs"])
def create_access(who: Owner, settings: Cfg) -> AccessOut:
    """A read token for the caller, for links a browser opens where it cannot send the key
    (``?access=TOKEN`` on any GET the key may make), valid for 15 minutes. The key itself never
    goes in a URL."""
    token, expires = access.issue(settings, who)
    return AccessOut(token=token, expires_at=expires, ttl_s=access.ACCESS_TTL_S)
