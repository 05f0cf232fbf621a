"""Fair and bounded under load (issue 19), against a real server on loopback (one local
worker, two keys), each test reproducing one defect as a client would:

- a 150 MB JSON body without a key is refused at its headers, and with a key at 64 KiB,
  with the API's memory flat and /v1/health answering throughout;
- 48 concurrent history.html and 48 comparison.html from one key leave health and another
  key's listing fast (the page is drawn once and served from disk);
- viewer pages are served from the worker's file, not built per request, and the memory 400
  stalled viewers took is given back once they close;
- requests without a valid key are bounded per client address (429 at the edge);
- 1000 requests over 100 short-lived threads leave the open files flat;
- one worker, key A's 10 queued jobs: key B's job starts before A's third;
- a tower_id with a slash is refused with a 422 that names it.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from service_helpers import KEYS, Server, submit, wait

from analysis.simulate import synthetic as sy
from service.api.edge import RateLimiter
from service.api.memory import TRIM_EVERY_S

TOWER = "fair-tower"
PARAMS = {"n_sides": 6, "tower_id": TOWER, "datasheet_pdf": "off"}


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


PROBE_DIR = Path(__file__).parent / "probe"  # the server's heap count on a signal (tests/probe/sitecustomize.py)


def _objects(srv) -> int:
    """How many objects the server's Python heap tracks, after a full collection."""
    probe = Path(srv.env["HBIM_TEST_PROBE"])
    probe.unlink(missing_ok=True)
    os.kill(srv.proc.pid, signal.SIGUSR1)
    end = time.time() + 10
    while not probe.exists():
        assert time.time() < end, "the server wrote no heap count"
        time.sleep(0.05)
    return json.loads(probe.read_text())["objects"]


def _cloud(tmp: Path, name: str, seed: int) -> Path:
    spec = sy.preset("hexagon")[0]
    return sy.write_cloud(sy.generate(spec, sy.Sampling.als(density=250.0, seed=seed)).points, tmp / f"{name}.laz")


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fair")
    env = {
        "HBIM_WORKERS": "1",
        "HBIM_REQUESTS_PER_MINUTE_PER_KEY": "100000",
        "HBIM_REQUESTS_PER_MINUTE_WITHOUT_KEY": "600",
    }
    env |= {"PYTHONPATH": str(PROBE_DIR), "HBIM_TEST_PROBE": str(tmp / "heap.json")}
    server = Server(tmp / "data", env).start()
    server.clouds = {name: _cloud(tmp, name, seed) for name, seed in (("e1", 7), ("e2", 8))}
    bounds = [float(z) for z in sy.preset("hexagon")[0].bounds]
    with server.client("alice") as c:
        ids = [submit(c, server.clouds[n], {**PARAMS, "segment_bounds": bounds}).json()["id"] for n in ("e1", "e2")]
        assert all(wait(c, i)["status"] == "succeeded" for i in ids)
        cmp = c.post("/v1/comparisons", json={"a": ids[0], "b": ids[1]}).json()
        assert wait(c, cmp["id"], kind="comparisons")["status"] == "succeeded"
    server.jobs, server.comparison, server.bounds = ids, cmp["id"], bounds
    yield server
    server.stop()


_POLLER = """
import gc, json, sys, threading, time
import httpx
gc.disable()  # a measuring process of a few objects: no collector pause in its timings
base, specs = sys.argv[1], json.loads(sys.argv[2])
stop, times = threading.Event(), [[] for _ in specs]
def run(i, url, key):
    with httpx.Client(base_url=base, headers={"Authorization": "Bearer " + key} if key else {}, timeout=60) as c:
        while not stop.is_set():
            t = time.perf_counter()
            code = c.get(url).status_code
            times[i].append((time.perf_counter() - t, code))
            time.sleep(0.02)
threads = [threading.Thread(target=run, args=(i, *spec)) for i, spec in enumerate(specs)]
for t in threads:
    t.start()
while not all(times):
    if not all(t.is_alive() for t in threads):
        sys.exit("a poller ended before its first answer")
    time.sleep(0.01)
print("polling", flush=True)
sys.stdin.read()  # until the test closes it
stop.set()
for t in threads:
    t.join()
print(json.dumps(times))
"""


class Poller:
    """GET each (url, key name or None) every 20 ms while the block runs, from a process of its
    own: ``.times[i]``, the latencies (s) of the i-th. Not from the test's own process: its
    collector's pauses over the suite's heap (0.16 s measured, a gen-2 collection during the
    load) and its other threads would be timed as the server's."""

    def __init__(self, srv, *specs: tuple[str, str | None]):
        self.srv, self.specs = srv, [(url, KEYS[who] if who else None) for url, who in specs]

    def __enter__(self):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _POLLER, self.srv.url, json.dumps(self.specs)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        if self.proc.stdout.readline().strip() != "polling":
            self.proc.kill()
            raise AssertionError(f"the pollers did not start: {self.proc.communicate()}")
        return self

    def __exit__(self, *exc):
        out, _ = self.proc.communicate("", timeout=120)
        answers = json.loads(out)
        codes = {code for each in answers for _, code in each}
        assert codes <= {200, 304, 429}, codes
        self.times = [[t for t, _ in each] for each in answers]

    def p99(self, i: int) -> float:
        # inclusive: a p99 of fewer than 100 samples is interpolated between them, never beyond the slowest
        times = self.times[i]
        return statistics.quantiles(times, n=100, method="inclusive")[98] if len(times) >= 2 else times[0]


# One client for every request (one connection each, all at once): an httpx.Client builds an
# SSL context, 43 ms of a core here, and a client per request spent 4 s of the loader's CPU
# during the load, on a machine of 2 cores, which the pollers then timed as the server's.
_LOADER = """
import json, sys
from concurrent.futures import ThreadPoolExecutor
import httpx
base, key, urls = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
limits = httpx.Limits(max_connections=len(urls), max_keepalive_connections=len(urls))
with httpx.Client(base_url=base, headers={"Authorization": "Bearer " + key}, timeout=120, limits=limits) as c:
    def get(u):
        r = c.get(u)
        return r.status_code, r.headers.get("etag")
    with ThreadPoolExecutor(len(urls)) as pool:
        print(json.dumps(list(pool.map(get, urls))))
"""


def _load_elsewhere(srv, who: str, urls: list[str]) -> list[tuple[int, str | None]]:
    """GET every URL at once from another process: [(status, etag)] in order. The load's client
    threads would otherwise share the pollers' interpreter, and the pollers would measure their
    own GIL waits (p99 0.3-1.3 s here) instead of the server (0.04-0.06 s)."""
    out = subprocess.run(
        [sys.executable, "-c", _LOADER, srv.url, KEYS[who], json.dumps(urls)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return [tuple(a) for a in json.loads(out.stdout)]


def _raw_post(srv, path: str, headers: dict, body_mb: float) -> tuple[float, bytes]:
    """POST with a declared body of ``body_mb`` MB sent as fast as the socket takes it, until
    the server answers: (seconds to the first byte of the answer, the status line)."""
    sock = socket.create_connection(("127.0.0.1", srv.port), timeout=10)
    size = int(body_mb * 2**20)
    head = f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Length: {size}\r\n"
    head += "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"
    t = time.perf_counter()
    sock.sendall(head.encode())
    sock.setblocking(False)
    chunk, sent, answer = b"[" + b"1," * 32767, 0, b""
    while sent < size and not answer:
        try:
            sent += sock.send(chunk)
        except (BlockingIOError, BrokenPipeError, ConnectionResetError):
            pass
        try:
            answer = sock.recv(4096)
        except BlockingIOError:
            pass
    took = time.perf_counter() - t
    sock.close()
    return took, answer.split(b"\r\n", 1)[0]


def test_a_huge_json_body_is_refused_before_it_is_read(srv):
    pid = srv.proc.pid
    before = _rss_mb(pid)
    with Poller(srv, ("/v1/health", None)) as health:
        took, status = _raw_post(srv, "/v1/comparisons", {}, 150)
        assert b" 401 " in status and took < 0.1, (status, took)
        took, status = _raw_post(srv, "/v1/comparisons", {"Authorization": f"Bearer {KEYS['alice']}"}, 150)
        assert b" 413 " in status and took < 0.1, (status, took)
        # a body without a declared length: cut at 64 KiB
        with srv.client("alice") as c:
            r = c.post(
                "/v1/comparisons", content=iter([b" " * 65536, b"{}"]), headers={"Content-Type": "application/json"}
            )
            assert r.status_code == 413 and "65536 bytes" in r.json()["detail"]
    assert _rss_mb(pid) - before < 20
    assert max(health.times[0]) < 0.2, max(health.times[0])


def test_pages_under_load_leave_the_api_responsive(srv):
    history = f"/v1/towers/{TOWER}/history.html"
    comparison = f"/v1/comparisons/{srv.comparison}/artifacts/comparison.html"
    with srv.client("alice") as c:
        first = c.get(history)
        assert first.status_code == 200 and f'id="fig-map-{srv.jobs[1]}"' in first.text
        etag = first.headers["etag"]
        assert c.get(history, headers={"If-None-Match": etag}).status_code == 304
    with Poller(srv, ("/v1/health", None), ("/v1/jobs", "bob")) as polls:
        answers = _load_elsewhere(srv, "alice", urls := [history, comparison] * 48)
    assert all(code == 200 for code, _ in answers), {code for code, _ in answers}
    assert {e for u, (_, e) in zip(urls, answers, strict=True) if u == history} == {etag}
    assert polls.p99(0) < 0.2 and polls.p99(1) < 0.3, (polls.p99(0), polls.p99(1))


VIEWER_WAVES = 4  # of 400 stalled viewers, after one that warms the file pool's threads: the first
# sets the heap's count, the next three must not grow it
# What a wave may leave resident once its clients have closed and the trimmer has run
# (service.api.memory): measured +0.8..+2.6 MB over the warm server's (3 waves, 5 runs; +2..+7
# with the trim but without its collection first).
VIEWER_LEFT_MB = 5.0
# How long a test waits for the server to settle after its clients closed (the trimmer
# looks every TRIM_EVERY_S and trims after a quiet one)
SETTLE_S = 10 * TRIM_EVERY_S


def _stalled_viewers(srv, count: int) -> list[socket.socket]:
    """``count`` clients that ask for the viewer page and never read."""
    socks = []
    for _ in range(count):
        s = socket.create_connection(("127.0.0.1", srv.port))
        s.sendall(
            f"GET /v1/jobs/{srv.jobs[0]}/viewer HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {KEYS['alice']}"
            "\r\n\r\n".encode()
        )
        socks.append(s)
    return socks


def _settled(measure, at_most: float, wait_s: float = SETTLE_S) -> float:
    """``measure()`` once it is at most ``at_most``, or after ``wait_s``: what the server holds
    once it has ended the requests of the clients that closed (on a loaded machine, seconds
    after they closed) and, for memory, once the trimmer has had its quiet period."""
    end = time.time() + wait_s
    while (value := measure()) > at_most and time.time() < end:
        time.sleep(0.25)
    return value


def _wave(srv) -> float:
    """400 stalled viewers, then closed: how much the API grew while they were held (MB)."""
    pid = srv.proc.pid
    before, fds = _rss_mb(pid), _fds(pid)
    socks = _stalled_viewers(srv, 400)
    time.sleep(1.0)
    grown = _rss_mb(pid) - before
    for s in socks:
        s.close()
    _settled(lambda: _fds(pid), fds + 5)  # the server has closed them too
    with srv.client("alice") as c:  # the key's lanes are free again
        assert c.get(f"/v1/jobs/{srv.jobs[0]}", timeout=5).status_code == 200
    return grown


def test_viewer_pages_are_files_not_request_work(srv):
    """Each wave of 400 clients that never read grows the API by less than 50 MB (measured:
    13-23 MB; without the lanes 48), and gives it back once they close: the resident size
    returns to the warm server's (the first wave starts the file pool's 40 threads, ~8 MB
    kept for the next), and the Python heap holds as many objects after the last wave as
    after the first (a leak of one object per client would add 1200; seven waves: +122 of
    88,130). Without the trimmer the RSS kept the allocator's high-water mark, 12-14 MB after a
    wave, and crept by 0.5-6 MB a wave."""
    pid = srv.proc.pid
    url = f"{srv.url}/v1/jobs/{srv.jobs[0]}/viewer"
    with srv.client("alice") as c:
        page = c.get(url)
        assert page.status_code == 200 and "script-src" in page.headers["content-security-policy"]
        size = len(page.content)
    assert _wave(srv) < 50, size
    time.sleep(3 * TRIM_EVERY_S)  # a quiet period of the trimmer's after its next look, and one more
    warm, heap = _rss_mb(pid), []
    left = []
    for _ in range(VIEWER_WAVES):
        assert _wave(srv) < 50, size
        left.append(_settled(lambda: _rss_mb(pid), warm + VIEWER_LEFT_MB) - warm)
        heap.append(_objects(srv))
    assert max(left) < VIEWER_LEFT_MB, (warm, left)
    # fewer than one object per client of one wave (the count after the warm-up wave itself ran
    # 300-475 under the next ones' once in a fresh-clone run, the later ones flat; cause not found)
    assert max(heap[1:]) - heap[0] < 400, heap


def test_short_lived_threads_leave_the_open_files_flat(srv):
    pid = srv.proc.pid
    before = _fds(pid)

    def burst(_):
        with srv.client("alice") as c:
            for _ in range(10):
                assert c.get(f"/v1/jobs/{srv.jobs[0]}").status_code == 200

    for _ in range(10):
        threads = [threading.Thread(target=burst, args=(k,)) for k in range(10)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert _settled(lambda: _fds(pid), before + 5) - before <= 5, (before, _fds(pid))


def test_one_key_does_not_starve_another(srv):
    """One worker: alice queues 10 analyses, then bob submits one; bob's starts before
    alice's third (the claim takes the key served longest ago first)."""
    params = {**PARAMS, "tower_id": "fair-burst", "segment_bounds": srv.bounds, "uncertainty": "off"}
    with srv.client("alice") as a, srv.client("bob") as b:
        mine = [submit(a, srv.clouds["e1"], params).json()["id"] for _ in range(10)]
        theirs = submit(b, srv.clouds["e2"], params).json()["id"]
        done = [wait(a, j) for j in mine]
        other = wait(b, theirs)
    assert [j["status"] for j in (*done, other)] == ["succeeded"] * 11, [j.get("error") for j in (*done, other)]
    starts = sorted(j["started_at"] for j in done)
    assert other["started_at"] < starts[2], (other["started_at"], starts[:3])


def test_requests_without_a_key_are_bounded_per_address(srv):
    """A client guessing keys gets its 401s up to the keyless rate's burst (600 a minute here:
    60), then 429 at the edge, while health and a keyed caller are served as before."""
    burst = 60
    with httpx.Client(base_url=srv.url, timeout=10) as anon, srv.client("bob") as bob:
        codes, start = [], time.monotonic()
        while 429 not in codes and len(codes) < 10 * burst:  # the bucket refills at 10 a second meanwhile
            codes.append(anon.get("/v1/jobs", headers={"Authorization": f"Bearer guess-{len(codes)}"}).status_code)
        refilled = 10 * (time.monotonic() - start)
        assert codes[-1] == 429 and set(codes[:-1]) == {401}, codes
        assert burst <= len(codes) - 1 <= burst + refilled + 1, (len(codes), refilled)
        refused = anon.get("/v1/jobs")
        assert refused.status_code == 429 and refused.json()["code"] == "rate_limited", refused.text
        assert "WITHOUT_KEY" in refused.json()["detail"] and int(refused.headers["retry-after"]) >= 1
        assert anon.get("/v1/health").status_code == 200
        assert bob.get("/v1/jobs").status_code == 200


def test_the_keyless_rate_keeps_a_bounded_table():
    limiter = RateLimiter(60, max_keys=8)
    for i in range(1000):
        limiter.retry_after(f"10.0.{i // 256}.{i % 256}")
    assert len(limiter.buckets) <= 8
    for _ in range(6):  # a burst of 6 (a tenth of 60), then refused
        assert limiter.retry_after("10.9.9.9") is None
    assert limiter.retry_after("10.9.9.9") is not None


def test_a_tower_id_with_a_slash_is_refused(srv):
    with srv.client("alice") as c:
        r = submit(c, srv.clouds["e1"], {**PARAMS, "tower_id": "a/b"})
        assert r.status_code == 422 and "U+002F" in r.text and "tower_id" in r.text


def test_a_sigterm_mid_upload_leaves_no_partial_file(tmp_path):
    """An upload stalls half-way; the server gets SIGTERM and exits; a restart finds no
    uploads/<id>/input.part (the request's cleanup, or the sweep's test of its dead owner)."""
    data = tmp_path / "data"
    server = Server(data, {"HBIM_WORKERS": "1"}).start()
    boundary = "b0undary"
    head = (
        f"POST /v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {KEYS['alice']}\r\n"
        f"Content-Type: multipart/form-data; boundary={boundary}\r\nContent-Length: {15 * 2**20}\r\n\r\n"
        f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="a.xyz"\r\n\r\n'
    )
    sock = socket.create_connection(("127.0.0.1", server.port))
    sock.sendall(head.encode() + b"1.0 2.0 3.0\n" * 200_000)
    parts = lambda: list((data / "uploads").glob("*/input.part"))  # noqa: E731
    end = time.time() + 10
    while not parts() and time.time() < end:
        time.sleep(0.1)
    assert parts(), "the upload never started"
    server.stop()  # SIGTERM
    sock.close()
    again = Server(data, {"HBIM_WORKERS": "1"}).start()
    try:
        end = time.time() + 10
        while parts() and time.time() < end:
            time.sleep(0.2)
        assert not parts() and not list((data / "uploads").iterdir())
    finally:
        again.stop()
