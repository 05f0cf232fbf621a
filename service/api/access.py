"""Short-lived read tokens: what a browser page puts in a link (``?access=``) where it cannot
send a header (an artifact opened in a new tab, the viewer, a history page), instead of the
key, which never goes in a URL.

``POST /v1/access`` (with the key) gives a token for the caller: it reads (GET) every route the
key may read, for ACCESS_TTL_S. A token is ``<expiry>.<owner>.<mac>``, the MAC an HMAC-SHA256
over the owner and the expiry under a secret derived from all the configured keys' digests:
every API process of one deployment accepts it and a restart does not void it, but any change
of the keys (a rotation, a removal) voids every token, the other owners' too (they ask for a
new one: the front page does every 14 minutes). Open mode needs none.

:func:`request_owner` is who a request is, by its key or its token: the edge's body gate and
lanes and the routes' ``Owner`` ask it, and it is worked out once per request.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import time
from urllib.parse import parse_qs

from service.settings import Settings

ACCESS_TTL_S = 15 * 60  # long enough to look at a job's files, short enough to leak little
_SALT = b"hbim-symmetry read access v1"


def _secret(settings: Settings) -> bytes:
    digests = sorted(settings.api_keys)  # the keys' digests (bytes; never the secrets themselves)
    return hashlib.sha256(_SALT + b"".join(digests)).digest()


def _mac(settings: Settings, owner: str, expires: int) -> str:
    msg = f"{expires}.{owner}".encode()
    mac = hmac.new(_secret(settings), msg, hashlib.sha256).digest()
    return base64.urlsafe_b64encode(mac).rstrip(b"=").decode()


def issue(settings: Settings, owner: str, now: float | None = None) -> tuple[str, int]:
    """(token, expiry in epoch seconds) for ``owner``."""
    expires = int((now if now is not None else time.time()) + ACCESS_TTL_S)
    owner_b64 = base64.urlsafe_b64encode(owner.encode()).rstrip(b"=").decode()
    return f"{expires}.{owner_b64}.{_mac(settings, owner, expires)}", expires


def owner_of(settings: Settings, token: str | None, now: float | None = None) -> str | None:
    """The owner a valid, unexpired token reads for; None otherwise (a constant-time MAC test)."""
    if not token or token.count(".") != 2 or len(token) > 512:
        return None
    expires_s, owner_b64, mac = token.split(".")
    if not expires_s.isdigit() or int(expires_s) < (now if now is not None else time.time()):
        return None
    try:
        owner = base64.urlsafe_b64decode(owner_b64 + "=" * (-len(owner_b64) % 4)).decode()
    except (ValueError, UnicodeDecodeError):
        return None
    if owner not in settings.api_keys.values():
        return None
    return owner if hmac.compare_digest(mac, _mac(settings, owner, int(expires_s))) else None


ACCESS_PARAM = "access"  # the query parameter of a read token, accepted on every GET
OWNER_SCOPE_KEY = "hbim.owner"  # where a request's scope keeps its owner once it is known
READ_METHODS = ("GET", "HEAD")


def bearer_secret(headers: dict) -> bytes | None:
    """The secret of an ``Authorization: Bearer`` header (raw bytes; ``headers`` by lower-case
    name), or None."""
    value = headers.get(b"authorization", b"")
    scheme, _, secret = value.strip().partition(b" ")
    return secret.strip() or None if scheme.lower() == b"bearer" else None


def request_owner(settings: Settings, scope: dict) -> str | None:
    """The key name of an ASGI request: by its bearer key, or for a read by the read token in
    its ``access`` parameter; None when neither is valid ("anonymous" on an open service).
    Worked out once (a digest per configured key) and kept in the scope."""
    if OWNER_SCOPE_KEY not in scope:
        who = settings.owner_of(bearer_secret({k.lower(): v for k, v in scope.get("headers", [])}))
        query = scope.get("query_string", b"")
        if who is None and scope.get("method") in READ_METHODS and ACCESS_PARAM.encode() + b"=" in query:
            who = owner_of(settings, parse_qs(query.decode("latin-1")).get(ACCESS_PARAM, [None])[0])
        scope[OWNER_SCOPE_KEY] = who
    return scope[OWNER_SCOPE_KEY]
