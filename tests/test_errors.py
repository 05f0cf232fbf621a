"""Wrong input gets a typed error whose message says what to change."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.errors import HBIMError, InputError, NotATowerError, ParameterError, TooFewPointsError
from analysis.params import AnalysisParams, parse_bounds
from analysis.pipeline import analyze

RNG = np.random.default_rng(0)


def _flat():
    xy = RNG.uniform(-10, 10, (100_000, 2))
    return np.column_stack([xy, RNG.normal(0, 0.003, len(xy))])


def _sphere():
    v = RNG.normal(size=(100_000, 3))
    return 8 * v / np.linalg.norm(v, axis=1)[:, None] + [582000, 6061000, 100]


def _cylinder():
    a = RNG.uniform(0, 2 * np.pi, 150_000)
    return np.column_stack([6 * np.cos(a), 6 * np.sin(a), RNG.uniform(0, 12, len(a))])


@pytest.mark.parametrize(
    "make,why",
    [
        (_flat, "no walls"),
        (_sphere, "curved"),
        (_cylinder, "curved"),
        (lambda: RNG.uniform(0, 20, (100_000, 3)), "no walls"),
    ],
    ids=["flat-plane", "sphere", "cylinder", "random-noise"],
)
def test_not_a_tower(make, why):
    """Each refusal says what the cloud lacks (no wall-like surface, walls that are curved)."""
    with pytest.raises(NotATowerError, match=why):
        analyze(make(), AnalysisParams())


def test_too_few_points():
    with pytest.raises(TooFewPointsError, match="at least"):
        analyze(RNG.uniform(0, 20, (50, 3)))


def test_all_nan():
    with pytest.raises(TooFewPointsError):
        analyze(np.full((1000, 3), np.nan))


def test_bad_shape():
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        analyze(np.zeros((10, 2)))


@pytest.mark.parametrize("n", [4, 6, 7, 9, 16])
def test_wrong_n_sides_on_an_octagon(tower, n):
    syn, _ = tower("gediminas")
    with pytest.raises(NotATowerError, match="n_sides"):
        analyze(syn.points, AnalysisParams(n_sides=n, segment_bounds=tuple(syn.spec.bounds)))


def test_bounds_outside_the_cloud(tower):
    syn, _ = tower("gediminas")
    with pytest.raises(ParameterError, match="outside"):
        analyze(syn.points, AnalysisParams(segment_bounds=(0.0, 5.0, 10.0)))


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"n_sides": 2}, "n_sides"),
        ({"n_sides": 65}, "n_sides"),
        ({"n_sides": 8.0}, "n_sides"),
        ({"segment_bounds": (5.0, 4.0)}, "increase"),
        ({"segment_bounds": (5.0,)}, "two heights"),
        ({"cardinal_shift": 8}, "cardinal_shift"),
        ({"reference_radius": -1.0}, "reference_radius"),
        ({"voxel_size": -0.1}, "voxel_size"),
        ({"ransac_threshold": 5.0}, "ransac_threshold"),
        ({"section_spacing": 0.0}, "section_spacing"),
    ],
)
def test_bad_parameters(kw, match):
    with pytest.raises(ParameterError, match=match):
        AnalysisParams(**kw)


def test_bounds_parsing():
    assert parse_bounds("auto") is None
    assert parse_bounds(" 1, 2.5,4 ") == (1.0, 2.5, 4.0)
    with pytest.raises(ParameterError, match="comma-separated"):
        parse_bounds("1;2;x")


def _subclasses(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from _subclasses(sub)


def test_every_error_has_its_own_code():
    """The service tells errors apart by code (job status, problem responses): every error of
    the hierarchy declares one, different from its parent's and from every other's."""
    classes = [HBIMError, *_subclasses(HBIMError)]
    assert {InputError, NotATowerError, ParameterError, TooFewPointsError} <= set(classes)
    for cls in classes[1:]:
        assert "code" in vars(cls), f"{cls.__name__} inherits its parent's code"
    codes = [cls.code for cls in classes]
    assert len(codes) == len(set(codes)), sorted(codes)
