"""``hbim-symmetry submit``: upload a cloud to a server, follow the job, download its files
(the API's own client, with progress bars)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from service.cli.options import add_cli_options, cli_values
from service.cli.progress import BAR_FORMAT
from service.params import job_params
from service.store import ACTIVE

# bytes read from the cloud per request body chunk, and the job's polling period
UPLOAD_CHUNK = 1 << 20
POLL_S = 0.5
# a server that does not answer within CONNECT_S is down; a download or an upload's answer
# may take READ_S (a large file on a slow link)
CONNECT_S, READ_S = 60.0, 600.0


def run(args) -> int:
    import httpx  # the client's stack: only for submit

    given = cli_values(args)
    checked = job_params(given)  # the server's answer to bad parameters, before any upload
    params = {k: checked[k] for k in given}
    headers = {"Authorization": f"Bearer {args.api_key}"} if args.api_key else {}
    server = args.server.rstrip("/")
    with httpx.Client(base_url=server, headers=headers, timeout=httpx.Timeout(CONNECT_S, read=READ_S)) as client:
        r = _upload(client, Path(args.cloud), params, args.quiet)
        if r.status_code != 202:
            body = r.json().get("detail", r.text) if r.headers.get("content-type", "").endswith("json") else r.text
            print(f"hbim-symmetry: error: {r.status_code} {body}", file=sys.stderr)
            return 2 if 400 <= r.status_code < 500 else 1
        job = r.json()
        print(f"job {job['id']} queued ({server}{r.headers.get('location', '')})")
        if not args.wait:
            return 0
        job = _follow(client, job, args.quiet)
        for w in job.get("warnings") or ():
            print(f"hbim-symmetry: warning: {w['code']}: {w['message']}", file=sys.stderr)
        if job["status"] != "succeeded":
            err = job.get("error") or {}
            print(f"hbim-symmetry: job {job['status']}: {err.get('code')}: {err.get('message')}", file=sys.stderr)
            return 2 if job["status"] == "failed" and err.get("code") != "internal_error" else 1
        if args.out:
            _download(client, job, Path(args.out))
    return 0


def _upload(client, path: Path, params: dict, quiet: bool):
    """POST the cloud and its parameters, with a progress bar of the bytes sent."""
    from tqdm import tqdm

    with (
        open(path, "rb") as fh,
        tqdm(
            total=path.stat().st_size, unit="B", unit_scale=True, desc="upload", file=sys.stderr, disable=quiet
        ) as bar,
    ):

        class _Reader:
            def read(self, n=-1):
                data = fh.read(UPLOAD_CHUNK if n is None or n < 0 else n)
                bar.update(len(data))
                return data

        return client.post(
            "/v1/jobs",
            files={"file": (path.name, _Reader(), "application/octet-stream")},
            data={"params": json.dumps(params)},
        )


def _follow(client, job: dict, quiet: bool) -> dict:
    """Poll the job until it ends, with a progress bar of its stages."""
    from tqdm import tqdm

    with tqdm(total=100, unit="%", desc="analysis", file=sys.stderr, disable=quiet, bar_format=BAR_FORMAT) as bar:
        while job["status"] in ACTIVE:
            time.sleep(POLL_S)
            job = client.get(f"/v1/jobs/{job['id']}").json()
            bar.set_description_str(job.get("stage") or job["status"])
            bar.n = round(100 * job["progress"])
            bar.refresh()
    return job


def _download(client, job: dict, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for name in job["artifacts"]:
        with client.stream("GET", f"/v1/jobs/{job['id']}/artifacts/{name}") as resp:
            resp.raise_for_status()
            with open(out / name, "wb") as fh:
                for chunk in resp.iter_bytes():
                    fh.write(chunk)
        print(f"{name:>20}: {out / name}")


def add(sub) -> None:
    u = sub.add_parser("submit", help="upload a cloud to a server, wait, download the outputs")
    u.add_argument("cloud")
    u.add_argument("--server", default="http://127.0.0.1:8000")
    u.add_argument("--api-key", default=None, help="bearer secret (or none for an open server)")
    u.add_argument("--wait", action="store_true", help="wait for the job to end")
    u.add_argument("--out", default=None, help="download the artifacts here (with --wait)")
    u.add_argument("-q", "--quiet", action="store_true")
    add_cli_options(u)
    u.set_defaults(func=run)
