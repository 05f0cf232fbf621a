"""The work of one comparison job (issue 11), as a worker runs it: no HTTP here.

A comparison is a job of kind ``comparison`` whose inputs are two succeeded analyses of the
same owner (``ref_a``, ``ref_b``). The lease holder (:func:`service.jobs.execute`) finds their
report and cloud files in the store and hands only paths to the forked child, which compares
the reports (:func:`analysis.compare.compare`: differences with sigmas and significance),
measures the cloud-to-cloud distances on capped samples of the two uploads, and writes the
comparison's files (:func:`service.export.comparison.write_comparison`). The analyses cannot
be deleted while the comparison exists (the store refuses), so the paths stay valid.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

from analysis.errors import InputError
from service.params import options_from
from service.proc import cap_address_space
from service.settings import Settings
from service.store import Job, Store

logger = logging.getLogger(__name__)
# the cloud-to-cloud distances are measured from at most this many points of the sparser
# cloud (a seeded sample; the denser one is sampled to the sparser's whole count, spec 15):
# the queries take ~1 s, the statistics move by < 1 % against all points, and a PCSE map of
# 0.1 m cells on a 40 m x 20 m tower gets ~2 points per cell
C2C_MAX_POINTS = 200_000
C2C_SEED = 0
PROGRESS = {"reports": 0.05, "clouds": 0.2, "distances": 0.6, "export": 0.85}


@dataclass(frozen=True)
class Side:
    """One analysis of a comparison: its id, the upload's name, its report.json and cloud."""

    job_id: str
    filename: str
    report: Path
    cloud: Path
    voxel_size: float = 0.0  # the analysis's grid and roi, which the distances read the cloud with
    roi: object = None


def sides(settings: Settings, store: Store, job: Job) -> tuple[Side, Side] | str:
    """The two analyses' files, or the reason they are not there (the comparison fails)."""
    from service.jobs import run_dir

    out = []
    for ref in (job.ref_a, job.ref_b):
        j = store.get(ref, job.owner, kind="analysis") if ref else None
        if j is None:
            return f"the analysis {ref} is gone"
        if j.status != "succeeded":
            return f"the analysis {ref} {j.status}" + (f" ({j.error_code}: {j.error_message})" if j.error_code else "")
        params, _ = options_from(j.params)
        out.append(Side(j.id, j.filename, run_dir(settings, j.id, j.lease_gen) / "report.json", Path(j.input_path),
                        params.voxel_size, params.roi))
    return out[0], out[1]


def run_comparison(settings: Settings, job: Job, pair: tuple[Side, Side] | str, folder: Path, send) -> None:
    """Compare, measure, write into ``folder``; report progress and the result with ``send``.
    Runs in the forked child, under the job's address space cap."""
    from service.jobs import oom_message, child_result  # the job module imports this one lazily: no cycle

    cap_address_space(settings.JOB_MEMORY_MB)

    def work() -> dict:
        if isinstance(pair, str):
            raise InputError(pair)
        names = _compare(settings, job, pair, folder, send)
        return {"status": "succeeded", "artifacts": sorted(names), "warnings": []}

    send({"result": child_result(work, f"comparison {job.id}", oom_message(settings, "comparison"))})


def _compare(settings: Settings, job: Job, pair: tuple[Side, Side], folder: Path, send) -> list[str]:
    from analysis.compare import c2c_cloud, cloud_to_cloud, compare
    from analysis.results import Report
    from service.export.comparison import write_comparison

    a, b = pair
    send({"stage": "reports", "progress": PROGRESS["reports"]})
    ra, rb = (Report.from_dict(json.loads(s.report.read_text())) for s in pair)
    cmp = compare(ra, rb)
    send({"stage": "clouds", "progress": PROGRESS["clouds"]})
    pa, pb = (c2c_cloud(s.cloud, s.voxel_size, s.roi) for s in pair)
    send({"stage": "distances", "progress": PROGRESS["distances"]})
    t = time.monotonic()
    c2c = cloud_to_cloud(pa, ra, pb, rb, threshold_m=float(job.params["threshold_m"]), seed=C2C_SEED,
                         max_points=C2C_MAX_POINTS)
    logger.info("comparison %s: distances of %d points in %.1f s", job.id, len(c2c.points), time.monotonic() - t)
    cmp = replace(cmp, cloud_to_cloud=c2c.stats, meta={"a": a.job_id, "b": b.job_id})
    send({"stage": "export", "progress": PROGRESS["export"]})
    paths = write_comparison(cmp, folder, labels=(f"{a.filename} ({a.job_id})", f"{b.filename} ({b.job_id})"),
                             c2c=c2c, sparse_report=ra if c2c.source == "a" else rb)
    return [p.name for p in paths.values()]
