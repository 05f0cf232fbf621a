"""One settings object, from the environment (prefix HBIM_); names carry their units.

Everything a start-up can get wrong is refused at start-up with a sentence that says what to
change (``SettingsError``, a SystemExit: the CLI prints it and exits 1), never later as an
"internal error": a malformed ``HBIM_API_KEYS``, two key names with one secret, an open
(keyless) service on a non-loopback address, an unparsable ``HBIM_CORS_ORIGINS``.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
from functools import cached_property
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# Host header values an open (keyless) service answers: the loopback names only, so a page
# on another origin cannot reach it through DNS rebinding.
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")


class SettingsError(SystemExit):
    """A setting that cannot work; the message names it and says what to set."""

    def __init__(self, message: str):
        super().__init__(f"hbim-symmetry: configuration error: {message}")
        self.message = message


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="HBIM_", extra="ignore")

    DATA_DIR: Path = Field(Path("data"), description="uploads, artifacts and (by default) the SQLite job store")
    DATABASE_URL: str | None = Field(None, description="sqlite:///path or postgresql://...; default sqlite in DATA_DIR")
    QUEUE: str = Field("local", pattern="^(local|celery)$", description="local worker processes, or celery")
    BROKER_URL: str = Field("redis://127.0.0.1:6379/0", description="Celery broker (HBIM_QUEUE=celery)")
    CELERY_QUEUE: str = Field(
        "celery",
        pattern=r"^[A-Za-z0-9_.-]{1,64}$",
        description="the broker queue the API sends jobs to and workers consume",
    )
    API_KEYS: str = Field("", description="name:secret,name:secret; empty: open, loopback only")
    MAX_UPLOAD_MB: int = Field(2048, ge=1)
    JOB_TIMEOUT_S: int = Field(1800, ge=5)
    MAX_ATTEMPTS: int = Field(3, ge=1, description="a job whose worker dies is retried up to this many runs in all")
    LEASE_S: float = Field(15.0, ge=1.0, description="a running job's lease; its worker renews it every LEASE_S/3")
    WORKERS: int = Field(0, ge=0, description="local worker processes; 0 = as many as cores")
    JOB_MEMORY_MB: int = Field(
        8192,
        ge=0,
        description="address space one analysis may add to its worker "
        "(RLIMIT_AS); beyond it the job fails as out_of_memory; 0 = no cap",
    )
    MAX_POINTS: int = Field(
        60_000_000,
        ge=1,
        description="points one job may read; a larger cloud fails as "
        "too_many_points before it is read. Streamed into the voxel grid a job's memory is "
        "the grid's (100M points of a 17 m tower: 0.95 GB resident); the default bounds the "
        "reading time and a voxel_size 0 job, which keeps every point (10M: 0.6 GB)",
    )
    MAX_ACTIVE_JOBS_PER_KEY: int = Field(20, ge=1, description="queued + running jobs one key may have (429 beyond)")
    MAX_UPLOADS_PER_KEY: int = Field(8, ge=1, description="uploads one key may stream at once, per API process")
    MAX_EVENT_STREAMS_PER_KEY: int = Field(
        8,
        ge=1,
        description="/events streams one key may hold open, per API process (each polls the store twice a second)",
    )
    MAX_REQUESTS_IN_FLIGHT_PER_KEY: int = Field(
        8,
        ge=1,
        description="requests of one key inside the API at once, per API process; the next ones wait their turn "
        "(service.api.lanes: 256 waiting at most, 30 s each)",
    )
    UPLOAD_IDLE_S: float = Field(60.0, gt=0, description="an upload that sends nothing for this long is dropped (408)")
    REQUESTS_PER_MINUTE_PER_KEY: int = Field(
        1200, ge=0, description="requests per key and minute, bursts of a tenth of it (429 beyond); 0 = no limit"
    )
    REQUESTS_PER_MINUTE_WITHOUT_KEY: int = Field(
        6000,
        ge=0,
        description="requests a minute from one client address that carry no valid key (each answered 401, or a "
        "public page), bursts of a tenth of it, per API process (429 beyond; health and readiness are free); "
        "0 = no limit. 100 a second: a flood from one address costs the API a bounded share of a core, and a "
        "contract fuzzer's bad-key probes (14 a second here) pass. Behind a proxy the address is the proxy's "
        "unless uvicorn trusts its forwarded headers",
    )
    MIN_FREE_DISK_MB: int = Field(
        1024, ge=0, description="free space the data dir keeps; an upload that would leave less is refused (507)"
    )
    CORS_ORIGINS: str = Field(
        "", description="comma-separated origins allowed to call the API from a browser; empty: no CORS"
    )
    PUBLIC_DOCS: bool = Field(True, description="docs, redoc and openapi.json without a key")
    PUBLIC_METRICS: bool = Field(False, description="/metrics without a key")
    HOST: str = "127.0.0.1"
    PORT: int = 8000

    @cached_property
    def database_url(self) -> str:
        return self.DATABASE_URL or f"sqlite:///{(self.DATA_DIR / 'jobs.db').resolve()}"

    @cached_property
    def api_keys(self) -> dict[bytes, str]:
        """sha256(UTF-8 bytes of the secret) -> key name (secrets are never kept in clear).

        Raises SettingsError for a malformed item or for two names that share a secret
        (their jobs would silently merge). One name may have several secrets (rotation).
        """
        out: dict[bytes, str] = {}
        for pos, item in enumerate((s.strip() for s in self.API_KEYS.split(",")), start=1):
            if not item:
                continue
            name, sep, secret = item.partition(":")
            name, secret = name.strip(), secret.strip()
            if not sep or not name or not secret:
                raise SettingsError(
                    f"HBIM_API_KEYS item {pos} ({name or item[:20]!r}) is not name:secret; "
                    "write HBIM_API_KEYS=name:secret,name:secret"
                )
            digest = _digest(secret.encode("utf-8", "surrogateescape"))
            if out.get(digest, name) != name:
                raise SettingsError(
                    f"HBIM_API_KEYS gives the names {out[digest]!r} and {name!r} the same secret; "
                    "give every name its own secret"
                )
            out[digest] = name
        return out

    def owner_of(self, secret: bytes | str | None) -> str | None:
        """The key name for a bearer secret (its raw header bytes: UTF-8 as the client sent
        them), compared in constant time; "anonymous" when the service is open; None if
        unknown."""
        if not self.api_keys:
            return "anonymous"
        if not secret:
            return None
        raw = secret.encode("latin-1") if isinstance(secret, str) else secret  # headers arrive latin-1 decoded
        digest, found = _digest(raw), None
        for known, name in self.api_keys.items():
            if hmac.compare_digest(known, digest):
                found = name
        return found

    @cached_property
    def cors_origins(self) -> list[str]:
        origins = [o.strip().rstrip("/") for o in self.CORS_ORIGINS.split(",") if o.strip()]
        for o in origins:
            if o != "*" and not o.startswith(("http://", "https://")):
                raise SettingsError(f"HBIM_CORS_ORIGINS entry {o!r} is not an origin; write https://host[:port]")
        if "*" in origins and not self.api_keys:
            raise SettingsError("HBIM_CORS_ORIGINS=* on an open service lets any web page use it; name the origins")
        return origins

    @property
    def worker_count(self) -> int:
        return self.WORKERS or (os.cpu_count() or 1)

    @property
    def open_mode(self) -> bool:
        return not self.api_keys

    def check(self) -> None:
        """Everything start-up can check; raises SettingsError."""
        _ = (self.api_keys, self.cors_origins)  # parsed now, so their errors show at start
        self.check_open_mode()

    def check_open_mode(self) -> None:
        """With no API keys the service runs open, but only on a loopback address."""
        if self.api_keys:
            return
        if not is_loopback(self.HOST):
            raise SettingsError(
                f"refusing to serve without HBIM_API_KEYS on {self.HOST}: set keys or bind to 127.0.0.1"
            )


def is_loopback(host: str) -> bool:
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _digest(raw: bytes) -> bytes:
    return hashlib.sha256(raw).digest()
