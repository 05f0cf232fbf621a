"""The work of one comparison job, as a worker runs it: no HTTP here.

A comparison is a job of kind ``comparison`` whose inputs are two succeeded analyses of the
same owner (``ref_a``, ``ref_b``). The lease holder (:func:`service.runs.runner.execute`) finds their
report and cloud files in the store and hands only paths to the forked child, which runs
:func:`compare_files`, the one comparison routine (``hbim-symmetry compare`` runs it too):
differences with sigmas and significance, registration, M3C2 and C2C of the two uploads, and
the comparison's files. The analyses cannot be deleted while the comparison exists (the store
refuses), so the paths stay valid.
"""

from __future__ import annotations

import json
import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from analysis.compare.params import MIN_PATCH_M2, THRESHOLD_M
from analysis.errors import InputError
from service.runs.child import cap_address_space, child_result, oom_message
from service.runs.layout import run_dir
from service.settings import Settings
from service.store import Job, Store

logger = logging.getLogger(__name__)
PROGRESS = {"reports": 0.05, "clouds": 0.2, "distances": 0.5, "export": 0.85}


@dataclass(frozen=True)
class Side:
    """One analysis of a comparison: how the pages name it, its report.json and (to measure
    the clouds) its input file; ``job_id`` when it is a job of the store."""

    label: str
    report: Path
    cloud: Path | None = None
    job_id: str | None = None


def compare_files(
    a: Side, b: Side, folder: Path, *, threshold_m: float = THRESHOLD_M, min_patch_m2: float = MIN_PATCH_M2, send=None
) -> dict[str, Path]:
    """THE comparison of two analyses' files (the job's and ``hbim-symmetry compare``'s):
    differences B - A with sigmas and flags; with both clouds, the registration, M3C2, the
    patches and the C2C statistics (:func:`analysis.compare.clouds.compare_clouds`, each cloud
    read through its own analysis's voxel grid and roi); the files written into ``folder``
    (:func:`service.export.pages.comparison.write_comparison`). ``send`` gets the progress."""
    from analysis.compare.c2c import analysis_cloud
    from analysis.compare.clouds import compare_clouds
    from analysis.compare.differences import compare
    from analysis.results import Report
    from service.export.pages.comparison import write_comparison  # matplotlib: only when writing

    send = send or (lambda message: None)
    send({"stage": "reports", "progress": PROGRESS["reports"]})
    ra, rb = (Report.from_dict(json.loads(s.report.read_text())) for s in (a, b))
    cmp = compare(ra, rb)
    clouds = None
    if a.cloud is not None and b.cloud is not None:
        send({"stage": "clouds", "progress": PROGRESS["clouds"]})
        with ThreadPoolExecutor(2) as pool:  # the decoders and the grid's merge overlap: 6.9 -> 5.9 s at 10M
            pa, pb = pool.map(analysis_cloud, (a.cloud, b.cloud), (ra, rb))
        send({"stage": "distances", "progress": PROGRESS["distances"]})
        t = time.monotonic()
        clouds = compare_clouds(pa, ra, pb, rb, threshold_m=threshold_m, min_patch_m2=min_patch_m2)
        del pa, pb
        logger.info("comparison: %d core points in %.1f s", len(clouds.distances.distance), time.monotonic() - t)
        cmp = replace(cmp, cloud_to_cloud=clouds.c2c.stats)
    if a.job_id and b.job_id:
        cmp = replace(cmp, meta={"a": a.job_id, "b": b.job_id})
    send({"stage": "export", "progress": PROGRESS["export"]})
    return write_comparison(cmp, folder, labels=(a.label, b.label), clouds=clouds, report_a=ra)


def sides(settings: Settings, store: Store, job: Job) -> tuple[Side, Side] | str:
    """The two analyses' files, or the reason they are not there (the comparison fails)."""
    out = []
    for ref in (job.ref_a, job.ref_b):
        j = store.get(ref, job.owner, kind="analysis") if ref else None
        if j is None:
            return f"the analysis {ref} is gone"
        if j.status != "succeeded":
            return f"the analysis {ref} {j.status}" + (f" ({j.error_code}: {j.error_message})" if j.error_code else "")
        out.append(
            Side(
                f"{j.filename} ({j.id})", run_dir(settings, j.id, j.lease_gen) / "report.json", Path(j.input_path), j.id
            )
        )
    return out[0], out[1]


def run_comparison(settings: Settings, job: Job, pair: tuple[Side, Side] | str, folder: Path, send) -> None:
    """Compare, measure, write into ``folder``; report progress and the result with ``send``.
    Runs in the forked child, under the job's address space cap."""
    cap_address_space(settings.JOB_MEMORY_MB)

    def work() -> dict:
        if isinstance(pair, str):
            raise InputError(pair)
        names = _compare(settings, job, pair, folder, send)
        return {"status": "succeeded", "artifacts": sorted(names), "warnings": []}

    send({"result": child_result(work, f"comparison {job.id}", oom_message(settings, "comparison"))})


def work_for(settings: Settings, store: Store, job: Job, folder: Path):
    """The child's work for a comparison job: its two analyses' files are found now, in the
    lease holder."""
    pair = sides(settings, store, job)
    return lambda send: run_comparison(settings, job, pair, folder, send)


def _compare(settings: Settings, job: Job, pair: tuple[Side, Side], folder: Path, send) -> list[str]:
    paths = compare_files(
        *pair,
        folder,
        threshold_m=float(job.params["threshold_m"]),
        min_patch_m2=float(job.params.get("min_patch_m2", MIN_PATCH_M2)),
        send=send,
    )
    return [p.name for p in paths.values()]
