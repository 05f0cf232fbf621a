from __future__ import annotations

import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REAL_CLOUDS = ROOT.parent / "shared" / "data" / "real-clouds"


@pytest.fixture(scope="session")
def real_clouds() -> Path:
    if not REAL_CLOUDS.is_dir():
        pytest.skip(f"shared sample clouds not found at {REAL_CLOUDS}")
    return REAL_CLOUDS


@functools.lru_cache(maxsize=None)
def tower(preset: str, sensor: str = "tls", seed: int = 7, **kw):
    """A synthetic tower (cached per session): (Synthetic, truth dict)."""
    from analysis import synthetic as sy

    spec, sampling = sy.preset(preset)
    sampling = (sy.Sampling.als if sensor == "als" else sy.Sampling.tls)(seed=seed, **kw)
    syn = sy.generate(spec, sampling)
    return syn, sy.truth(syn)


@functools.lru_cache(maxsize=None)
def analysed(preset: str, sensor: str = "tls", seed: int = 7, auto: bool = False):
    """(Synthetic, truth, report dict) for a preset tower, manual or auto bounds."""
    from analysis.params import AnalysisParams
    from analysis.pipeline import analyze

    syn, tr = tower(preset, sensor, seed)
    params = AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=None if auto else tuple(syn.spec.bounds))
    return syn, tr, analyze(syn.points, params).to_dict()


def angle_diff(a: float, b: float) -> float:
    """|a - b| for angles in degrees, wrapped."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


class Scans:
    """Realistic scans (analysis.scansim), each simulated once per test session, with their
    truth, the reference estimate (an ideal analysis of the same points) and analyses."""

    def __init__(self):
        self._scan, self._report = {}, {}

    def scan(self, name: str):
        """(Synthetic, truth, reference estimate) of a named scenario."""
        if name not in self._scan:
            from analysis import scansim as ss
            from analysis import synthetic as sy

            spec, scene, sensor = ss.scenarios()[name]
            syn = ss.simulate(spec, scene, sensor)
            tr = sy.truth(syn)
            self._scan[name] = (syn, tr, sy.reference_estimate(syn, tr["reference_radius_m"]))
        return self._scan[name]

    def report(self, name: str, auto: bool) -> dict:
        """The report (a fresh dict each call) of a scenario analysed with auto or true bounds."""
        import copy

        from analysis.params import AnalysisParams
        from analysis.pipeline import analyze

        key = (name, auto)
        if key not in self._report:
            syn = self.scan(name)[0]
            params = AnalysisParams(n_sides=syn.spec.n_sides, segment_bounds=None if auto else tuple(syn.spec.bounds))
            self._report[key] = analyze(syn.points, params).to_dict()
        return copy.deepcopy(self._report[key])


@pytest.fixture(scope="session")
def scans() -> Scans:
    return Scans()
