"""Service benchmark: a 1 GB upload (MB/s, server RSS during it), then status-call latency
(p50, p99) while 2 analyses run. Starts its own server on loopback.

    .venv/bin/python bench/upload.py [--mb 1024]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from dataclasses import replace
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from service_helpers import Server, submit  # noqa: E402

from analysis.simulate import synthetic as sy  # noqa: E402


def body(boundary: str, mb: int, chunk: bytes):
    yield (
        f'--{boundary}\r\nContent-Disposition: form-data; name="params"\r\n\r\n{{}}\r\n'
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.las"\r\n'
        "Content-Type: application/octet-stream\r\n\r\n"
    ).encode()
    yield b"LASF" + chunk[4:]
    for _ in range(mb - 1):
        yield chunk
    yield f"\r\n--{boundary}--\r\n".encode()


def upload(srv: Server, mb: int) -> None:
    """POST an ``mb`` MB upload; print its rate and the server's RSS before and at its peak."""
    proc = psutil.Process(srv.proc.pid)
    samples, stop = [], threading.Event()

    def sample():
        while not stop.is_set():
            samples.append(proc.memory_info().rss)
            time.sleep(0.05)

    base = proc.memory_info().rss
    th = threading.Thread(target=sample, daemon=True)
    th.start()
    boundary = "hbimbenchboundary0123456789"
    with srv.client() as c:
        t = time.perf_counter()
        r = c.post(
            "/v1/jobs",
            content=body(boundary, mb, bytes(1024 * 1024)),
            headers={"Content-Type": f"multipart/form-data; boundary={boundary}"},
            timeout=600,
        )
        dt = time.perf_counter() - t
    stop.set()
    th.join()
    assert r.status_code == 202, r.text
    print(
        f"upload {mb} MB: {dt:.1f} s, {mb / dt:.0f} MB/s; server RSS {base / 2**20:.0f} MB before, "
        f"peak {max(samples) / 2**20:.0f} MB during (+{(max(samples) - base) / 2**20:.0f} MB)"
    )


def status_latency(srv: Server, tmp: Path) -> None:
    """Poll two jobs' status every 20 ms while they run (a dense tower); print p50 and p99."""
    spec, sampling = sy.preset("gediminas")
    cloud = sy.write_cloud(sy.generate(spec, replace(sampling, density=4000.0)).points, tmp / "tower.laz")
    params = {"segment_bounds": spec.bounds.tolist()}
    with srv.client() as c:
        jobs = [submit(c, cloud, params).json()["id"] for _ in range(2)]
        lat = []
        while True:
            t = time.perf_counter()
            states = [c.get(f"/v1/jobs/{j}").json()["status"] for j in jobs]
            lat.append((time.perf_counter() - t) / 2)
            if all(s in ("succeeded", "failed") for s in states):
                break
            time.sleep(0.02)
    lat.sort()
    print(
        f"status calls while 2 jobs ran: n={len(lat)}, p50 {1000 * lat[len(lat) // 2]:.1f} ms, "
        f"p99 {1000 * lat[int(0.99 * (len(lat) - 1))]:.1f} ms; jobs {states}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mb", type=int, default=1024)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="hbim-bench-"))
    env = {"HBIM_MAX_UPLOAD_MB": str(args.mb + 10), "HBIM_WORKERS": "2", "HBIM_LEASE_S": "10"}
    srv = Server(tmp / "srv", env).start()
    try:
        upload(srv, args.mb)
        status_latency(srv, tmp)
    finally:
        srv.stop()


if __name__ == "__main__":
    main()
