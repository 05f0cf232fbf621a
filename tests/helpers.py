"""Plain helpers the tests share (fixtures are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REAL_CLOUDS = ROOT.parent / "shared" / "data" / "real-clouds"


def angle_diff(a: float, b: float) -> float:
    """|a - b| for angles in degrees, wrapped."""
    return abs((a - b + 180.0) % 360.0 - 180.0)
