"""The start-up sweep: files that no job will ever use again, removed and logged.

What a crash can leave in ``DATA_DIR``:

- ``uploads/<id>/`` with no job row: the server died during an upload (or before the row was
  written); ``uploads/<id>/input.part``: the same, mid-stream;
- ``jobs/<id>/`` with no job row: a worker still wrote after the job was deleted;
- ``jobs/<id>/<gen>/`` that is not the job's live run: a worker died (or was fenced) during
  its analysis or export; ``jobs/<id>.tmp-<pid>``: the same, in the layout of the first version.

An orphan upload whose receiving API process (its ``server`` mark) is gone from this host goes
at once, whatever its age (a SIGTERM mid-upload leaves none for an hour). Everything else only
when older than the lease (no write for ``LEASE_S``): an upload in progress on another node,
or a run in progress, writes more often than that.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path

from service.runs.layout import upload_orphaned
from service.settings import Settings
from service.store import Store

logger = logging.getLogger(__name__)


def _newest_mtime(path: Path) -> float:
    """The latest modification time of ``path`` or anything directly inside it."""
    try:
        times = [path.stat().st_mtime]
        if path.is_dir():
            times += [p.stat().st_mtime for p in path.iterdir()]
    except OSError:
        return time.time()  # vanished meanwhile: leave it
    return max(times)


def _stale(settings: Settings, store: Store) -> list[Path]:
    """The paths the sweep removes (see the module docstring)."""
    jobs = store.files_of()
    out: list[Path] = []
    uploads = settings.DATA_DIR / "uploads"
    if uploads.is_dir():
        out += [p for p in uploads.iterdir() if p.name not in jobs]
    runs = settings.DATA_DIR / "jobs"
    if runs.is_dir():
        for p in runs.iterdir():
            if ".tmp-" in p.name or p.name not in jobs:
                out.append(p)
                continue
            status, gen = jobs[p.name]
            if gen == 0 and status == "succeeded":
                continue  # finished before runs had generations: its files are the folder itself
            live = str(gen) if status in ("running", "succeeded") else None
            out += [run for run in p.iterdir() if run.name != live]
    return out


def sweep(settings: Settings, store: Store, *, older_than_s: float | None = None) -> list[Path]:
    """Remove orphan uploads and temporary run folders older than the lease; log each and
    return them."""
    age = settings.LEASE_S if older_than_s is None else older_than_s
    cutoff = time.time() - age
    removed = []
    for path in _stale(settings, store):
        dead_upload = path.parent.name == "uploads" and upload_orphaned(path) is True
        if not dead_upload and _newest_mtime(path) > cutoff:
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
        logger.warning("sweep: removed %s (no job uses it)", path.relative_to(settings.DATA_DIR))
    if removed:
        logger.warning("sweep: removed %d orphan upload(s) and temporary file(s) older than %.0f s", len(removed), age)
    return removed
