"""HBIM Symmetry service layer: CLI (and, later, HTTP API, jobs and exporters).

Uses :mod:`analysis`; :mod:`analysis` never imports from here.
"""
