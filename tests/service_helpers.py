"""A real server (uvicorn in a subprocess, over loopback) and, for Celery mode, a real
Celery worker with the machine's Redis and PostgreSQL."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import psycopg

BIN = Path(sys.executable).parent
KEYS = {"alice": "alice-secret-1", "bob": "bob-secret-2"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, data_dir: Path, env: dict | None = None, keys: bool = True):
        self.data_dir = data_dir
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "HBIM_LEASE_S": "2",
            "HBIM_WORKERS": "2",
            "HBIM_MAX_ATTEMPTS": "3",
            "HBIM_MAX_UPLOAD_MB": "20",
            **(env or {}),
        }
        if keys:
            self.env["HBIM_API_KEYS"] = ",".join(f"{k}:{v}" for k, v in KEYS.items())
        self.proc = None
        self.log = data_dir / f"server-{self.port}.log"

    def start(self, timeout: float = 60.0) -> "Server":
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.log, "ab")
        self.proc = subprocess.Popen(
            [str(BIN / "hbim-symmetry"), "serve", "--port", str(self.port), "--data-dir", str(self.data_dir)],
            env=self.env,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        end = time.time() + timeout
        while time.time() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited: {self.log.read_text()[-3000:]}")
            try:
                if httpx.get(self.url + "/v1/ready", timeout=2).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        raise RuntimeError(f"server not ready: {self.log.read_text()[-3000:]}")

    def stop(self, sig=signal.SIGTERM) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self._fh.close()

    def client(self, who: str | None = "alice") -> httpx.Client:
        headers = {"Authorization": f"Bearer {KEYS[who]}"} if who else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=60)


def submit(client: httpx.Client, path: Path, params: dict | None = None, name: str | None = None):

    with open(path, "rb") as fh:
        return client.post(
            "/v1/jobs",
            files={"file": (name or path.name, fh, "application/octet-stream")},
            data={"params": json.dumps(params or {})},
        )


def wait(client: httpx.Client, job_id: str, timeout: float = 180.0, kind: str = "jobs") -> dict:
    """The job (or with kind "comparisons" the comparison) once it has ended."""
    end = time.time() + timeout
    while time.time() < end:
        job = client.get(f"/v1/{kind}/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.3)
    raise TimeoutError(f"{kind} {job_id} still {job['status']} after {timeout} s")


class CeleryWorker:
    def __init__(self, env: dict, log: Path):
        self.env, self.log = env, log

    def start(self) -> "CeleryWorker":
        self._fh = open(self.log, "ab")
        self.proc = subprocess.Popen(
            [
                str(BIN / "celery"),
                "-A",
                "service.queue.celery_app",
                "worker",
                "--concurrency",
                "2",
                "--loglevel",
                "WARNING",
                "--without-gossip",
                "--without-mingle",
                "--without-heartbeat",
            ],
            env=self.env,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        return self

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self._fh.close()


def celery_env() -> dict:
    """Broker settings of one test session: its own queue on a Redis database of its own, so
    test sessions running at once (other worktrees) never take each other's tasks."""
    return {"HBIM_BROKER_URL": "redis://127.0.0.1:6379/13", "HBIM_CELERY_QUEUE": f"hbim-test-{uuid.uuid4().hex[:12]}"}


def postgres_database() -> tuple[str, callable]:
    """A fresh database on the machine's PostgreSQL, and its dropper."""

    name = f"hbim_test_{uuid.uuid4().hex[:8]}"
    admin = "postgresql://postgres@127.0.0.1:5432/postgres"
    with psycopg.connect(admin, autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")

    def drop():
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    return f"postgresql://postgres@127.0.0.1:5432/{name}", drop
