"""A real package: the project's sources (what a release holds: analysis/, service/,
ifc_templates/, pyproject.toml, README.md) installed with pip into a fresh virtual environment
outside the checkout. ``pip install .`` gives the command line with every export: it analyses a
synthetic tower and writes every default artifact; ``pip install .[service]`` gives the HTTP
service, whose health answers. pip takes the wheels from its cache (or the registry)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import venv

import httpx
import pytest
from contract import default_artifacts
from helpers import ROOT
from service_helpers import free_port

SOURCES = ("analysis", "service", "ifc_templates", "pyproject.toml", "README.md")
DEFAULT_ARTIFACTS = default_artifacts()
PIP_TIMEOUT_S = 900
# pip byte-compiles every module it installs unless told not to: three quarters of the install
# here (142 s with, 34 s without, the wheels from pip's cache); Python compiles what runs on import
PIP_FLAGS = ("-q", "--disable-pip-version-check", "--no-compile")


def _pip(env_dir, *args):
    res = subprocess.run(
        [str(env_dir / "bin" / "python"), "-m", "pip", "install", *PIP_FLAGS, *args],
        capture_output=True,
        text=True,
        timeout=PIP_TIMEOUT_S,
    )
    assert res.returncode == 0, res.stderr[-3000:]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the fresh environment, the copied sources): pip install . there, outside the checkout."""
    base = tmp_path_factory.mktemp("package")
    src = base / "src"
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
        else:
            shutil.copy(ROOT / name, src / name)
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=True)
    _pip(env_dir, str(src))
    return env_dir, src, base


@pytest.mark.package
def test_pip_install_gives_the_cli_with_every_export(installed):
    env_dir, _, base = installed
    exe = env_dir / "bin" / "hbim-symmetry"
    work = base / "run"
    res = subprocess.run(
        [str(exe), "synth", "--preset", "hexagon", "--out", str(work / "s")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=base,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    res = subprocess.run(
        [str(exe), "analyze", str(work / "s" / "tower.laz"), "--out", str(work / "o"), "--n-sides", "6", "-q"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=base,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    written = {p.name for p in (work / "o").iterdir()}
    assert DEFAULT_ARTIFACTS <= written, sorted(DEFAULT_ARTIFACTS - written)
    # nothing of the checkout was imported: the installed copy ran
    where = subprocess.run(
        [str(env_dir / "bin" / "python"), "-c", "import analysis, service; print(analysis.__file__)"],
        capture_output=True,
        text=True,
        cwd=base,
    )
    assert str(env_dir) in where.stdout and str(ROOT) not in where.stdout


@pytest.mark.package
def test_pip_install_service_gives_a_server_that_answers(installed):
    env_dir, src, base = installed
    _pip(env_dir, f"{src}[service]")
    port = free_port()
    proc = subprocess.Popen(
        [str(env_dir / "bin" / "hbim-symmetry"), "serve", "--port", str(port), "--data-dir", str(base / "data")],
        cwd=base,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        end, answer = time.time() + 120, None
        while time.time() < end and answer is None:
            try:
                answer = httpx.get(f"http://127.0.0.1:{port}/v1/health", timeout=2)
            except httpx.HTTPError:
                assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
                time.sleep(0.5)
        assert answer is not None and answer.status_code == 200 and answer.json()["status"] == "ok"
    finally:
        proc.terminate()
        proc.wait(timeout=30)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
