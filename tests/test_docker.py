"""docker/: the compose file is accepted by docker compose (or the standalone docker-compose),
and the image copies what exists. (No Docker engine runs here: the image is not built.)"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import yaml
from helpers import ROOT


def _compose() -> list[str]:
    if shutil.which("docker") and subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    exe = shutil.which("docker-compose")
    assert exe, "neither `docker compose` nor `docker-compose` is installed: run `make setup`"
    return [exe]


def _config(env: dict) -> subprocess.CompletedProcess:
    """``docker compose config`` of docker/compose.yaml under ``env``."""
    return subprocess.run(
        [*_compose(), "-f", str(ROOT / "docker" / "compose.yaml"), "config"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_compose_config_is_accepted():
    res = _config({**os.environ, "HBIM_API_KEYS": "alice:secret"})
    assert res.returncode == 0, res.stderr
    cfg = yaml.safe_load(res.stdout)
    assert {"api", "worker", "redis", "postgres"} <= set(cfg["services"])
    for svc in ("api", "worker"):
        e = cfg["services"][svc]["environment"]
        assert e["HBIM_QUEUE"] == "celery" and e["HBIM_DATABASE_URL"].startswith("postgresql://")
        assert any(str(v).endswith(":/data") or "/data" in str(v) for v in cfg["services"][svc]["volumes"])


def test_compose_needs_api_keys():
    res = _config({k: v for k, v in os.environ.items() if k != "HBIM_API_KEYS"})
    assert res.returncode != 0 and "HBIM_API_KEYS" in (res.stderr + res.stdout)


def test_dockerfile_copies_existing_paths():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    for src in re.findall(r"^COPY (.+) \S+$", text, flags=re.M):
        for part in src.split():
            assert (ROOT / part).exists(), part
