"""Fixtures: the project's root, the shared sample clouds, and synthetic towers and their
analyses, made once per session and handed out so that no test can change what another sees
(read-only point arrays, a fresh copy of every dict)."""

from __future__ import annotations

import copy
import fcntl
import hashlib
import os
import pickle
import time
from pathlib import Path

import pytest
from helpers import REAL_CLOUDS, ROOT

from analysis import simulate as ss
from analysis.params import AnalysisParams
from analysis.pipeline import analyze
from analysis.simulate import synthetic as sy
from analysis.simulate.truth import reference_estimate
from analysis.simulate.truth import truth as truth_of

# The slow tiers: make test runs everything, make test-fast (-m "not slow") leaves these out.
# A test is in a tier by its module, by the fixtures it uses, or by its parameter's id.
TIER_MODULES = {
    "test_realistic": "realistic",
    "test_uncertainty": "realistic",
    "test_incomplete": "realistic",
    "test_m3c2": "realistic",
    "test_auto_ends": "realistic",
    "test_fuzz_readers": "fuzz",
    "test_hardening": "hardening",
    "test_docker": "docker",
    "test_package": "package",
    "test_load": "hardening",
    "test_fairness": "hardening",
    "test_service": "server",
    "test_comparison_routes": "server",
    "test_generated_client": "server",
    "test_invariance": "invariance",
}
TIER_FIXTURES = {"browser": "chromium", "scans": "realistic"}
# Tests that time the machine or measure its memory (latencies under load, bounded work of
# hostile inputs, a 1 s lease's heartbeat): `make test` runs them alone, after the rest has run
# on both cores (pytest-xdist), so that another test's load is not in what they measure.
SERIAL_MODULES = {"test_fairness", "test_hardening", "test_fuzz_readers"}

# Before the serial tier: wait until the machine is quiet (what the parallel tier started, a
# browser or a server shutting down, the database's own work), at most SETTLE_S, and name in
# the header what still runs if it is not, so that a timing failure says what it ran beside.
SETTLE_S = 30.0
QUIET_CORES = 0.3  # busy cores over one second that count as quiet (this machine idle: 0.02-0.05)

# The modules that keep a worker longest (their tests' seconds from --durations, this machine,
# 2026-12-24: realistic 104, service 85, comparison routes 74, uncertainty 56, front 51, M3C2 40,
# auto ends 36, package 34; the next is 29), handed to the workers first and longest first, so
# that neither waits at the end for a long module the other began last (pytest-xdist's own
# order, most tests first, began package and front last; `--no-loadscope-reorder` in the Makefile
# keeps this one). The rest follow in the order they are collected.
LONGEST_FIRST = (
    "test_realistic",
    "test_service",
    "test_comparison_routes",
    "test_uncertainty",
    "test_front",
    "test_m3c2",
    "test_auto_ends",
    "test_package",
)

TIER_PARAMS = {"celery": "celery", "postgres": "postgres"}
# tiers a test may also name itself, as a marker (a real server in a module of quick tests, say)
TIERS = (
    "realistic",
    "fuzz",
    "hardening",
    "server",
    "celery",
    "postgres",
    "chromium",
    "validators",
    "many_sides",
    "invariance",
    "docker",
    "package",
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        tiers = set()
        module = item.module.__name__.rsplit(".", 1)[-1]
        if module in SERIAL_MODULES:
            item.add_marker(pytest.mark.serial)
        if module in TIER_MODULES:
            tiers.add(TIER_MODULES[module])
        tiers |= {tier for fixture, tier in TIER_FIXTURES.items() if fixture in item.fixturenames}
        ids = item.nodeid.partition("[")[2]
        tiers |= {tier for word, tier in TIER_PARAMS.items() if word in ids}
        tiers |= {m.name for m in item.iter_markers() if m.name in TIERS}
        for tier in sorted(tiers):
            item.add_marker(getattr(pytest.mark, tier))
        if tiers:
            item.add_marker(pytest.mark.slow)
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.module.__name__.rsplit(".", 1)[-1], len(rank)))  # stable


def _cpu_s() -> dict[int, tuple[str, float]]:
    """Every process's (command, CPU seconds so far), from /proc."""
    tick, out = os.sysconf("SC_CLK_TCK"), {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        name = cmd[:100] or stat[stat.index("(") : stat.rindex(")") + 1]  # a kernel thread has no command line
        out[int(pid)] = (name, (int(fields[11]) + int(fields[12])) / tick)  # utime + stime
    return out


def settle(limit_s: float = SETTLE_S) -> tuple[float, list[str]]:
    """Wait until the other processes use less than QUIET_CORES over a second, at most
    ``limit_s``: (the busy cores of the last second, the busiest processes then)."""
    end, me = time.monotonic() + limit_s, os.getpid()
    while True:
        before = _cpu_s()
        time.sleep(1.0)
        after = _cpu_s()
        used = {pid: cpu - before[pid][1] for pid, (_, cpu) in after.items() if pid in before and pid != me}
        busy = sum(used.values())
        if busy < QUIET_CORES or time.monotonic() > end:
            top = sorted(used, key=used.get, reverse=True)[:3]
            return busy, [f"{used[p]:.2f} s {after[p][0]}" for p in top if used[p] > 0.05]


def pytest_sessionstart(session):
    expr = session.config.getoption("markexpr") or ""
    if "serial" in expr and "not serial" not in expr and not os.environ.get("PYTEST_XDIST_WORKER"):
        busy, top = settle()
        report = session.config.pluginmanager.get_plugin("terminalreporter")
        report.write_line(f"machine before the timed tests: {busy:.2f} busy cores" + "".join(f"; {t}" for t in top))


# Debian's chromium (scripts/system-deps.sh), driven headless by Playwright for every page test
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
]


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium for a module of page tests (the viewer, the datasheet)."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: run `make setup` (scripts/system-deps.sh installs Debian's chromium)")
    from playwright.sync_api import sync_playwright  # optional heavy: a browser driver, for the page tests only

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        yield b
        b.close()


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def real_clouds() -> Path:
    if not REAL_CLOUDS.is_dir():
        pytest.skip(f"shared sample clouds not found at {REAL_CLOUDS}")
    return REAL_CLOUDS


def _frozen(syn: sy.Synthetic) -> sy.Synthetic:
    for arr in (syn.points, *syn.wall_clean, *syn.wall_index, *(syn.wall_true or ())):
        arr.setflags(write=False)
    return syn


class Shared:
    """Values made once per test session for every pytest-xdist worker: each is pickled into
    the session's shared temporary folder under a lock of its own, so that a scene or an
    analysis that modules on both workers need is made by one of them (the other waits for it
    or reads it), and kept in memory after. Every value is a pure function of its key (seeded
    simulations, deterministic analyses), so reading it is the same as making it."""

    def __init__(self, folder: Path):
        self.folder, self._mem = folder, {}
        folder.mkdir(parents=True, exist_ok=True)

    def get(self, key: tuple, make):
        if key not in self._mem:
            name = self.folder / hashlib.sha256(repr(key).encode()).hexdigest()[:24]
            with open(name.with_suffix(".lock"), "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
                made = name.with_suffix(".pickle")
                if made.exists():
                    value = pickle.loads(made.read_bytes())
                else:
                    value = make()
                    part = name.with_suffix(".part")
                    part.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
                    part.rename(made)
            self._mem[key] = value
        return self._mem[key]


@pytest.fixture(scope="session")
def shared(tmp_path_factory, worker_id) -> Shared:
    base = tmp_path_factory.getbasetemp()
    return Shared((base if worker_id == "master" else base.parent) / "shared-values")


@pytest.fixture(scope="session")
def tower(shared):
    """``tower(preset, sensor="tls", seed=7, **sampling)`` -> (Synthetic, truth dict): each
    tower generated once per session; its arrays are read-only and the truth a fresh copy."""

    def make(preset: str, sensor: str, seed: int, kw: dict):
        spec, _ = sy.preset(preset)
        sampling = (sy.Sampling.als if sensor == "als" else sy.Sampling.tls)(seed=seed, **kw)
        syn = sy.generate(spec, sampling)
        return syn, truth_of(syn)

    def get(preset: str, sensor: str = "tls", seed: int = 7, **kw):
        key = ("tower", preset, sensor, seed, tuple(sorted(kw.items())))
        syn, truth = shared.get(key, lambda: make(preset, sensor, seed, kw))
        return _frozen(syn), copy.deepcopy(truth)

    return get


def _report(syn: sy.Synthetic, auto: bool) -> dict:
    """The report dict of a synthetic tower or scan analysed with auto or its true bounds."""
    params = AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=None if auto else tuple(syn.spec.bounds))
    return analyze(syn.points, params).to_dict()


@pytest.fixture(scope="session")
def analysed(tower, shared):
    """``analysed(preset, sensor="tls", seed=7, auto=False)`` -> (Synthetic, truth, report
    dict) for a preset tower, manual or auto bounds; analysed once per session, the dicts
    fresh copies."""

    def get(preset: str, sensor: str = "tls", seed: int = 7, auto: bool = False):
        syn, truth = tower(preset, sensor, seed)
        report = shared.get(("analysed", preset, sensor, seed, auto), lambda: _report(syn, auto))
        return syn, truth, copy.deepcopy(report)

    return get


class Scans:
    """Realistic scans (analysis.simulate), each simulated once per test session, with their
    truth, the reference estimate (an ideal analysis of the same points) and analyses."""

    def __init__(self, shared: Shared):
        self._shared = shared

    def _make(self, name: str):
        spec, scene, sensor = ss.scenarios()[name]
        syn = ss.simulate(spec, scene, sensor)
        tr = truth_of(syn)
        return syn, tr, reference_estimate(syn, tr["reference_radius_m"])

    def scan(self, name: str):
        """(Synthetic, truth, reference estimate) of a named scenario; the arrays read-only."""
        syn, tr, ref = self._shared.get(("scan", name), lambda: self._make(name))
        return _frozen(syn), copy.deepcopy(tr), copy.deepcopy(ref)

    def report(self, name: str, auto: bool) -> dict:
        """The report (a fresh dict each call) of a scenario analysed with auto or true bounds."""

        return copy.deepcopy(self._shared.get(("report", name, auto), lambda: _report(self.scan(name)[0], auto)))


@pytest.fixture(scope="session")
def scans(shared) -> Scans:
    return Scans(shared)
