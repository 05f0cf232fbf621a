"""Fixtures: the project's root, the shared sample clouds, and synthetic towers and their
analyses, made once per session and handed out so that no test can change what another sees
(read-only point arrays, a fresh copy of every dict)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
from helpers import REAL_CLOUDS, ROOT

from analysis import scansim as ss
from analysis import synthetic as sy
from analysis.params import AnalysisParams
from analysis.pipeline import analyze


# Debian's chromium (scripts/system-deps.sh), driven headless by Playwright for every page test
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--no-first-run"]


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


@pytest.fixture(scope="session")
def tower():
    """``tower(preset, sensor="tls", seed=7, **sampling)`` -> (Synthetic, truth dict): each
    tower generated once per session; its arrays are read-only and the truth a fresh copy."""
    made: dict = {}

    def get(preset: str, sensor: str = "tls", seed: int = 7, **kw):
        key = (preset, sensor, seed, tuple(sorted(kw.items())))
        if key not in made:
            spec, _ = sy.preset(preset)
            sampling = (sy.Sampling.als if sensor == "als" else sy.Sampling.tls)(seed=seed, **kw)
            syn = _frozen(sy.generate(spec, sampling))
            made[key] = (syn, sy.truth(syn))
        syn, truth = made[key]
        return syn, copy.deepcopy(truth)

    return get


@pytest.fixture(scope="session")
def analysed(tower):
    """``analysed(preset, sensor="tls", seed=7, auto=False)`` -> (Synthetic, truth, report
    dict) for a preset tower, manual or auto bounds; analysed once per session, the dicts
    fresh copies."""
    done: dict = {}

    def get(preset: str, sensor: str = "tls", seed: int = 7, auto: bool = False):
        key = (preset, sensor, seed, auto)
        syn, truth = tower(preset, sensor, seed)
        if key not in done:
            params = AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=None if auto else tuple(syn.spec.bounds))
            done[key] = analyze(syn.points, params).to_dict()
        return syn, truth, copy.deepcopy(done[key])

    return get


class Scans:
    """Realistic scans (analysis.scansim), each simulated once per test session, with their
    truth, the reference estimate (an ideal analysis of the same points) and analyses."""

    def __init__(self):
        self._scan, self._report = {}, {}

    def scan(self, name: str):
        """(Synthetic, truth, reference estimate) of a named scenario; the arrays read-only."""
        if name not in self._scan:
            spec, scene, sensor = ss.scenarios()[name]
            syn = _frozen(ss.simulate(spec, scene, sensor))
            tr = sy.truth(syn)
            self._scan[name] = (syn, tr, sy.reference_estimate(syn, tr["reference_radius_m"]))
        syn, tr, ref = self._scan[name]
        return syn, copy.deepcopy(tr), copy.deepcopy(ref)

    def report(self, name: str, auto: bool) -> dict:
        """The report (a fresh dict each call) of a scenario analysed with auto or true bounds."""
        key = (name, auto)
        if key not in self._report:
            syn = self.scan(name)[0]
            params = AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=None if auto else tuple(syn.spec.bounds))
            self._report[key] = analyze(syn.points, params).to_dict()
        return copy.deepcopy(self._report[key])


@pytest.fixture(scope="session")
def scans() -> Scans:
    return Scans()
