"""Where a run's files live under ``DATA_DIR``: the one layout the API, the workers and the
sweep share.

- ``uploads/<id>/input``: the uploaded cloud (``input.part`` while it streams; ``server``
  names the API process receiving it);
- ``jobs/<id>/<generation>/``: one run's artifacts, one folder per lease generation; the
  live one is the generation the store records (generation 0: a job finished before runs had
  generations, its files in ``jobs/<id>/`` itself).
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from service.settings import Settings


def artifacts_dir(settings: Settings, job_id: str) -> Path:
    """The job's folder: one subfolder per run (lease generation), the live one is the
    generation the store records."""
    return settings.DATA_DIR / "jobs" / job_id


def run_dir(settings: Settings, job_id: str, gen: int) -> Path:
    """One run's artifacts. Generation 0 is a job finished before runs had generations: its
    files are in the job's folder itself (every run since has a generation of 1 or more)."""
    folder = artifacts_dir(settings, job_id)
    return folder / str(gen) if gen else folder


def upload_dir(settings: Settings, job_id: str) -> Path:
    return settings.DATA_DIR / "uploads" / job_id


UPLOAD_OWNER = "server"  # uploads/<id>/server: "<host> <pid> <start>" of the API process receiving it


def process_start(pid: int) -> str | None:
    """The kernel's start time of process ``pid`` (clock ticks since boot, /proc/<pid>/stat
    field 22): with the pid, the identity of a process, which a recycled pid does not share."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


def mark_upload(folder: Path) -> None:
    """Say which live process receives the upload in ``folder`` (the sweep's test of an orphan)."""
    pid = os.getpid()
    (folder / UPLOAD_OWNER).write_text(f"{socket.gethostname()} {pid} {process_start(pid)}\n")


def upload_orphaned(folder: Path) -> bool | None:
    """True when the process that received the upload in ``folder`` is gone (this host, pid
    dead or recycled); False when it lives; None when that cannot be told here (another host,
    or no mark)."""
    try:
        host, pid, start = (folder / UPLOAD_OWNER).read_text().split()
    except (OSError, ValueError):
        return None
    if host != socket.gethostname():
        return None
    return process_start(int(pid)) != start
