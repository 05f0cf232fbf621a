"""Plain decimal rows parsed by compiled code, on both cores: the text readers' fast path.

numpy's text parser (``np.loadtxt``, in :mod:`analysis.io._ascii`) holds the GIL and parses a
10M-point PTS export (467 MB: x y z intensity r g b) in 1.8 s here, on one core. The rows text
exports hold are plain decimal numbers, and for those this parser gives the same doubles, bit
for bit: a decimal mantissa up to 2^53 (an exact double) times a power of ten up to 10^22 (an
exact double too) is one correctly rounded product or quotient of two exact doubles (Clinger's
fast path), which is what a correctly rounded parser such as numpy's returns.

A block with anything else is handed back to numpy, which parses it or says what is wrong:
a blank or comment line, nan or inf, a longer or larger number, a row with fewer columns than
asked for, or any other byte in a column that is read. Columns that are not read are skipped
unparsed, as numpy skips them.
"""

from __future__ import annotations

import numpy as np

from analysis.core import jit as _jit

MAX_DIGITS = 19  # significant digits read at most: the mantissa then never wraps a uint64 (10^19 < 2^64)
EXACT_MANTISSA = np.uint64(1 << 53)  # a mantissa up to this is an exact double (compared as uint64, not float64)
MAX_EXPONENT = 100_000  # an exponent beyond this is not plain: below it, exponent and fraction digits (at most
# a 4 KiB line's) add up exactly in int64
MAX_EXACT_POW10 = 22  # 10^22 is the largest power of ten that is an exact double
MIN_SPLIT_ROWS = 10_000  # a block is parsed on several threads from this many rows (~2 ms of work each)
_POW10 = np.array([10.0**k for k in range(MAX_EXACT_POW10 + 1)])
_SPACE, _TAB, _CR, _HASH, _PLUS, _MINUS, _DOT, _ZERO, _NINE, _E, _UPPER_E = 32, 9, 13, 35, 43, 45, 46, 48, 57, 101, 69


@_jit.inline
def _blank(c):
    return c == _SPACE or c == _TAB


@_jit.inline
def _number(buf, i, end, pow10):
    """(value, index after it, ok) of the plain decimal number at ``buf[i:end]``."""
    neg = False
    if i < end and (buf[i] == _PLUS or buf[i] == _MINUS):
        neg = buf[i] == _MINUS
        i += 1
    m, digits, exp, seen = np.uint64(0), 0, 0, False
    frac = False
    while i < end:
        c = buf[i]
        if _ZERO <= c <= _NINE:
            seen = True
            if digits > 0 or c != _ZERO:  # a significant digit (leading zeros are not)
                digits += 1
                if digits > MAX_DIGITS:
                    return 0.0, i, False
                m = m * np.uint64(10) + np.uint64(c - _ZERO)
            if frac:
                exp -= 1
        elif c == _DOT and not frac:
            frac = True
        else:
            break
        i += 1
    if not seen:
        return 0.0, i, False
    if i < end and (buf[i] == _E or buf[i] == _UPPER_E):
        i += 1
        eneg = False
        if i < end and (buf[i] == _PLUS or buf[i] == _MINUS):
            eneg = buf[i] == _MINUS
            i += 1
        e, eseen = 0, False
        while i < end and _ZERO <= buf[i] <= _NINE:
            e = e * 10 + (buf[i] - _ZERO)
            if e > MAX_EXPONENT:
                return 0.0, i, False
            eseen = True
            i += 1
        if not eseen:
            return 0.0, i, False
        exp += -e if eneg else e
    if m == 0:
        v = 0.0
    elif m > EXACT_MANTISSA or exp > MAX_EXACT_POW10 or exp < -MAX_EXACT_POW10:
        return 0.0, i, False
    elif exp >= 0:
        v = np.float64(m) * pow10[exp]
    else:
        v = np.float64(m) / pow10[-exp]
    return (-v if neg else v), i, True


@_jit.jit
def _parse(buf, ends, lo, hi, slot, delim, pow10, out):
    """Rows ``lo..hi`` into ``out`` (row r ends at ``ends[r]``, its newline or the block's end,
    less a CR before it): token t to column ``slot[t]`` (-1: not read); ``delim`` 0 splits on
    blanks, else on that byte. Returns -1, or the first row that is not plain."""
    need = slot.shape[0]
    for r in range(lo, hi):
        i, end, t = ends[r - 1] + 1 if r > 0 else 0, ends[r], 0
        if end > i and buf[end - 1] == _CR:
            end -= 1
        while t < need:
            while i < end and _blank(buf[i]):
                i += 1
            if i >= end and delim == 0:
                return r  # fewer tokens than asked for (or a blank line)
            if slot[t] >= 0:
                v, i, ok = _number(buf, i, end, pow10)
                if not ok:
                    return r
                out[r, slot[t]] = v
                while delim != 0 and i < end and _blank(buf[i]):
                    i += 1
                if i < end and not (_blank(buf[i]) if delim == 0 else buf[i] == delim):
                    return r  # the number runs into another byte
            else:  # skipped unparsed, but a byte numpy would read otherwise makes the row not plain
                while i < end and not (_blank(buf[i]) if delim == 0 else buf[i] == delim):
                    if buf[i] >= 128 or buf[i] == _HASH or (buf[i] < _SPACE and not _blank(buf[i])):
                        return r  # a comment starts, a control byte, or not ASCII
                    i += 1
            if delim != 0:
                if i >= end and t < need - 1:
                    return r
                i += 1  # past the delimiter
            t += 1
    return -1


def plain_rows(block: bytes, ends: np.ndarray, cols, delimiter: str | None, max_rows: int | None) -> np.ndarray | None:
    """Columns ``cols`` of the rows of ``block`` (whole lines of text; ``ends`` the positions of
    its newlines) as float64 (M, len(cols)), at most ``max_rows`` rows; None when a row is not
    plain (numpy is then the parser). Every row holds at least a byte per number and per
    separator, so the output is at most 12 bytes per byte of ``block`` (4 of 4 MB of rows of
    "1 2 3": 16 MB)."""
    buf = np.frombuffer(block, dtype=np.uint8)
    if not len(buf):
        return None
    if buf[-1] != 10:  # the file's last line, without its newline
        ends = np.append(ends, len(buf))
    if max_rows is not None:
        ends = ends[:max_rows]
    if len(ends) and np.diff(ends, prepend=-1).min() < 2 * (max(cols) + 1):
        return None  # a row too short for its numbers and their separators (a blank line, or a bomb of them)
    last = int(ends[-1]) + 1 if len(ends) else 0
    if block.count(b"\r", 0, last) != np.count_nonzero(buf[np.maximum(ends - 1, 0)] == _CR):
        return None  # numpy reads a CR inside a row as a line end (and refuses it)
    if min(cols) < 0 or len(set(cols)) != len(cols):
        return None  # numpy's meaning of a column from the end or read twice
    slot = np.full(max(cols) + 1, -1, dtype=np.int64)
    slot[list(cols)] = np.arange(len(cols))
    delim = 0 if delimiter is None else ord(delimiter)
    out = np.empty((len(ends), len(cols)))
    spans = _jit.ranges(len(ends), min_range=MIN_SPLIT_ROWS)
    bad = _jit.run(lambda lo, hi: _parse(buf, ends, lo, hi, slot, delim, _POW10, out), spans)
    return out if max(bad) < 0 else None
