"""Load test of a real server on loopback (issue 19): two keys, ``--clients`` concurrent
clients for ``--seconds``, each looping over a mix of what people and scripts do (an upload
of a small tower now and then, status polls, event streams, the job list, the history page,
a comparison page, the viewer page, artifact downloads), against one local worker.

Prints, per route, the count, p50 and p99 latency and the errors, and the API process's RSS
and open file descriptors before and after (and after the clients closed). Bounded in time
and count; loopback only.

    .venv/bin/python bench/load.py [--clients 20] [--seconds 60]
"""

from __future__ import annotations

import argparse
import random
import statistics
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
import sys  # noqa: E402

sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from service_helpers import Server, submit, wait  # noqa: E402

from service.api.memory import TRIM_EVERY_S  # noqa: E402

TOWER = "load-tower"
UPLOAD_SHARE = 0.03  # of the actions: an upload (the worker's pace bounds the rest)
STREAM_S = 2.0  # an event stream is read this long
WARM_S = 5.0  # two clients this long before the load: the server warm when "warm" is measured


def _proc(pid: int, what: str) -> float:
    if what == "fds":
        return float(len(list(Path(f"/proc/{pid}/fd").iterdir())))
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def _setup(srv: Server, tmp: Path) -> dict:
    """Two analysed epochs of one tower and their comparison (alice's), a job of bob's."""
    from analysis.simulate import synthetic as sy

    spec = sy.preset("hexagon")[0]
    clouds = [
        sy.write_cloud(sy.generate(spec, sy.Sampling.als(density=250.0, seed=s)).points, tmp / f"e{s}.laz")
        for s in (7, 8)
    ]
    params = {
        "n_sides": 6,
        "tower_id": TOWER,
        "segment_bounds": [float(z) for z in spec.bounds],
        "datasheet_pdf": "off",
    }
    out = {"cloud": clouds[0], "params": params}
    with srv.client("alice") as c:
        ids = [submit(c, p, params).json()["id"] for p in clouds]
        [wait(c, i) for i in ids]
        cmp = c.post("/v1/comparisons", json={"a": ids[0], "b": ids[1]}).json()["id"]
        wait(c, cmp, kind="comparisons")
    with srv.client("bob") as c:
        out["bob_job"] = wait(c, submit(c, clouds[1], {**params, "tower_id": "bob-tower"}).json()["id"])["id"]
    out.update(alice_job=ids[0], comparison=cmp)
    return out


def _actions(ctx: dict, who: str) -> list[tuple[str, callable]]:
    job = ctx["alice_job"] if who == "alice" else ctx["bob_job"]
    get = lambda path: lambda c: c.get(path)  # noqa: E731

    def stream(c):
        with c.stream("GET", f"/v1/jobs/{job}/events", timeout=STREAM_S + 5) as r:
            end = time.monotonic() + STREAM_S
            for _ in r.iter_lines():
                if time.monotonic() > end:
                    break
        return r

    acts = [
        ("GET /v1/health", get("/v1/health")),
        ("GET /v1/jobs", get("/v1/jobs")),
        ("GET /v1/jobs/{id}", get(f"/v1/jobs/{job}")),
        ("GET artifacts/report.json", get(f"/v1/jobs/{job}/artifacts/report.json")),
        ("GET artifacts/model.ifc", get(f"/v1/jobs/{job}/artifacts/model.ifc")),
        ("GET /viewer", get(f"/v1/jobs/{job}/viewer")),
        ("GET events", stream),
    ]
    if who == "alice":
        acts += [
            ("GET history.html", get(f"/v1/towers/{TOWER}/history.html")),
            ("GET comparison.html", get(f"/v1/comparisons/{ctx['comparison']}/artifacts/comparison.html")),
        ]
    return acts


def _client(srv, ctx, who, until, results, errors, rng):
    acts = _actions(ctx, who)
    with srv.client(who) as c:
        while time.monotonic() < until:
            if rng.random() < UPLOAD_SHARE:
                name, act = "POST /v1/jobs", lambda c: submit(c, ctx["cloud"], ctx["params"])
            else:
                name, act = rng.choice(acts)
            t = time.perf_counter()
            try:
                r = act(c)
                ok = r.status_code < 500 and r.status_code != 408
            except Exception:  # a timeout or a reset: an error of that route
                ok = False
            results[name].append(time.perf_counter() - t)
            if not ok:
                errors[name] += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--show-fds", action="store_true", help="list the API's open files after the run")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        srv = Server(
            Path(tmp) / "data",
            {
                "HBIM_WORKERS": "1",
                "HBIM_REQUESTS_PER_MINUTE_PER_KEY": "1000000",
                "HBIM_MAX_ACTIVE_JOBS_PER_KEY": "1000",
            },
        ).start()
        try:
            ctx = _setup(srv, Path(tmp))
            pid = srv.proc.pid
            before = (_proc(pid, "rss"), _proc(pid, "fds"))
            # every route once or more (what the first requests load: the page modules, the
            # caches), so that "after" is compared with a warm server too
            warming = [
                threading.Thread(
                    target=_client,
                    args=(
                        srv,
                        ctx,
                        who,
                        time.monotonic() + WARM_S,
                        defaultdict(list),
                        defaultdict(int),
                        random.Random(k),
                    ),
                )
                for k, who in enumerate(("alice", "bob"))
            ]
            [t.start() for t in warming]
            [t.join() for t in warming]
            time.sleep(3 * TRIM_EVERY_S + 1.0)
            warm = _proc(pid, "rss")
            results, errors = defaultdict(list), defaultdict(int)
            until = time.monotonic() + args.seconds
            threads = [
                threading.Thread(
                    target=_client, args=(srv, ctx, ("alice", "bob")[k % 2], until, results, errors, random.Random(k))
                )
                for k in range(args.clients)
            ]
            [t.start() for t in threads]
            time.sleep(args.seconds / 2)
            during = (_proc(pid, "rss"), _proc(pid, "fds"))
            [t.join() for t in threads]
            time.sleep(3 * TRIM_EVERY_S + 1.0)  # the API's trim after a quiet period (service.api.memory)
            after = (_proc(pid, "rss"), _proc(pid, "fds"))
            if args.show_fds:
                import os

                kinds = defaultdict(int)
                for fd in Path(f"/proc/{pid}/fd").iterdir():
                    try:
                        kinds[os.readlink(fd).split("[")[0].split("/")[-1][:40]] += 1
                    except OSError:
                        pass
                print(dict(kinds))
        finally:
            srv.stop()
    print(f"{args.clients} clients, 2 keys, {args.seconds:g} s, one local worker\n")
    print("| route | requests | p50 (ms) | p99 (ms) | errors |\n|---|---|---|---|---|")
    for name in sorted(results):
        t = sorted(results[name])
        p99 = statistics.quantiles(t, n=100)[98] if len(t) >= 2 else t[-1]
        print(f"| {name} | {len(t)} | {1000 * statistics.median(t):.0f} | {1000 * p99:.0f} | {errors[name]} |")
    print(
        f"\nAPI RSS (MB): before {before[0]:.0f}, warm {warm:.0f}, during {during[0]:.0f}, after {after[0]:.0f}; "
        f"open files: before {before[1]:.0f}, during {during[1]:.0f}, after {after[1]:.0f}"
    )


if __name__ == "__main__":
    main()
