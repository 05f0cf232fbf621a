"""HBIM symmetry analysis of polygonal towers from point clouds (numpy, numba, scipy; no service
imports).

Public surface: :func:`read_cloud`, :func:`analyze`, :class:`AnalysisParams`,
:class:`Report` and the errors in :mod:`analysis.errors`.
"""

from analysis.errors import HBIMError  # noqa: E402
from analysis.io import read_cloud  # noqa: E402
from analysis.params import AnalysisParams  # noqa: E402
from analysis.results import Report  # noqa: E402
from analysis.version import __version__  # noqa: E402


def analyze(*args, **kwargs):
    """See :func:`analysis.pipeline.analyze`."""
    from analysis.pipeline import analyze as _analyze  # the pipeline (scipy, numba) only when called

    return _analyze(*args, **kwargs)


__all__ = ["__version__", "AnalysisParams", "HBIMError", "Report", "analyze", "read_cloud"]
