"""Hostile inputs, written on demand (none is committed: some are 54 MB).

Each function writes one file into ``folder`` and returns its path.
"""

from __future__ import annotations

import struct
from pathlib import Path

import laspy
import numpy as np


def backtracking_text(folder: Path, tokens: int) -> Path:
    """``11 11 ... 11 x``: ``tokens`` tokens, the last not a number. The old row regex
    backtracked exponentially in the number of tokens (74 bytes froze the API for 9 s)."""
    path = folder / f"backtrack{tokens}.xyz"
    path.write_bytes(b" ".join([b"11"] * (tokens - 1)) + b" x\n")
    return path


def long_line(folder: Path, megabytes: int = 54) -> Path:
    """One line of ``1 2 3 1 2 3 ...`` of ``megabytes`` MB, no newline (17.3 GB peak before)."""
    path = folder / "one-line.xyz"
    with open(path, "wb") as fh:
        block = b"1 2 3 " * (1_000_000 // 6)
        for _ in range(megabytes):
            fh.write(block)
    return path


def wide_csv(folder: Path, columns: int = 10**6) -> Path:
    """Two rows of ``columns`` comma-separated numbers (885 MB peak before)."""
    path = folder / "wide.csv"
    row = b",".join([b"1"] * columns) + b"\n"
    path.write_bytes(row + row)
    return path


def lying_pcd(folder: Path) -> Path:
    """A 155-byte binary_compressed PCD whose header and block sizes claim 600 MB (749 MB
    allocated before)."""
    head = (
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 50000000\nHEIGHT 1\n"
        b"POINTS 50000000\nDATA binary_compressed\n"
    )
    path = folder / "lying.pcd"
    body = struct.pack("<II", 600_000_000, 600_000_000)
    path.write_bytes(head + body + b"\x00" * (155 - len(head) - len(body)))
    return path


def _las(folder: Path, name: str, version: str, fmt: int, n: int = 1000) -> Path:

    pts = np.random.default_rng(0).uniform(0, 10, (n, 3))
    header = laspy.LasHeader(point_format=fmt, version=version)
    header.scales = [0.001] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = pts.T
    path = folder / name
    las.write(str(path))
    return path


def laz_claiming(folder: Path, count: int = 4_000_000_000) -> Path:
    """A LAZ 1.2 file of 1000 points whose 32-bit point count says ``count``."""
    path = _las(folder, "claims.laz", "1.2", 3)
    data = bytearray(path.read_bytes())
    struct.pack_into("<I", data, 107, count)
    path.write_bytes(data)
    return path


def las14_claiming(folder: Path, count: int = 2**62) -> Path:
    """A LAS 1.4 file of 1000 points whose 64-bit point count says ``count``."""
    path = _las(folder, "claims14.las", "1.4", 6)
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, 247, count)
    struct.pack_into("<I", data, 107, 0)
    path.write_bytes(data)
    return path


def laz_bomb(folder: Path, points: int = 50_000_000) -> Path:
    """A valid LAZ of ``points`` identical points: 340 KB that decode to 1.2 GB of float64
    coordinates (a legal compression ratio of 150 points per byte)."""

    header = laspy.LasHeader(point_format=0, version="1.2")
    header.scales, header.offsets = [0.01] * 3, [0.0] * 3
    path = folder / "bomb.laz"
    with laspy.open(str(path), mode="w", header=header) as writer:
        chunk = laspy.ScaleAwarePointRecord.zeros(2_000_000, header=header)
        for _ in range(points // 2_000_000):
            writer.write_points(chunk)
    return path
