"""The service path against the CLI: the same LAZ analysed by ``hbim-symmetry
analyze`` and as a job of a local server (one worker), alternately, ``--runs`` times each.

The job's time is from the POST of the upload to the status ``succeeded`` (polled every
50 ms), the CLI's the process's wall time, imports included. Uses the bench's 10M cloud
(``bench/analysis.py`` writes it) unless ``--cloud`` is given.

    .venv/bin/python bench/job.py [--cloud bench/out/tower_denser_10M.laz] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from service_helpers import Server, submit  # noqa: E402

POLL_S = 0.05  # the status poll: the job's time is known to this


def cli_seconds(cloud: Path, bounds: str) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        subprocess.run(
            [
                str(Path(sys.executable).with_name("hbim-symmetry")),
                "analyze",
                str(cloud),
                "--out",
                tmp,
                "-q",
                "--segment-bounds",
                bounds,
            ],
            check=True,
        )
        return time.perf_counter() - t


def job_seconds(srv: Server, cloud: Path, bounds: list[float]) -> float:
    with srv.client() as c:
        t = time.perf_counter()
        r = submit(c, cloud, {"segment_bounds": bounds})
        assert r.status_code == 202, r.text
        job = r.json()
        while job["status"] in ("queued", "running"):
            time.sleep(POLL_S)
            job = c.get(f"/v1/jobs/{job['id']}").json()
        took = time.perf_counter() - t
        assert job["status"] == "succeeded", job
        return took


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cloud", default=str(ROOT / "bench" / "out" / "tower_denser_10M.laz"))
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    cloud = Path(args.cloud)
    bounds = json.loads(cloud.with_suffix(".json").read_text())["bounds"]
    text = ",".join(f"{z:.3f}" for z in bounds)
    mb = cloud.stat().st_size / 2**20
    srv = Server(
        Path(tempfile.mkdtemp(prefix="hbim-bench-job-")), {"HBIM_WORKERS": "1", "HBIM_MAX_UPLOAD_MB": str(int(mb) + 10)}
    ).start()
    try:
        cli, job = [], []
        for _ in range(args.runs):
            cli.append(cli_seconds(cloud, text))
            job.append(job_seconds(srv, cloud, bounds))
    finally:
        srv.stop()
    print(
        f"{cloud.name} ({mb:.0f} MB): CLI {' '.join(f'{t:.2f}' for t in cli)} s (best {min(cli):.2f}); "
        f"job {' '.join(f'{t:.2f}' for t in job)} s (best {min(job):.2f}); job - CLI {min(job) - min(cli):+.2f} s"
    )


if __name__ == "__main__":
    main()
