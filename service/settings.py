"""One settings object, from the environment (prefix HBIM_); names carry their units."""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
from functools import cached_property
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="HBIM_", extra="ignore")

    DATA_DIR: Path = Field(Path("data"), description="uploads, artifacts and (by default) the SQLite job store")
    DATABASE_URL: str | None = Field(None, description="sqlite:///path or postgresql://...; default sqlite in DATA_DIR")
    QUEUE: str = Field("local", pattern="^(local|celery)$", description="local worker processes, or celery")
    BROKER_URL: str = Field("redis://127.0.0.1:6379/0", description="Celery broker (HBIM_QUEUE=celery)")
    API_KEYS: str = Field("", description="name:secret,name:secret; empty: open, loopback only")
    MAX_UPLOAD_MB: int = Field(2048, ge=1)
    JOB_TIMEOUT_S: int = Field(1800, ge=5)
    MAX_ATTEMPTS: int = Field(3, ge=1, description="a job whose worker dies is retried up to this many runs in all")
    LEASE_S: float = Field(15.0, ge=1.0, description="a running job's lease; its worker renews it every LEASE_S/3")
    WORKERS: int = Field(0, ge=0, description="local worker processes; 0 = as many as cores")
    HOST: str = "127.0.0.1"
    PORT: int = 8000

    @cached_property
    def database_url(self) -> str:
        return self.DATABASE_URL or f"sqlite:///{(self.DATA_DIR / 'jobs.db').resolve()}"

    @cached_property
    def api_keys(self) -> dict[str, str]:
        """sha256(secret) -> key name (secrets are never kept in clear)."""
        out = {}
        for item in filter(None, (s.strip() for s in self.API_KEYS.split(","))):
            name, sep, secret = item.partition(":")
            if not sep or not name or not secret:
                raise ValueError("HBIM_API_KEYS must be name:secret,name:secret")
            out[hashlib.sha256(secret.encode()).hexdigest()] = name
        return out

    def owner_of(self, secret: str | None) -> str | None:
        """The key name for a bearer secret, compared in constant time; None if unknown."""
        if not self.api_keys:
            return "anonymous"
        if not secret:
            return None
        digest = hashlib.sha256(secret.encode()).hexdigest()
        for known, name in self.api_keys.items():
            if hmac.compare_digest(known, digest):
                return name
        return None

    @property
    def worker_count(self) -> int:
        import os

        return self.WORKERS or (os.cpu_count() or 1)

    def check_open_mode(self) -> None:
        """With no API keys the service runs open, but only on a loopback address."""
        if self.api_keys:
            return
        host = self.HOST
        if host == "localhost":
            return
        try:
            if ipaddress.ip_address(host).is_loopback:
                return
        except ValueError:
            pass
        raise SystemExit(f"refusing to serve without HBIM_API_KEYS on {host}: set keys or bind to 127.0.0.1")
