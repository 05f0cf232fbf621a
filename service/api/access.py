"""Short-lived read tokens: what a browser page puts in a link (``?access=``) where it cannot
send a header (an artifact opened in a new tab, the viewer, a history page), instead of the
key, which never goes in a URL.

``POST /v1/access`` (with the key) gives a token for the caller: it reads (GET) every route the
key may read, for ACCESS_TTL_S. A token is ``<expiry>.<owner>.<mac>``, the MAC an HMAC-SHA256
over the owner and the expiry under a secret derived from all the configured keys' digests:
every API process of one deployment accepts it and a restart does not void it, but any change
of the keys (a rotation, a removal) voids every token, the other owners' too (they ask for a
new one: the front page does every 14 minutes). Open mode needs none.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import time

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
