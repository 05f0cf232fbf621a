"""The API's edge: what every request meets before (and after) a route.

- ``load_json``: a JSON parser with limits (size, nesting depth, digits of an integer,
  magnitude of a number; NaN and Infinity refused), so no client JSON can cost more than its
  bytes or reach a route as a value the analysis cannot use.
- ``EdgeMiddleware`` (pure ASGI): in open mode (no API keys) only loopback Host names and
  loopback or allowed Origins are served (no DNS rebinding, no cross-site form posts);
  security headers on every response (nosniff, a deny-all CSP unless the route sets its own,
  no-store unless the route sets its caching).
- ``RateLimiter`` and ``Slots``: per-key request rate (token bucket) and uploads in flight;
  the middleware also keeps each key to its lanes (:mod:`service.api.lanes`), and bounds the
  rate of the requests that carry no valid key per client address (429 before any other work:
  a caller guessing keys, or a page polling without one, cannot load the API for the others).
- ``etag_matches`` and ``parse_range``: If-None-Match and Range as RFC 9110 reads them.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from urllib.parse import urlsplit

from service.api import access
from service.api.lanes import Lane, Lanes
from service.api.memory import Activity
from service.settings import LOOPBACK_HOSTS, Settings, is_loopback

# params is a small object: a few keys, a list of heights. 16 levels is generous; Python's
# parser recurses per level, so the depth is checked before parsing.
MAX_JSON_DEPTH = 16
MAX_JSON_BYTES = 64 * 1024
# A 64-bit integer has 19 digits; longer ones are refused before int() sees them.
MAX_INT_DIGITS = 19
# Beyond 1e15 a float64 has no millimetre left (its spacing is 0.125 at 1e15): no parameter
# of a tower (metres, degrees, counts) is that large.
MAX_JSON_MAGNITUDE = 1e15
# A float64 needs 17 significant digits and an exponent; 64 characters is any honest number.
MAX_NUMBER_CHARS = 64
# More ranges than this in one request are ignored (the whole artifact is served): a client
# that needs more parts can ask again.
MAX_RANGES = 16
# The body gate (EdgeMiddleware): methods with a body, the routes whose body streams under its
# own limits (the multipart upload, service.api.uploads), and how long a body may stall.
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
STREAMED_BODY_PATHS = frozenset({"/v1/jobs"})
BODY_IDLE_S = 10.0
# API paths that take no lane: what a load balancer or a monitor polls, and answers at once.
LANE_FREE_PATHS = frozenset({"/v1/health", "/v1/ready"})
# Retry-After of a request refused a lane: about the time a key's lanes take to turn over.
LANE_RETRY_S = 2
# Client addresses whose keyless requests are counted at once (RateLimiter's table; a few MB):
# beyond it the longest quiet are forgotten.
MAX_RATE_BUCKETS = 65536
# Headers every response carries.
SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
]
DENY_ALL_CSP = b"default-src 'none'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"


class JSONLimitError(ValueError):
    """The JSON text breaks a limit or is not JSON; the message says which and where."""


def _depth(text: str) -> int:
    """The deepest nesting of arrays and objects in ``text`` (strings skipped); linear."""
    depth = deepest = 0
    in_string = escaped = False
    for ch in text:
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def _constant(name: str):
    raise JSONLimitError(f"{name} is not a number JSON allows; send a finite number")


def _integer(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise JSONLimitError(f"an integer of {len(text.lstrip('-'))} digits; at most {MAX_INT_DIGITS} are accepted")
    value = int(text)
    if abs(value) > MAX_JSON_MAGNITUDE:
        raise JSONLimitError(f"the number {value} is larger than {MAX_JSON_MAGNITUDE:g}")
    return value


def _float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise JSONLimitError(f"a number written with more than {MAX_NUMBER_CHARS} characters")
    value = float(text)
    if not math.isfinite(value) or abs(value) > MAX_JSON_MAGNITUDE:
        raise JSONLimitError(f"the number {text} is larger than {MAX_JSON_MAGNITUDE:g}")
    return value


def load_json(text: str):
    """Parse ``text`` as JSON within the limits above; raises JSONLimitError."""
    if len(text) > MAX_JSON_BYTES:
        raise JSONLimitError(f"the JSON is longer than {MAX_JSON_BYTES // 1024} KiB")
    depth = _depth(text)
    if depth > MAX_JSON_DEPTH:
        raise JSONLimitError(f"the JSON nests {depth} levels deep; at most {MAX_JSON_DEPTH} are accepted")
    try:
        return json.loads(text, parse_constant=_constant, parse_int=_integer, parse_float=_float)
    except JSONLimitError:
        raise
    except (ValueError, RecursionError) as exc:
        raise JSONLimitError(f"not valid JSON: {exc}") from exc


# --- rate and concurrency ------------------------------------------------------------------
class RateLimiter:
    """A token bucket per key: ``per_minute`` requests a minute, bursts of a tenth of it. At
    most ``max_keys`` buckets are kept (the keys may be client addresses, which a caller can
    vary): beyond it the full ones go (they are what a new bucket would be), then the
    oldest."""

    def __init__(self, per_minute: int, max_keys: int = MAX_RATE_BUCKETS):
        self.rate = per_minute / 60.0
        self.burst = max(1.0, per_minute / 10.0)
        self.max_keys = max_keys
        self.buckets: dict[str, tuple[float, float]] = {}
        self.lock = threading.Lock()

    def retry_after(self, key: str) -> int | None:
        """Take a token for ``key``; None if there was one, else seconds until there is."""
        if self.rate <= 0:
            return None
        now = time.monotonic()
        with self.lock:
            tokens, since = self.buckets.get(key, (self.burst, now))
            tokens = min(self.burst, tokens + (now - since) * self.rate)
            took = tokens >= 1.0
            self.buckets[key] = (tokens - 1.0 if took else tokens, now)
            if len(self.buckets) > self.max_keys:
                self._prune(now)
        return None if took else max(1, math.ceil((1.0 - tokens) / self.rate))

    def _prune(self, now: float) -> None:
        """Drop the buckets that have refilled, then the oldest, down to half of max_keys
        (amortized: a prune per max_keys / 2 new keys at most)."""
        full = [k for k, (tokens, since) in self.buckets.items() if tokens + (now - since) * self.rate >= self.burst]
        for k in full:
            del self.buckets[k]
        if len(self.buckets) > self.max_keys // 2:
            by_age = sorted(self.buckets, key=lambda k: self.buckets[k][1])
            for k in by_age[: len(self.buckets) - self.max_keys // 2]:
                del self.buckets[k]


class Slots:
    """At most ``limit`` concurrent holders per key (uploads in flight)."""

    def __init__(self, limit: int):
        self.limit = limit
        self.held: dict[str, int] = {}
        self.lock = threading.Lock()

    def take(self, key: str) -> bool:
        with self.lock:
            if self.held.get(key, 0) >= self.limit:
                return False
            self.held[key] = self.held.get(key, 0) + 1
            return True

    def give(self, key: str) -> None:
        with self.lock:
            self.held[key] -= 1
            if not self.held[key]:
                del self.held[key]


# --- conditional and range requests (RFC 9110 sections 13.1.2 and 14) ----------------------
def _entity_tags(header: str) -> list[str] | None:
    """The opaque tags of an If-None-Match list (weakness dropped); None for ``*``."""
    if header.strip() == "*":
        return None
    tags, rest = [], header
    while rest.strip(" \t,"):
        rest = rest.lstrip(" \t,")
        if rest.startswith("W/"):
            rest = rest[2:]
        if not rest.startswith('"'):
            break  # not an entity tag: the rest of the list is ignored
        end = rest.find('"', 1)
        if end < 0:
            break
        tags.append(rest[: end + 1])
        rest = rest[end + 1 :]
    return tags


def etag_matches(if_none_match: str, etag: str) -> bool:
    """If-None-Match by weak comparison: ``*`` matches any current representation."""
    tags = _entity_tags(if_none_match)
    opaque = etag[2:] if etag.startswith("W/") else etag
    return tags is None or opaque in tags


def parse_range(header: str, size: int) -> list[tuple[int, int]] | str | None:
    """A Range header against a representation of ``size`` bytes: a list of inclusive
    (first, last) byte ranges to serve; ``"unsatisfiable"`` (416); or None to ignore it and
    serve the whole representation (an invalid or non-bytes range, RFC 9110 14.2)."""
    unit, sep, spec = header.partition("=")
    if not sep or unit.strip().lower() != "bytes" or len(spec) > 1024:
        return None
    ranges = []
    for part in spec.split(","):
        first, dash, last = part.strip().partition("-")
        if not dash or not (first.isdigit() or not first) or not (last.isdigit() or not last) or not (first or last):
            return None
        if first and last and int(last) < int(first):
            return None
        if not first:  # a suffix: the last N bytes
            n = int(last)
            if n:
                ranges.append((max(size - n, 0), size - 1))
        elif int(first) < size:
            ranges.append((int(first), min(int(last), size - 1) if last else size - 1))
        if len(ranges) > MAX_RANGES:
            return None
    return ranges or "unsatisfiable"


# --- the ASGI middleware -------------------------------------------------------------------
def _source(scope) -> str:
    """The client's address (a proxy's, unless the server trusts its forwarded headers)."""
    client = scope.get("client")
    return str(client[0]) if client else ""


def _host_of(value: str) -> str:
    """``host`` of ``host[:port]`` (IPv6 in brackets kept)."""
    if value.startswith("["):
        return value[: value.find("]") + 1] if "]" in value else value
    return value.rsplit(":", 1)[0] if value.count(":") == 1 else value


class EdgeMiddleware:
    """Open-mode Host/Origin checks, the body gate, the key's lanes, and security headers,
    around the whole app.

    The body gate: a request with a body to an API route is refused before a byte of its body
    is read when its key is unknown (401), and a JSON body (every route's but the uploads',
    which stream under their own limits) is read here, up to MAX_JSON_BYTES, within
    BODY_IDLE_S between chunks: a larger one (declared or sent) is 413, a stalled one 408. The
    route then gets the buffered bytes: no client can make the app read, hold or parse more."""

    def __init__(self, app, settings: Settings, refuse, problem, activity: Activity | None = None):
        self.app, self.settings, self.refuse, self.problem = app, settings, refuse, problem
        self.allowed_origins = set(settings.cors_origins)
        self.lanes = Lanes(settings.MAX_REQUESTS_IN_FLIGHT_PER_KEY)
        self.activity = activity or Activity()
        self.keyless = RateLimiter(settings.REQUESTS_PER_MINUTE_WITHOUT_KEY)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        if scope["path"] in LANE_FREE_PATHS:
            return await self._request(scope, receive, send)
        self.activity.begin()
        try:
            await self._request(scope, receive, send)
        finally:
            self.activity.end()

    async def _request(self, scope, receive, send):
        if self.settings.open_mode:
            why = self._open_mode_refusal(scope)
            if why:
                return await self.refuse(why)(scope, receive, send)
        elif scope["path"] not in LANE_FREE_PATHS and access.request_owner(self.settings, scope) is None:
            wait = self.keyless.retry_after(_source(scope))
            if wait is not None:
                return await self._keyless_refusal(wait)(scope, receive, send)
        if scope["method"] in BODY_METHODS and scope["path"].startswith("/v1/"):
            receive, refusal = await self._gate(scope, receive)
            if refusal is not None:
                return await refusal(scope, receive, send)
        key = self._lane_key(scope)
        if key is None:
            return await self._serve(scope, receive, send, None)
        why = await self.lanes.enter(key)
        if why is not None:
            return await self._no_lane(why)(scope, receive, send)
        lane = Lane(self.lanes, key)
        try:
            await self._serve(scope, receive, send, lane)
        finally:
            lane.release()

    async def _serve(self, scope, receive, send, lane: Lane | None):
        """The app, its responses with the security headers (and watched by the lane)."""

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                names = {k.lower() for k, _ in headers}
                headers += [h for h in SECURITY_HEADERS if h[0] not in names]
                if b"content-security-policy" not in names:
                    headers.append((b"content-security-policy", DENY_ALL_CSP))
                if b"cache-control" not in names:
                    headers.append((b"cache-control", b"no-store"))
                message = {**message, "headers": headers}
            await send(message)
            if lane is not None:
                lane.watch(message)

        await self.app(scope, receive, send_with_headers)

    def _lane_key(self, scope) -> str | None:
        """The key whose lane a request takes (its owner, by its bearer key or, for a read, its
        ``access`` token); None for a request that takes none: outside the API, the health
        checks, an upload's body (under its own slots), a request of no known key (refused by
        the route at once)."""
        path, method = scope["path"], scope["method"]
        if not path.startswith("/v1/") or path in LANE_FREE_PATHS:
            return None
        if method == "POST" and path in STREAMED_BODY_PATHS:
            return None
        return access.request_owner(self.settings, scope)

    def _retry_later(self, status: int, code: str, detail: str, after_s: int):
        """A refusal that says when to ask again (Retry-After, seconds)."""
        return self.problem(status, code, detail, headers={"Retry-After": str(after_s)})

    def _no_lane(self, why: str):
        if why == "full":
            return self._retry_later(
                429,
                "too_many_in_flight",
                f"this key has {self.lanes.per_key} requests in progress and {self.lanes.waiting} waiting; "
                "wait for some to finish",
                LANE_RETRY_S,
            )
        return self._retry_later(
            503,
            "busy",
            f"this key's requests in progress held every lane for {self.lanes.wait_s:g} s; retry in a moment",
            LANE_RETRY_S,
        )

    async def _gate(self, scope, receive):
        """(the ``receive`` the route gets, None), or (``receive``, the response that refuses
        the request)."""
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        if access.request_owner(self.settings, scope) is None:  # no read token on a body method
            return receive, self.problem(
                401,
                "unauthorized",
                "send an API key as 'Authorization: Bearer <secret>'",
                headers={"WWW-Authenticate": "Bearer"},
            )
        if scope["path"] in STREAMED_BODY_PATHS:
            return receive, None
        declared = headers.get(b"content-length", b"").strip()
        if declared and (not declared.isdigit() or int(declared) > MAX_JSON_BYTES):
            return receive, self._too_large()
        body = bytearray()
        while True:
            try:
                message = await asyncio.wait_for(receive(), BODY_IDLE_S)
            except TimeoutError:
                return receive, self.problem(408, "request_timeout", f"the body stalled for {BODY_IDLE_S:g} s")
            if message["type"] == "http.disconnect":
                return receive, self.problem(400, "bad_request", "the client went away")
            body += message.get("body", b"")
            if len(body) > MAX_JSON_BYTES:
                return receive, self._too_large()
            if not message.get("more_body", False):
                break
        done = False

        async def replay():
            nonlocal done
            if done:
                return await receive()  # after the body: the disconnect, when it comes
            done = True
            return {"type": "http.request", "body": bytes(body), "more_body": False}

        return replay, None

    def _keyless_refusal(self, wait: int):
        return self._retry_later(
            429,
            "rate_limited",
            f"too many requests without a valid API key from this address; retry in {wait} s "
            "(HBIM_REQUESTS_PER_MINUTE_WITHOUT_KEY)",
            wait,
        )

    def _too_large(self):
        return self.problem(413, "too_large", f"a JSON body may hold at most {MAX_JSON_BYTES} bytes")

    def _open_mode_refusal(self, scope) -> str | None:
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        host = _host_of(headers.get(b"host", b"").decode("latin-1").strip().lower())
        if host not in LOOPBACK_HOSTS:
            return (
                f"this service runs without API keys and answers only Host: {', '.join(LOOPBACK_HOSTS)} "
                f"(got {host[:60]!r}); set HBIM_API_KEYS to serve other names"
            )
        server = scope.get("server")
        if server and not is_loopback(str(server[0])):
            return "this service runs without API keys, so only on a loopback address; set HBIM_API_KEYS"
        origin = headers.get(b"origin")
        if origin is not None:
            text = origin.decode("latin-1").strip()
            origin_host = (urlsplit(text).hostname or "").lower()
            bracketed = f"[{origin_host}]" if ":" in origin_host else origin_host
            if text.rstrip("/") not in self.allowed_origins and bracketed not in LOOPBACK_HOSTS:
                return (
                    f"requests from the web page at {text[:80]!r} are refused: this service runs without API keys; "
                    "list the page's origin in HBIM_CORS_ORIGINS"
                )
        return None
