"""The analysis run: read a job's cloud, analyse it, write its exports (the child of
:func:`service.runs.runner.execute`, under the job's address space cap; no HTTP, no store)."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

from service.params import options_from
from service.runs.child import cap_address_space, child_result, oom_message
from service.settings import Settings
from service.store import Job, Store

# Progress is reported to the store at most this often by the child (it is relayed at the
# next heartbeat anyway).
PROGRESS_EVERY_S = 0.2
# The job's progress 0..1: reading is the first step, the analysis runs from ANALYSIS_FROM to
# ANALYSIS_FROM + ANALYSIS_SHARE, the export follows: a rough split of a run's time (the
# analysis dominates), so that a bar moves steadily; not a measurement.
PROGRESS_READ, ANALYSIS_FROM, ANALYSIS_SHARE, PROGRESS_EXPORT = 0.01, 0.05, 0.85, 0.92


def analyse(settings: Settings, job: Job, folder: Path, send) -> None:
    """Read, analyse, export into ``folder``; report progress and the result with ``send``.
    Runs in the forked child, under the job's address space cap."""
    # heavy (scipy, ifcopenshell, pxr): the API process imports this module without them;
    # a worker has them loaded (warm_up) before it forks this child
    from analysis.pipeline import analyze_file
    from service.export import export_all, export_points

    cap_address_space(settings.JOB_MEMORY_MB)
    last = [0.0]

    def progress(stage: str, frac: float) -> None:
        if time.monotonic() - last[0] >= PROGRESS_EVERY_S:
            last[0] = time.monotonic()
            send({"stage": stage, "progress": round(ANALYSIS_FROM + ANALYSIS_SHARE * frac, 3)})

    def work() -> dict:
        params, opts = options_from(job.params)
        send({"stage": "read", "progress": PROGRESS_READ})
        report, prep = analyze_file(job.input_path, params, max_points=settings.MAX_POINTS, progress=progress)
        send({"stage": "export", "progress": PROGRESS_EXPORT})
        points = export_points(prep)
        del prep  # the voxel cloud is not needed beyond the exports' sample
        # the cold print, not a warm Chromium (service.export.pages.devtools): a server runs several jobs,
        # and a browser held through each analysis would add its 0.3-0.5 GB to every job's peak
        paths = export_all(report, folder, opts, points=points)
        return {
            "status": "succeeded",
            "artifacts": sorted(p.name for p in paths.values()),
            "warnings": [asdict(w) for w in report.warnings],
            "tower_id": report.tower_id,
        }

    send({"result": child_result(work, f"job {job.id}", oom_message(settings, "analysis"))})


def work_for(settings: Settings, store: Store, job: Job, folder: Path):
    """The child's work for an analysis job (this plug-in needs nothing from the store)."""
    return lambda send: analyse(settings, job, folder, send)
